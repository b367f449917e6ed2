// Nonlinear Gauss-Seidel over the contact and bond points of a World step (MODEL.md §6).
#pragma once
#include <vector>

#include "grainbreak/local_solver.hpp"

namespace grainbreak {

using Mat36 = Eigen::Matrix<double, 3, 6>;
using Mat63 = Eigen::Matrix<double, 6, 3>;

// One point of the step's problem: u = Ja va + Jb vb + bias (local frame n, t1, t2), v += G dr.
struct ContactRow {
  int a = -1, b = -1;         // bodies (A gets -impulse, B +impulse)
  bool a_moves = false, b_moves = false;        // body velocity may be non-zero
  bool a_responds = false, b_responds = false;  // body velocity changes with impulses
  Mat36 Ja, Jb;               // local velocity Jacobians
  Mat63 Ga, Gb;               // M^-1 J^T: velocity change per unit local impulse
  LocalProblem local;         // Delassus block W of this point (local.W) and what its solve reuses
  double slip_rate = 0;       // warm start of the slide solve
  // (max(0, gap)/h, 0, 0): an open gap may close within the step.
  Vec3 bias = Vec3::Zero();
  Vec3 q = Vec3::Zero();      // free local velocity, bias included
  Vec3 r = Vec3::Zero();      // impulse (n, t1, t2), warm-started
  double mu = 0;              // friction (bond: c_t / c_n); set before local = make_local_problem(W, mu)
  double shift = 0;           // bond: c_n S h (tension it can carry, as an impulse); 0 for contacts
  ContactStatus status = ContactStatus::open;
};

// The point's local velocity u = Ja va + Jb vb + bias for body velocities v.
inline Vec3 local_velocity(const ContactRow& row, const std::vector<Vec6>& v) {
  Vec3 u = row.bias;
  if (row.a_moves) u.noalias() += row.Ja * v[row.a];
  if (row.b_moves) u.noalias() += row.Jb * v[row.b];
  return u;
}

// Solver settings with their defaults.
struct NlgsSettings {
  double tolerance = 1e-4;   // on the MODEL.md §6 error
  int max_iterations = 1000;  // sweeps
};

struct NlgsResult {
  int iterations = 0;
  double error = 0;
  double scale = 0;  // the error's normalisation max(|q|, |r|, |u|) at exit
  bool converged = true;
};

// Sweeps until the error is below tolerance. `velocities` (6 per body: linear, angular) enter as
// the free velocities and leave as the end-of-step velocities (warm-start impulses r included).
// Rows of fixed-fixed pairs must not be given.
NlgsResult solve_nlgs(std::vector<ContactRow>& rows, std::vector<Vec6>& velocities,
                      const NlgsSettings& settings);

// MODEL.md §6 error of the current impulses and velocities (shifted variables on bond points);
// `scale` receives the normalisation max(|q|, |r|, |u|), floored at the round-off of the carried
// velocities over the tolerance.
double nlgs_error(const std::vector<ContactRow>& rows, const std::vector<Vec6>& velocities, double tolerance,
                  double* scale = nullptr);

}  // namespace grainbreak
