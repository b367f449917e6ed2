// Exact solution of the single-point Signorini-Coulomb problem.
//
// Closed contact (u_n = 0) eliminates r_n:  r_n = c - g.r_t,  u_t = A r_t + b  (2-vectors, t-plane)
// with A = W_tt - W_tn W_nt / W_nn (Schur complement), b = q_t - W_tn q_n / W_nn, c = -q_n / W_nn,
// g = W_nt / W_nn.
//   stick:  u_t = 0            ->  r_t = -A^{-1} b, admissible when |r_t| <= mu r_n;
//   slide:  u_t = -s r_t, s > 0 (the slip velocity opposes r_t)  ->  r_t(s) = -(A + s I)^{-1} b,
//           and |r_t(s)| = mu r_n(s) = mu (c - g.r_t(s)): one scalar equation in the slip rate s.
// H(s) = mu r_n(s) - |r_t(s)| is < 0 at s = 0 when stick is not admissible and tends to mu c > 0 as
// s -> infinity, so a root is bracketed; it is found by Newton on G(s) = 1/|r_t| - 1/(mu r_n)
// (nearly linear in s, the Moré-Sorensen trick) safeguarded by bisection on the sign of H. Every s
// in the bracket gives u_n = 0 and u_t antiparallel to r_t exactly; only |r_t| = mu r_n is iterated,
// to round-off. No trigonometry, a 2x2 solve per iteration.
#include "grainbreak/local_solver.hpp"

#include <Eigen/LU>
#include <cmath>
#include <limits>

namespace grainbreak {

namespace {

using Vec2 = Eigen::Vector2d;
using Mat2 = Eigen::Matrix2d;

struct ClosedContact {
  Mat2 A;
  Vec2 b, g;
  double c = 0, mu = 0;

  // r_t(s) = -(A + sI)^{-1} b, its derivative -(A + sI)^{-1} r_t, and r_n(s) = c - g.r_t.
  // Needs det(A + sI) > 0, true for s >= 0 once det A > 0 and tr A > 0 (checked by the caller).
  void eval(double s, Vec2& rt, Vec2& drt, double& rn) const {
    const double m00 = A(0, 0) + s, m11 = A(1, 1) + s, m01 = A(0, 1), m10 = A(1, 0);
    const double inv_det = 1.0 / (m00 * m11 - m01 * m10);
    rt[0] = -(m11 * b[0] - m01 * b[1]) * inv_det;
    rt[1] = -(m00 * b[1] - m10 * b[0]) * inv_det;
    drt[0] = -(m11 * rt[0] - m01 * rt[1]) * inv_det;
    drt[1] = -(m00 * rt[1] - m10 * rt[0]) * inv_det;
    rn = c - g.dot(rt);
  }
};

Vec3 to_impulse(double rn, const Vec2& rt) { return Vec3(rn, rt[0], rt[1]); }

// Slip rate s > 0 with |r_t(s)| = mu r_n(s), given H(0) < 0; `guess` (e.g. the slip rate this
// contact had in the previous sweep) only sets where Newton starts, never the result.
double solve_slip_rate(const ClosedContact& p, double guess) {
  constexpr double eps = std::numeric_limits<double>::epsilon();
  constexpr double inf = std::numeric_limits<double>::infinity();
  Vec2 rt, drt;
  double rn;
  double lo = 0, hi = inf;
  // Where to look for an upper end: |r_t(s)| ~ |b|/s for large s.
  const double expand_from = p.b.norm() / (p.mu * p.c) + p.A.cwiseAbs().maxCoeff();
  double s = (guess > 0 && guess < inf) ? guess : 0.0;
  for (int it = 0; it < 2300; ++it) {
    p.eval(s, rt, drt, rn);
    const double nrt = rt.norm();
    const double h = p.mu * rn - nrt;
    if (h == 0) return s;
    if (h < 0) lo = std::max(lo, s);
    else hi = std::min(hi, s);
    // Newton on G = 1/|r_t| - 1/(mu r_n), nearly linear in s; safeguarded by the bracket.
    double next = std::numeric_limits<double>::quiet_NaN();
    if (rn > 0 && nrt > 0) {
      const double G = 1.0 / nrt - 1.0 / (p.mu * rn);
      const double dG = -rt.dot(drt) / (nrt * nrt * nrt) - p.g.dot(drt) / (p.mu * rn * rn);
      next = s - G / dG;
    }
    if (!(next > lo && next < hi)) {
      if (hi == inf) next = lo > 0 ? 4 * lo : expand_from;
      else next = (lo > 0 && hi > 4 * lo) ? std::sqrt(lo * hi) : 0.5 * (lo + hi);
    }
    if (std::abs(next - s) <= 2 * eps * next || (hi < inf && hi - lo <= 2 * eps * hi)) return next;
    s = next;
  }
  return s;
}

}  // namespace

// sqrt(x^2 + y^2) rather than std::hypot (several times slower); impulses and velocities are far
// from the 1e154 where the square overflows.
Vec3 project_on_cone(const Vec3& r, double mu) {
  const double normT = std::sqrt(r[1] * r[1] + r[2] * r[2]);
  if (mu * normT <= -r[0]) return Vec3::Zero();
  if (normT <= mu * r[0]) return r;
  const double rn = (r[0] + mu * normT) / (1.0 + mu * mu);
  return Vec3(rn, mu * rn * r[1] / normT, mu * rn * r[2] / normT);
}

double local_error_squared(const Vec3& r, const Vec3& u, double mu) {
  const double normUT = std::sqrt(u[1] * u[1] + u[2] * u[2]);
  const Vec3 x(r[0] - (u[0] + mu * normUT), r[1] - u[1], r[2] - u[2]);
  return (r - project_on_cone(x, mu)).squaredNorm();
}

ContactStatus solve_local_coulomb(const Mat3& W, const Vec3& q, double mu, Vec3& r) {
  double slip_rate = 0;
  return solve_local_coulomb(W, q, mu, r, slip_rate);
}

ContactStatus solve_local_coulomb(const Mat3& W, const Vec3& q, double mu, Vec3& r, double& slip_rate) {
  // Open: r = 0 leaves u = q with u_n >= 0.
  if (q[0] >= 0) {
    r.setZero();
    return ContactStatus::open;
  }
  const double Wnn = W(0, 0);
  // Frictionless: normal impulse only.
  if (mu == 0) {
    r = Vec3(-q[0] / Wnn, 0, 0);
    const double ut1 = W(1, 0) * r[0] + q[1], ut2 = W(2, 0) * r[0] + q[2];
    return (ut1 == 0 && ut2 == 0) ? ContactStatus::stick : ContactStatus::slide;
  }
  ClosedContact p;
  const Vec2 Wtn(W(1, 0), W(2, 0));
  const Vec2 Wnt(W(0, 1), W(0, 2));
  p.A = W.block<2, 2>(1, 1) - Wtn * Wnt.transpose() / Wnn;
  p.b = Vec2(q[1], q[2]) - Wtn * (q[0] / Wnn);
  p.c = -q[0] / Wnn;
  p.g = Wnt / Wnn;
  p.mu = mu;
  if (!(p.A.determinant() > 0 && p.A.trace() > 0)) {
    // Not reachable for a W whose symmetric part is positive definite and symmetric W; kept
    // exact for any invertible W: stick by LU, else report the stick impulse's failure.
    const Vec3 stick = -W.partialPivLu().solve(q);
    if (stick[0] > 0 && std::hypot(stick[1], stick[2]) <= mu * stick[0]) {
      r = stick;
      return ContactStatus::stick;
    }
    throw NumericalError("local Coulomb problem: the tangential Schur complement of W is not positive definite");
  }
  Vec2 rt, drt;
  double rn;
  // Stick: u = 0, i.e. s = 0.
  p.eval(0.0, rt, drt, rn);
  if (rn > 0 && rt.norm() <= mu * rn) {
    r = to_impulse(rn, rt);
    return ContactStatus::stick;
  }
  // Slide.
  const double s = solve_slip_rate(p, slip_rate);
  slip_rate = s;
  p.eval(s, rt, drt, rn);
  r = to_impulse(rn, rt);
  return ContactStatus::slide;
}

}  // namespace grainbreak
