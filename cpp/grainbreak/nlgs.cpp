// NLGS sweeps on body velocities (never assembling the global Delassus matrix).
#include "grainbreak/nlgs.hpp"

#include "grainbreak/stick_polish.hpp"
#include "grainbreak/thread_pool.hpp"

#include <algorithm>
#include <cfloat>
#include <cmath>
#include <limits>

#include <Eigen/Cholesky>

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
    // A point of non-finite velocity or error makes the error NaN (the comparison below would skip
    // it: a polish that overflowed a body's velocity then looked like an improvement).
    if (!std::isfinite(e2) || !std::isfinite(point_speed2)) {
      if (scale_out) *scale_out = std::sqrt(V2);
      if (worst_out) *worst_out = int(k);
      return std::numeric_limits<double>::quiet_NaN();
    }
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

namespace {

// Row k of a face manifold is loaded while its law wants it open (u~_n = u[0] > 0 with r_n > 0).
// Its impulse moves to the group's closed points (u~_n at most half of row k's, none sliding):
// their normal impulses change by the least-norm amounts that keep sum r_n and sum r_n d (d:
// in-plane offsets), and the tangential impulses of k and the receivers are re-distributed with
// the same sum and torsion. The resultant force and moment of the pair, hence every velocity,
// stay (they are updated by the exact impulse changes all the same), up to the clamps that keep
// each receiver at r_n >= 0 and in its cone (at most u~_n / W_nn, one local solve's change).
// Without it, NLGS moves such a load between the points of a rigid face (W's null space) by
// u~_n / W_nn per sweep: a point of gap 1e-11 m under a block of the aqueduct stalled a step at
// the velocity tolerance for thousands of sweeps (issue 11, docs/design.md). Returns whether it moved.
bool unload_open_point(std::vector<ContactRow>& rows, int k, const Vec3& uk, const RowGroups& groups,
                       const std::vector<InverseMass>& inv, std::vector<Vec6>& v) {
  const int g = groups.group_of[k];
  const int begin = groups.offsets[g], end = groups.offsets[g + 1];
  ContactRow& row = rows[k];
  const Vec3 t1 = row.basis.row(1).transpose(), t2 = row.basis.row(2).transpose();
  const Vec3 pk = groups.points[k];
  int receivers[8], m = 0;
  for (int i = begin; i < end && m < 8; ++i) {
    const int j = groups.rows[i];
    if (j == k) continue;
    const ContactRow& other = rows[j];
    if (other.status == ContactStatus::slide) return false;
    if (local_velocity(other, v)[0] > 0.5 * uk[0]) continue;
    receivers[m++] = j;
  }
  if (m < 3) return false;
  // In-plane offsets (t1, t2 coordinates) of the receivers from point k.
  double x[8], y[8];
  for (int i = 0; i < m; ++i) {
    const Vec3 d = groups.points[receivers[i]] - pk;
    x[i] = d.dot(t1);
    y[i] = d.dot(t2);
  }
  // Normal: A dn = (r_n, 0, 0) with A rows (1, x_i, y_i) over i; least norm dn = A^T (A A^T)^-1 b.
  Mat3 AAt = Mat3::Zero();
  for (int i = 0; i < m; ++i) {
    const Vec3 a(1, x[i], y[i]);
    AAt += a * a.transpose();
  }
  const Eigen::LDLT<Mat3> normal_solve(AAt);
  if (normal_solve.info() != Eigen::Success || !(std::abs(AAt.determinant()) > 1e-12 * std::pow(AAt.trace(), 3)))
    return false;
  const Vec3 ln = normal_solve.solve(Vec3(row.r[0], 0, 0));
  // Normal impulses, a receiver driven below zero clamped to zero (the warm-started moment can be
  // a little off the one the closed points carry).
  Vec3 next[8];
  double clamped = 0, R = 0, cop_x = 0, cop_y = 0;
  for (int i = 0; i < m; ++i) {
    const double rn = rows[receivers[i]].r[0] + ln[0] + ln[1] * x[i] + ln[2] * y[i];
    next[i][0] = std::max(rn, 0.0);
    clamped += next[i][0] - rn;
    R += next[i][0];
    cop_x += next[i][0] * x[i];
    cop_y += next[i][0] * y[i];
  }
  if (!(R > 0)) return false;
  cop_x /= R;
  cop_y /= R;
  // Tangential impulses of point k and the receivers, re-distributed with the same sum T and
  // torsion: T in proportion to the new normal impulses, plus lambda n x (p - g) about the
  // receivers' centroid g (no net force) for the torsion that part lacks.
  double Tx = row.r[1], Ty = row.r[2], gx = 0, gy = 0;
  for (int i = 0; i < m; ++i) {
    Tx += rows[receivers[i]].r[1];
    Ty += rows[receivers[i]].r[2];
    gx += x[i] / m;
    gy += y[i] / m;
  }
  double torsion = -gx * row.r[2] + gy * row.r[1], spread = 0;  // point k sits at the origin
  for (int i = 0; i < m; ++i) {
    const Vec3& r = rows[receivers[i]].r;
    torsion += (x[i] - gx) * r[2] - (y[i] - gy) * r[1];
    spread += (x[i] - gx) * (x[i] - gx) + (y[i] - gy) * (y[i] - gy);
  }
  const double lambda = (torsion - ((cop_x - gx) * Ty - (cop_y - gy) * Tx)) / spread;
  for (int i = 0; i < m; ++i) {
    next[i][1] = Tx * next[i][0] / R - lambda * (y[i] - gy);
    next[i][2] = Ty * next[i][0] / R + lambda * (x[i] - gx);
    // A receiver pushed outside its cone is brought back to it.
    const double rt = std::hypot(next[i][1], next[i][2]), limit = rows[receivers[i]].mu * next[i][0];
    if (rt > limit) {
      clamped += rt - limit;
      next[i].tail<2>() *= limit / rt;
    }
  }
  // The clamps change the pair's resultant: accepted up to what the point's own local solve would
  // change (u~_n / W_nn), so that the move never shakes the bodies more than a sweep does.
  if (!(clamped <= uk[0] * row.local.inv_Wnn)) return false;
  for (int i = 0; i < m; ++i) {
    ContactRow& other = rows[receivers[i]];
    const Vec3 dr = next[i] - other.r;
    other.r = next[i];
    apply_impulse(other, dr, inv, v);
  }
  apply_impulse(row, -row.r, inv, v);
  row.r.setZero();
  return true;
}

}  // namespace

// How many rows ahead the sweep prefetches (a row is ~9 cache lines).
constexpr std::size_t prefetch_ahead = 2;

NlgsResult solve_nlgs(std::vector<ContactRow>& rows, std::vector<Vec6>& v, const std::vector<InverseMass>& inv,
                      const NlgsSettings& settings, const RowGroups* groups, StickPolish* polish,
                      const SweepColours* colours) {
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
  int next_check = 1, last_check = 0, next_polish = 1;
  std::vector<Vec3> saved_r;
  std::vector<ContactStatus> saved_status;
  std::vector<Vec6> saved_v;
  double last_error = INFINITY;
  // This step's polishes above tolerance: asked of the back-off once (-1: not yet), then whether
  // one was tried and one kept (StickPolish::Backoff).
  int converge_due = -1;
  bool converge_tried = false, converge_kept = false;
  // A loaded point of a face manifold is handed over only where its law's violation u~_n exceeds
  // the velocity resolution tolerance x V (below it, the stopping test cannot see it).
  const double open_threshold = settings.tolerance * settings.velocity_scale;
  while (result.error > settings.tolerance && result.iterations < settings.max_iterations) {
    // Only near the solution (the last error within 10 x tolerance): the hand-over assumes the
    // manifold's closed points already hold the bodies; far from it (a cold start) it moved the
    // aqueduct's blocks more (docs/design.md).
    const bool hand_over = groups && last_error <= 10 * settings.tolerance;
    // One row's local solve, u = W r + q_loc with the other points' impulses frozen.
    // Inlined into the serial sweep (a call per row there cost the step ~5 % of its CPU).
    const auto solve_row = [&](std::size_t k) GRAINBREAK_ALWAYS_INLINE {
      ContactRow& row = rows[k];
      Vec3 u = local_velocity(row, v);
      if (hand_over && u[0] > open_threshold && row.r[0] > 0 && groups->group_of[k] >= 0 &&
          unload_open_point(rows, int(k), u, *groups, inv, v))
        u = local_velocity(row, v);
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
    };
    // Rows [begin, end) in order. The rows stream through the cache once per sweep: ask for one a
    // few rows ahead.
    const auto sweep = [&](std::size_t begin, std::size_t end) GRAINBREAK_ALWAYS_INLINE {
      for (std::size_t k = begin; k < end; ++k) {
        if (k + prefetch_ahead < end) {
          const char* ahead = reinterpret_cast<const char*>(&rows[k + prefetch_ahead]);
          for (std::size_t line = 0; line < sizeof(ContactRow); line += 64) __builtin_prefetch(ahead + line);
        }
        solve_row(k);
      }
    };
    if (!colours || !colours->pool) {
      sweep(0, rows.size());
    } else {
      const std::vector<int>& offsets = *colours->offsets;
      for (std::size_t c = 0; c + 1 < offsets.size(); ++c) {
        const std::size_t first = std::size_t(offsets[c]);
        colours->pool->parallel_for(std::size_t(offsets[c + 1]) - first, 256,
                                    [&](std::size_t b, std::size_t e) { sweep(first + b, first + e); });
      }
    }
    ++result.iterations;
    if (result.iterations < next_check && result.iterations < settings.max_iterations) continue;
    const auto evaluate = [&]() {
      result.error = settings.criterion == StopCriterion::velocity
                         ? velocity_error(rows, v, settings.velocity_scale, settings.tolerance, &result.scale,
                                          &result.worst_row)
                         : nlgs_error(rows, v, settings.tolerance, &result.scale);
    };
    evaluate();
    if (!std::isfinite(result.error)) break;
    // Stick polish: kept only where it lowers the error; else the impulses and velocities go back.
    // A converged step may still keep velocities up to tolerance x V (NLGS's residual): with the
    // polish on, rest alone is tried there too (no factorisation where the last step's rest still
    // holds; backing off where it fails, see StickPolish::Backoff), so that a static structure
    // keeps no residual motion (the tower drifted 3.4e-6 of a size in 10^4 steps by such steps)
    // and its poses stay the same bit for bit (docs/design.md).
    const bool above = result.error > settings.tolerance;
    const bool settle = polish && settings.polish && !above && polish->settle.due();
    // Above tolerance, the polishes back off by the same rule, counted in steps (rejected ones
    // cost a factorisation each and may never help, e.g. Siconos' criterion at 1e-6).
    if (polish && settings.polish && above && result.iterations >= next_polish && converge_due < 0)
      converge_due = polish->converge.due();
    const bool converge = above && converge_due == 1;
    if (polish && settings.polish && (converge || settle) && result.iterations >= next_polish) {
      converge_tried |= converge;
      next_polish = 2 * result.iterations;
      const NlgsResult before = result;
      int factorized = 0;
      saved_r.resize(rows.size());
      saved_status.resize(rows.size());
      for (std::size_t k = 0; k < rows.size(); ++k) saved_r[k] = rows[k].r, saved_status[k] = rows[k].status;
      saved_v = v;
      // Rest with cone-feasible least-norm impulses first, then the change from NLGS's iterate (its
      // cones kept), then the whole impulses by active-set rounds.
      for (const int variant : {0, 1, 2}) {
        if (variant > 0 && !above) break;
        const double open_speed = settings.tolerance * settings.velocity_scale;
        const PolishResult pr = variant == 0 ? polish->rest(rows, v, inv, open_speed)
                                             : polish->polish(rows, v, inv, open_speed, variant == 2);
        factorized += pr.factorizations;
        if (pr.applied) evaluate();
        // Kept where it lowers the error; a converged step's rest where the step stays converged.
        const bool kept = pr.applied && (settle ? result.error <= settings.tolerance : result.error < before.error);
        if (settle) polish->settle.record(kept);
        if (kept) {
          converge_kept |= converge;
          ++result.polishes;
          break;
        }
        result = before;
        for (std::size_t k = 0; k < rows.size(); ++k) rows[k].r = saved_r[k], rows[k].status = saved_status[k];
        v = saved_v;
      }
      result.factorizations = before.factorizations + factorized;
    }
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
  if (converge_tried) polish->converge.record(converge_kept);
  result.converged = result.error <= settings.tolerance;
  return result;
}

}  // namespace grainbreak
