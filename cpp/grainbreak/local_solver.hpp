// The exact 3x3 Signorini-Coulomb problem of one contact point (MODEL.md §4, §6).
#pragma once
#include <cmath>

#include "grainbreak/types.hpp"

namespace grainbreak {

enum class ContactStatus : int8_t { open = 0, stick = 1, slide = 2 };

// Solves  u = W r + q,  0 <= r_n _|_ u_n >= 0,  |r_t| <= mu r_n,  r_t = -mu r_n u_t/|u_t| if u_t != 0,
// with W symmetric positive definite (normal component first). Returns the status; r is exact to
// round-off (open / stick in closed form, slide by a bracketed Newton iteration on the slip rate).
// W need not be symmetric; its symmetric part must be positive definite.
ContactStatus solve_local_coulomb(const Mat3& W, const Vec3& q, double mu, Vec3& r);

// The same, with the slip rate s (u_t = -s r_t) as a hint in and, when it slides, the solution's
// out (left unchanged otherwise): a warm start for repeated solves of one contact (NLGS sweeps). The hint only decides
// where the iteration starts; the result is the same exact solution.
ContactStatus solve_local_coulomb(const Mat3& W, const Vec3& q, double mu, Vec3& r, double& slip_rate);

// What the local solve of one contact needs that depends on W and mu only (not on q): built once
// per contact by make_local_problem, reused over NLGS sweeps. The overload below taking it gives
// the same result as solve_local_coulomb(W, q, mu, r, slip_rate) (the same arithmetic).
struct LocalProblem {
  Mat3 W;
  Eigen::Matrix2d A;      // Schur complement W_tt - W_tn W_nt / W_nn
  Eigen::Matrix2d A_inverse;  // A^-1 (the stick solve; only when regular)
  Eigen::Vector2d g;      // W_nt / W_nn
  Eigen::Vector2d Wtn;    // W_tn
  double inv_Wnn = 0;     // 1 / W_nn
  double mu = 0;
  double lambda_min = 0;  // smallest eigenvalue of A's symmetric part (bounds the slip rate)
  double A_norm = 0;      // Frobenius norm of A, >= its largest singular value (bounds it too)
  bool regular = false;   // det A > 0 and tr A > 0 (else the degenerate branch)
};

LocalProblem make_local_problem(const Mat3& W, double mu);

// The closed-contact branches (frictionless, degenerate W, slide), out of line; called by the
// inline solve below once open and stick are ruled out.
ContactStatus solve_local_coulomb_closed(const LocalProblem& P, const Vec3& q, Vec3& r, double& slip_rate);

// Open and stick (the frequent branches) inline, so that an NLGS sweep pays no call for them.
inline ContactStatus solve_local_coulomb(const LocalProblem& P, const Vec3& q, Vec3& r, double& slip_rate) {
  // Open: r = 0 leaves u = q with u_n >= 0.
  if (q[0] >= 0) {
    r.setZero();
    return ContactStatus::open;
  }
  // Stick: u = 0 with r_n = c - g.r_t, r_t = -A^-1 b (b = q_t + W_tn c, c = -q_n / W_nn), admissible
  // when r_n > 0 and |r_t| <= mu r_n. Precomputed inverses and the squared cone test keep
  // divisions and square roots off this path.
  if (P.regular && P.mu > 0) {
    const double c = -q[0] * P.inv_Wnn;
    const Eigen::Vector2d rt = -(P.A_inverse * (Eigen::Vector2d(q[1], q[2]) + P.Wtn * c));
    const double rn = c - P.g.dot(rt);
    if (rn > 0 && rt.squaredNorm() <= (P.mu * rn) * (P.mu * rn)) {
      r = Vec3(rn, rt[0], rt[1]);
      return ContactStatus::stick;
    }
  }
  return solve_local_coulomb_closed(P, q, r, slip_rate);
}

// Projection onto the cone K = {|r_t| <= mu r_n}. Inline: the per-sweep error check calls it for
// every contact.
// sqrt(x^2 + y^2) rather than std::hypot (several times slower); impulses and velocities are far
// from the 1e154 where the square overflows.
inline Vec3 project_on_cone(const Vec3& r, double mu) {
  const double normT = std::sqrt(r[1] * r[1] + r[2] * r[2]);
  if (mu * normT <= -r[0]) return Vec3::Zero();
  if (normT <= mu * r[0]) return r;
  const double rn = (r[0] + mu * normT) / (1.0 + mu * mu);
  return Vec3(rn, mu * rn * r[1] / normT, mu * rn * r[2] / normT);
}

// Squared norm of Siconos' natural-map residual of one point (fc3d_compute_error, MODEL.md §6):
// e = r - P_K(r - (u + mu |u_t| e_n)).
inline double local_error_squared(const Vec3& r, const Vec3& u, double mu) {
  const double normUT = std::sqrt(u[1] * u[1] + u[2] * u[2]);
  const Vec3 x(r[0] - (u[0] + mu * normUT), r[1] - u[1], r[2] - u[2]);
  return (r - project_on_cone(x, mu)).squaredNorm();
}

}  // namespace grainbreak
