// NLGS sweeps on body velocities (never assembling the global Delassus matrix).
#include "grainbreak/nlgs.hpp"

#include <algorithm>
#include <cfloat>
#include <cmath>

namespace grainbreak {

Mat3 delassus_block(const ContactRow& row, const std::vector<InverseMass>& inv) {
  // Each side: basis diag(m_lin) basis^T + arm I^-1 arm^T.
  const auto side = [&](const InverseMass& m, const Mat3& arm) -> Mat3 {
    return row.basis * m.linear.asDiagonal() * row.basis.transpose() + arm * m.angular * arm.transpose();
  };
  Mat3 W = Mat3::Zero();
  if (row.a_responds) W += side(inv[row.a], row.arm_a);
  if (row.b_responds) W += side(inv[row.b], row.arm_b);
  return W;
}

namespace {

// The velocity the point's law holds on: u = local velocity, plus C r on an elastic bond point
// (the compliant u~ = u + C r). u is a difference of velocities that can be much larger than u
// itself (the bodies' point speeds, the velocity a bond's shifted impulse carries):
// `point_speed2` receives the sum of their squares, the scale of u's round-off.
inline Vec3 law_velocity(const ContactRow& row, const std::vector<Vec6>& v, double& point_speed2) {
  Vec3 u = row.bias;
  point_speed2 = row.bias.squaredNorm() + row.shift * row.shift * row.local.W.col(0).squaredNorm();
  if (row.a_moves) {
    const Vec3 ua = velocity_from_a(row, v[row.a]);
    u += ua;
    point_speed2 += ua.squaredNorm();
  }
  if (row.b_moves) {
    const Vec3 ub = velocity_from_b(row, v[row.b]);
    u += ub;
    point_speed2 += ub.squaredNorm();
  }
  if (row.shift != 0) {
    const Vec3 joint = joint_velocity(row, row.r);
    u += joint;
    point_speed2 += joint.squaredNorm();
  }
  return u;
}

}  // namespace

double nlgs_error(const std::vector<ContactRow>& rows, const std::vector<Vec6>& v, double tolerance, double* scale_out) {
  double sum = 0, qq = 0, rr = 0, uu = 0, carried = 0;
  for (const ContactRow& row : rows) {
    // `carried` sums the squares of the velocities u is a difference of (their sum's square is
    // at most 4 times that, so 128 epsilon below bounds 64 epsilon of the sum).
    double point_speed2;
    const Vec3 u = law_velocity(row, v, point_speed2);
    carried += point_speed2;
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
  // Floor: a residual at the round-off of the carried velocities (64 epsilon of their sum per
  // point, bounded as above without a square root per point) reads as the tolerance, so a
  // problem solved to round-off (a bonded fragment in free flight, bodies at rest) converges
  // instead of reporting noise / noise.
  const double round_off = 128 * DBL_EPSILON * std::sqrt(carried);
  const double scale = std::max(std::sqrt(std::max({qq, rr, uu})), round_off / tolerance);
  if (scale_out) *scale_out = scale;
  return scale > 0 ? std::sqrt(sum) / scale : 0.0;
}

double velocity_error(const std::vector<ContactRow>& rows, const std::vector<Vec6>& v, double velocity_scale,
                      double tolerance, double* scale_out, int* worst_out) {
  // Squared ratios |e~|^2 / V^2, the largest kept: no square root or division per point but one.
  const double V2 = velocity_scale * velocity_scale;
  const double floor2 = (128 * DBL_EPSILON / tolerance) * (128 * DBL_EPSILON / tolerance);
  double worst = 0, worst_V2 = V2;
  int worst_row = -1;
  for (std::size_t k = 0; k < rows.size(); ++k) {
    const ContactRow& row = rows[k];
    // As nlgs_error: u (compliant on elastic bond points) and the squares of what it is a difference of.
    double point_speed2;
    const Vec3 u = law_velocity(row, v, point_speed2);
    // The natural map with rho = 1/W_nn, times W_nn: a velocity (P_K is positively homogeneous).
    Vec3 shifted = row.r;
    shifted[0] += row.shift;
    const double e2 = local_error_squared(row.local.W(0, 0) * shifted, u, row.mu);
    // Round-off floor: 64 epsilon of the point's carried speeds (their sum is at most twice the
    // root of their squares), over the tolerance.
    const double row_V2 = std::max(V2, floor2 * point_speed2);
    if (e2 > worst * row_V2) {
      worst = row_V2 > 0 ? e2 / row_V2 : INFINITY;
      worst_V2 = row_V2;
      worst_row = int(k);
    }
  }
  if (scale_out) *scale_out = std::sqrt(worst_V2);
  if (worst_out) *worst_out = worst_row;
  return std::sqrt(worst);
}

// How many rows ahead the sweep prefetches (a row is ~9 cache lines).
constexpr std::size_t prefetch_ahead = 2;

NlgsResult solve_nlgs(std::vector<ContactRow>& rows, std::vector<Vec6>& v, const std::vector<InverseMass>& inv,
                      const NlgsSettings& settings) {
  NlgsResult result;
  if (rows.empty()) return result;
  // Warm start: the velocities start from the free ones plus the warm-start impulses' effect.
  for (const ContactRow& row : rows) apply_impulse(row, row.r, inv, v);
  // At least one sweep (as Siconos' and LMGC90's NLGS): the error is relative to the largest of
  // |q|, |r|, |u|, so a stale warm start beside a wide-open gap (q_n = g/h) could pass unswept.
  result.error = INFINITY;
  // The full error costs about half a sweep, so it is evaluated at sweeps chosen from the
  // convergence rate seen so far: every sweep at first, then at the predicted sweep, never more
  // than iterations/8 ahead (at most ~12% extra sweeps when the prediction is off). A step never
  // stops on a stale error: the exit error is always evaluated at the exit sweep.
  int next_check = 1, last_check = 0;
  double last_error = INFINITY;
  while (result.error > settings.tolerance && result.iterations < settings.max_iterations) {
    for (std::size_t k = 0; k < rows.size(); ++k) {
      ContactRow& row = rows[k];
      // The rows stream through the cache once per sweep: ask for one a few rows ahead.
      if (k + prefetch_ahead < rows.size()) {
        const char* ahead = reinterpret_cast<const char*>(&rows[k + prefetch_ahead]);
        for (std::size_t line = 0; line < sizeof(ContactRow); line += 64) __builtin_prefetch(ahead + line);
      }
      // Local problem u = W r + q_loc with the other points' impulses frozen.
      const Vec3 u = local_velocity(row, v);
      Vec3 qloc = u - row.local.W * row.r;
      Vec3 r;
      if (row.shift == 0) {
        row.status = solve_local_coulomb(row.local, qloc, r, row.slip_rate);
      } else {
        // Bond point: shifted impulse r~ = r + s e_n; an elastic one's compliant velocity u + C r.
        qloc += joint_velocity(row, row.r);
        qloc -= row.shift * row.local.W.col(0);
        row.status = solve_local_coulomb(row.local, qloc, r, row.slip_rate);
        r[0] -= row.shift;
      }
      const Vec3 dr = r - row.r;
      row.r = r;
      apply_impulse(row, dr, inv, v);
    }
    ++result.iterations;
    if (result.iterations < next_check && result.iterations < settings.max_iterations) continue;
    result.error = settings.criterion == StopCriterion::velocity
                       ? velocity_error(rows, v, settings.velocity_scale, settings.tolerance, &result.scale, &result.worst_row)
                       : nlgs_error(rows, v, settings.tolerance, &result.scale);
    if (!std::isfinite(result.error)) break;
    int ahead = 1;
    if (result.error < last_error && last_check > 0) {
      const double rate = std::log(result.error / last_error) / (result.iterations - last_check);
      const double predicted = std::log(settings.tolerance / result.error) / rate;
      ahead = int(std::clamp(predicted, 1.0, std::max(1.0, result.iterations / 8.0)));
    }
    last_check = result.iterations;
    last_error = result.error;
    next_check = result.iterations + ahead;
  }
  result.converged = result.error <= settings.tolerance;
  return result;
}

}  // namespace grainbreak
