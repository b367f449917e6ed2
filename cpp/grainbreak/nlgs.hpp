// Nonlinear Gauss-Seidel over the contact and bond points of a World step (MODEL.md §6).
#pragma once
#include <vector>

#include "grainbreak/body.hpp"
#include "grainbreak/local_solver.hpp"

namespace grainbreak {

class StickPolish;
class ThreadPool;

// One point of the step's problem between bodies a and b, with its local frame (n, t1, t2) and
// lever arms ra, rb from the centres of mass:
//   u = basis (vb - va) + arm_b wb - arm_a wa + bias,
// and a local impulse r acting as +basis^T r on b (torque arm_b^T r) and its opposite on a. The
// body-side factors (inverse masses) live with the bodies, so a row keeps only what is its own:
// about half the bytes of storing J and M^-1 J^T per side, which the sweep streams every pass.
struct ContactRow {
  int a = -1, b = -1;         // bodies (A gets -impulse, B +impulse)
  bool a_moves = false, b_moves = false;        // body velocity may be non-zero
  bool a_responds = false, b_responds = false;  // body velocity changes with impulses
  ContactStatus status = ContactStatus::open;
  Mat3 basis;                 // rows n, t1, t2 (world)
  Mat3 arm_a, arm_b;          // rows ra x n, ra x t1, ra x t2 (and rb x ...)
  // Elastic bond point: the compliance C = diag(c_n, c_t, c_t) of its joint (s/kg); the local
  // problem is then u~ = u + C r = (W + C) r + q, local.W holding W + C. 0 otherwise.
  double compliance_n = 0, compliance_t = 0;
  LocalProblem local;         // Delassus block W of this point (local.W) and what its solve reuses
  double slip_rate = 0;       // warm start of the slide solve
  double mu = 0;              // friction (bond: c_t / c_n); set before local = make_local_problem(W, mu)
  double shift = 0;           // bond: c_n S h (tension it can carry, as an impulse); 0 for contacts
  // (max(0, gap)/h, 0, 0): an open gap may close within the step.
  Vec3 bias = Vec3::Zero();
  Vec3 q = Vec3::Zero();      // free local velocity, bias included
  Vec3 r = Vec3::Zero();      // impulse (n, t1, t2), warm-started
};

// The sweep's small functions inlined where they are used (GCC and Clang; elsewhere left to the
// compiler): a call per row in the serial sweep cost the step several % of its CPU.
#if defined(__GNUC__)
#define GRAINBREAK_ALWAYS_INLINE __attribute__((always_inline))
#else
#define GRAINBREAK_ALWAYS_INLINE
#endif

// Body a's and body b's parts of the point's local velocity.
inline Vec3 velocity_from_a(const ContactRow& row, const Vec6& va) {
  return -(row.basis * va.head<3>() + row.arm_a * va.tail<3>());
}
inline Vec3 velocity_from_b(const ContactRow& row, const Vec6& vb) {
  return row.basis * vb.head<3>() + row.arm_b * vb.tail<3>();
}

// The point's local velocity u for body velocities v.
GRAINBREAK_ALWAYS_INLINE inline Vec3 local_velocity(const ContactRow& row, const std::vector<Vec6>& v) {
  Vec3 u = row.bias;
  if (row.a_moves) u += velocity_from_a(row, v[row.a]);
  if (row.b_moves) u += velocity_from_b(row, v[row.b]);
  return u;
}

// C r: the velocity an elastic bond point's joint compliance adds to u (zero for other points).
inline Vec3 joint_velocity(const ContactRow& row, const Vec3& r) {
  return Vec3(row.compliance_n * r[0], row.compliance_t * r[1], row.compliance_t * r[2]);
}

// The point's local impulse r as a world impulse on body b (body a gets its opposite).
inline Vec3 world_impulse(const ContactRow& row, const Vec3& r) { return row.basis.transpose() * r; }

// v += M^-1 J^T dr: the velocity change of both bodies under a local impulse change dr.
[[gnu::always_inline]] inline void apply_impulse(const ContactRow& row, const Vec3& dr,
                                                const std::vector<InverseMass>& inv,
                                                std::vector<Vec6>& v) {
  const Vec3 P = world_impulse(row, dr);
  if (row.a_responds) {
    const InverseMass& m = inv[row.a];
    v[row.a].head<3>() -= m.linear.cwiseProduct(P);
    v[row.a].tail<3>() -= m.angular * (row.arm_a.transpose() * dr);
  }
  if (row.b_responds) {
    const InverseMass& m = inv[row.b];
    v[row.b].head<3>() += m.linear.cwiseProduct(P);
    v[row.b].tail<3>() += m.angular * (row.arm_b.transpose() * dr);
  }
}

// The point's Delassus block W = J M^-1 J^T.
Mat3 delassus_block(const ContactRow& row, const std::vector<InverseMass>& inv);

// Which solver a World step uses: NLGS sweeps, or the hybrid NLGS + Newton (row_problem.hpp).
enum class SolverMethod : int8_t { nlgs = 0, hybrid = 1 };

// What a solve stops on (MODEL.md §6).
enum class StopCriterion : int8_t {
  // Every point's natural-map residual in velocity units, |W_nn r~ - P_K(W_nn r~ - u~)| (zero
  // exactly when the point obeys its law), at most tolerance x velocity_scale: a bound on each
  // point's velocity error. The default (with the stick polish: docs/design.md, Stillness).
  velocity,
  // Siconos' fc3d_compute_error: sqrt(sum |e|^2) / max(|q|, |r|, |u|): fclib problems, and the
  // experiments calibrated with it (crushing, oedometer, studies) name it.
  siconos,
};

// Solver settings with their defaults.
struct NlgsSettings {
  double tolerance = 1e-4;   // on the error of `criterion`
  int max_iterations = 1000;  // sweeps (hybrid: sweeps and Newton iterations)
  SolverMethod method = SolverMethod::nlgs;
  StopCriterion criterion = StopCriterion::velocity;
  double velocity_scale = 0;  // V, m/s, of the velocity criterion (a World sets it each step)
  // Stick polish (stick_polish.hpp, docs/design.md) tried where the error is above tolerance:
  // after the first sweep, then after sweeps 2, 4, 8, ...; kept only where it lowers the error;
  // its rest also on converged steps (see solve_nlgs). On by default: it brings a static structure
  // to rest (the aqueduct: still from t = 0 at 1 sweep per step); not applicable where a row is a
  // bond point or has a compliance, nor in the hybrid solver (docs/design.md, Stillness).
  bool polish = true;
};

struct NlgsResult {
  int iterations = 0;
  double error = 0;
  // The error's normalisation at exit: the velocity scale V (m/s, velocity criterion, raised to
  // the round-off floor where that is larger) or max(|q|, |r|, |u|) (Siconos').
  double scale = 0;
  int worst_row = -1;  // velocity criterion: the row with the largest error at exit
  int polishes = 0;    // stick polishes kept (those that lowered the error)
  int factorizations = 0;  // numeric factorisations the polishes tried did (kept or not)
  bool converged = true;
};

// The points of each face manifold (one normal and tangent basis, two bodies): rows
// rows[offsets[g]] .. rows[offsets[g + 1] - 1] of group g, as indices into the solved rows;
// group_of[i] = the group of row i, or -1; points[i] its contact point.
struct RowGroups {
  std::vector<int> group_of;
  std::vector<int> offsets{0};
  std::vector<int> rows;
  std::vector<Vec3> points;  // per row (solved order): its contact point (world)
};

// Sweeps until the error is below tolerance. `velocities` (6 per body: linear, angular) enter as
// the free velocities and leave as the end-of-step velocities (warm-start impulses r included);
// `inverse_masses` has one entry per body. Rows of fixed-fixed pairs must not be given.
// With `groups` (a World passes them under the velocity criterion), once the error is within 10 x
// tolerance, a loaded point of a face manifold that its law wants open (u~_n > tolerance x V: a
// positive gap the bodies do not close) hands its impulse to the manifold's closed points when
// they can carry it with the same resultant force and moment (so no velocity changes; docs/design.md).
// With `colours` (the rows sorted by colour, row_colouring.hpp), each sweep solves the colours
// in order and a colour's rows at once on the pool's threads: the same bits for every thread count.
struct SweepColours {
  const std::vector<int>* offsets = nullptr;  // colour c: rows offsets[c] .. offsets[c + 1] - 1
  ThreadPool* pool = nullptr;                 // none: the caller's thread only
};
NlgsResult solve_nlgs(std::vector<ContactRow>& rows, std::vector<Vec6>& velocities,
                      const std::vector<InverseMass>& inverse_masses, const NlgsSettings& settings,
                      const RowGroups* groups = nullptr, StickPolish* polish = nullptr,
                      const SweepColours* colours = nullptr);

// Siconos' error (MODEL.md §6) of the current impulses and velocities (shifted variables on bond
// points); `scale` receives the normalisation max(|q|, |r|, |u|), floored at the round-off of the
// carried velocities over the tolerance.
double nlgs_error(const std::vector<ContactRow>& rows, const std::vector<Vec6>& velocities, double tolerance,
                  double* scale = nullptr);

// The velocity criterion's error (MODEL.md §6): max over points of |W_nn r~ - P_K(W_nn r~ - u~)| / V,
// with V = velocity_scale raised, point by point, to the round-off of the velocities that point
// carries over the tolerance. `scale` receives the largest such V.
double velocity_error(const std::vector<ContactRow>& rows, const std::vector<Vec6>& velocities,
                      double velocity_scale, double tolerance, double* scale = nullptr, int* worst = nullptr);

}  // namespace grainbreak
