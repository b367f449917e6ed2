// NLGS sweeps on body velocities (never assembling the global Delassus matrix).
#include "grainbreak/nlgs.hpp"

#include <cmath>

namespace grainbreak {

namespace {

inline Vec3 local_velocity(const ContactRow& row, const std::vector<Vec6>& v) {
  Vec3 u = row.bias;
  if (row.a_moves) u.noalias() += row.Ja * v[row.a];
  if (row.b_moves) u.noalias() += row.Jb * v[row.b];
  return u;
}

}  // namespace

double nlgs_error(const std::vector<ContactRow>& rows, const std::vector<Vec6>& v, double* scale_out) {
  double sum = 0, qq = 0, rr = 0, uu = 0, carried = 0;
  for (const ContactRow& row : rows) {
    // u is a difference of the two bodies' point velocities: it cannot be known better than
    // round-off of their size, which `carried` accumulates.
    Vec3 u = row.bias;
    double point_speed = 0;
    if (row.a_moves) {
      const Vec3 ua = row.Ja * v[row.a];
      u += ua;
      point_speed += ua.norm();
    }
    if (row.b_moves) {
      const Vec3 ub = row.Jb * v[row.b];
      u += ub;
      point_speed += ub.norm();
    }
    carried += point_speed * point_speed;
    // Bond point: the residual is taken on the shifted impulse r~ = r + s e_n (MODEL.md §6); the
    // scale uses the physical r and q, since a strong bond's s would otherwise dominate it and
    // hide the residual of every other point.
    Vec3 shifted = row.r;
    shifted[0] += row.shift;
    sum += local_error_squared(shifted, u, row.mu);
    qq += row.q.squaredNorm();
    rr += row.r.squaredNorm();
    uu += u.squaredNorm();
  }
  // Floor: relative velocities are measured against 1e-4 of the bodies' own point speeds, so a
  // problem whose q, r and u are all at round-off of those speeds (a bonded fragment in free
  // flight) counts as solved; without the floor its relative error would be noise / noise.
  const double scale = std::sqrt(std::max({qq, rr, uu, 1e-8 * carried}));
  if (scale_out) *scale_out = scale;
  return scale > 0 ? std::sqrt(sum) / scale : std::sqrt(sum);
}

NlgsResult solve_nlgs(std::vector<ContactRow>& rows, std::vector<Vec6>& v, const NlgsSettings& settings) {
  NlgsResult result;
  if (rows.empty()) return result;
  // Warm start: the velocities start from the free ones plus the warm-start impulses' effect.
  for (const ContactRow& row : rows) {
    if (row.a_responds) v[row.a].noalias() += row.Ga * row.r;
    if (row.b_responds) v[row.b].noalias() += row.Gb * row.r;
  }
  // At least one sweep (as Siconos' and LMGC90's NLGS): the error is relative to the largest of
  // |q|, |r|, |u|, so a stale warm start beside a wide-open gap (q_n = g/h) could pass unswept.
  result.error = INFINITY;
  while (result.error > settings.tolerance && result.iterations < settings.max_iterations) {
    for (ContactRow& row : rows) {
      // Local problem u = W r + q_loc with the other points' impulses frozen.
      const Vec3 u = local_velocity(row, v);
      Vec3 qloc = u - row.W * row.r;
      Vec3 r;
      if (row.shift == 0) {
        row.status = solve_local_coulomb(row.W, qloc, row.mu, r);
      } else {
        qloc -= row.shift * row.W.col(0);
        row.status = solve_local_coulomb(row.W, qloc, row.mu, r);
        r[0] -= row.shift;
      }
      const Vec3 dr = r - row.r;
      row.r = r;
      if (row.a_responds) v[row.a].noalias() += row.Ga * dr;
      if (row.b_responds) v[row.b].noalias() += row.Gb * dr;
    }
    ++result.iterations;
    result.error = nlgs_error(rows, v, &result.scale);
    if (!std::isfinite(result.error)) break;
  }
  result.converged = result.error <= settings.tolerance;
  return result;
}

}  // namespace grainbreak
