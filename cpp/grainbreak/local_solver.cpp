// Exact solution of the single-point Signorini-Coulomb problem.
//
// With r_n eliminated through u_n = 0, a sliding solution satisfies (2-vectors, t-plane)
//   r_t = rho d,  |d| = 1,  r_n = c - g.r_t,  rho = mu r_n = mu c / (1 + mu g.d),
//   u_t = A r_t + b  anti-parallel to d,
// with A = W_tt - W_tn W_nt / W_nn (Schur complement), b = q_t - W_tn q_n / W_nn,
// c = -q_n / W_nn and g = W_nt / W_nn. This leaves one scalar equation in the slip angle phi:
//   f(phi) = cross(u_t(phi), d(phi)) = 0  with  u_t . d < 0.
#include "grainbreak/local_solver.hpp"

#include <Eigen/LU>
#include <cmath>

namespace grainbreak {

namespace {

using Vec2 = Eigen::Vector2d;
using Mat2 = Eigen::Matrix2d;

inline double cross2(const Vec2& x, const Vec2& y) { return x[0] * y[1] - x[1] * y[0]; }

struct SlideProblem {
  Mat2 A;
  Vec2 b, g;
  double c, mu;

  // rho(phi); returns false where the denominator 1 + mu g.d is not positive.
  bool rho(const Vec2& d, double& value) const {
    const double den = 1.0 + mu * g.dot(d);
    if (!(den > 1e-300)) return false;
    value = mu * c / den;
    return true;
  }
  // f(phi) and f'(phi).
  bool residual(double phi, double& f, double& df) const {
    const Vec2 d(std::cos(phi), std::sin(phi));
    const Vec2 dp(-d[1], d[0]);
    double r;
    if (!rho(d, r)) return false;
    const double den = 1.0 + mu * g.dot(d);
    const double drho = -mu * c * mu * g.dot(dp) / (den * den);
    const Vec2 Ad = A * d, Adp = A * dp;
    f = r * cross2(Ad, d) + cross2(b, d);
    df = drho * cross2(Ad, d) + r * (cross2(Adp, d) + cross2(Ad, dp)) + cross2(b, dp);
    return true;
  }
  // A root is a solution when rho > 0 and u_t points against d.
  bool admissible(double phi) const {
    const Vec2 d(std::cos(phi), std::sin(phi));
    double r;
    if (!rho(d, r) || !(r > 0)) return false;
    const Vec2 ut = r * (A * d) + b;
    return ut.dot(d) <= 0;
  }
};

Vec3 slide_impulse(const SlideProblem& p, double phi) {
  const Vec2 d(std::cos(phi), std::sin(phi));
  double rho = 0;
  p.rho(d, rho);
  return Vec3(rho / p.mu, rho * d[0], rho * d[1]);
}

// Newton on phi from a guess; falls back to a bracketing scan of [0, 2 pi) with bisection.
double solve_slip_angle(const SlideProblem& p, double phi0) {
  double phi = phi0;
  for (int it = 0; it < 30; ++it) {
    double f, df;
    if (!p.residual(phi, f, df) || df == 0) break;
    const double step = f / df;
    if (!std::isfinite(step) || std::abs(step) > 1.0) break;
    phi -= step;
    if (std::abs(step) < 1e-15) {
      if (p.admissible(phi)) return phi;
      break;
    }
  }
  if (p.admissible(phi)) {
    double f, df;
    if (p.residual(phi, f, df) && std::abs(f) < 1e-13 * (p.b.norm() + 1e-300)) return phi;
  }
  // Scan for sign changes of f among admissible angles, then bisect to round-off.
  constexpr int samples = 72;
  const double two_pi = 2.0 * M_PI;
  double best_phi = phi0, best_f = INFINITY;
  double prev_phi = phi0, prev_f = 0, df = 0;
  bool prev_ok = p.residual(prev_phi, prev_f, df);
  for (int k = 1; k <= samples; ++k) {
    const double cur_phi = phi0 + two_pi * k / samples;
    double cur_f;
    const bool ok = p.residual(cur_phi, cur_f, df);
    if (ok && prev_ok && (prev_f == 0 || (prev_f < 0) != (cur_f < 0))) {
      double lo = prev_phi, hi = cur_phi, flo = prev_f;
      for (int it = 0; it < 200 && hi - lo > 1e-16 * (1 + std::abs(lo)); ++it) {
        const double mid = 0.5 * (lo + hi);
        double fm;
        if (!p.residual(mid, fm, df)) break;
        if ((fm < 0) == (flo < 0)) {
          lo = mid;
          flo = fm;
        } else {
          hi = mid;
        }
      }
      const double root = 0.5 * (lo + hi);
      double fr;
      if (p.admissible(root) && p.residual(root, fr, df) && std::abs(fr) < best_f) {
        best_f = std::abs(fr);
        best_phi = root;
      }
    }
    prev_phi = cur_phi;
    prev_f = cur_f;
    prev_ok = ok;
  }
  return best_phi;
}

}  // namespace

Vec3 project_on_cone(const Vec3& r, double mu) {
  const double normT = std::hypot(r[1], r[2]);
  if (mu * normT <= -r[0]) return Vec3::Zero();
  if (normT <= mu * r[0]) return r;
  const double rn = (r[0] + mu * normT) / (1.0 + mu * mu);
  return Vec3(rn, mu * rn * r[1] / normT, mu * rn * r[2] / normT);
}

double local_error_squared(const Vec3& r, const Vec3& u, double mu) {
  const double normUT = std::hypot(u[1], u[2]);
  const Vec3 x(r[0] - (u[0] + mu * normUT), r[1] - u[1], r[2] - u[2]);
  return (r - project_on_cone(x, mu)).squaredNorm();
}

ContactStatus solve_local_coulomb(const Mat3& W, const Vec3& q, double mu, Vec3& r) {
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
  // Stick: u = 0. W need not be symmetric (fclib's Delassus matrices are not exactly): a general
  // pivoted LU, never LDLT, which would read only one triangle.
  const Vec3 stick = -W.partialPivLu().solve(q);
  if (stick[0] > 0 && std::hypot(stick[1], stick[2]) <= mu * stick[0]) {
    r = stick;
    return ContactStatus::stick;
  }
  // Slide: one equation in the slip angle.
  SlideProblem p;
  const Vec2 Wtn(W(1, 0), W(2, 0));
  const Vec2 Wnt(W(0, 1), W(0, 2));
  p.A = W.block<2, 2>(1, 1) - Wtn * Wnt.transpose() / Wnn;
  p.b = Vec2(q[1], q[2]) - Wtn * (q[0] / Wnn);
  p.c = -q[0] / Wnn;
  p.g = Wnt / Wnn;
  p.mu = mu;
  const double nb = p.b.norm();
  const double phi0 = nb > 0 ? std::atan2(-p.b[1], -p.b[0]) : std::atan2(stick[2], stick[1]);
  r = slide_impulse(p, solve_slip_angle(p, phi0));
  return ContactStatus::slide;
}

}  // namespace grainbreak
