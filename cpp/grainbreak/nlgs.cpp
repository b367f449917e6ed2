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
  double sum = 0, qq = 0, rr = 0, uu = 0;
  for (const ContactRow& row : rows) {
    const Vec3 u = local_velocity(row, v);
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
  const double scale = std::sqrt(std::max({qq, rr, uu}));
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
