// Stick polish: one exact linear solve on NLGS's stick set, in body space (issue 11 §2).
#pragma once
#include <algorithm>
#include <memory>
#include <vector>

#include <Eigen/SparseCore>
#include <Eigen/SparseCholesky>

#include "grainbreak/nlgs.hpp"

namespace grainbreak {

// What one polish did.
struct PolishResult {
  bool applied = false;  // false: not applicable (see StickPolish::polish), nothing changed
  int rows = 0;          // points of the set solved (their impulses changed)
  int released = 0;      // loaded points set open (an open gap, or pulled by the solve)
  int rounds = 0;        // active-set rounds (solves) done
  int clamped = 0;       // of which brought back to their cone (r_n >= 0, |r_t| <= mu r_n)
  int factorizations = 0;  // numeric factorisations done (rest: 0 where the last step's y still holds)
  bool converged = false;  // rest: the bodies came to rest within its velocity bound
};

// Where the closed points (gap <= open_speed x h) lock every body they touch (J_S, their rows,
// has full column rank over those bodies), the only velocities with u = 0 at all of them are zero:
// a static structure at rest. The polish sets them so in one sparse solve: with
// J_S^T r' = -M v_0 (the momentum that takes the bodies to rest) and r' = J_S y (least norm),
// y solves the body-space system (J_S^T J_S) y = -M v_0 (6 unknowns per body, symmetric positive
// definite where J_S locks the bodies). Two variants: `whole` solves for the set's impulses
// (least-norm r: independent of NLGS's iterate, e.g. equal shares on a box's four corners), else
// for their change from NLGS's iterate (least-norm dr), with the points NLGS left on their cones
// kept on them. Active-set rounds: a point the solve would pull (r_n < 0) is released, a free point
// it pushes outside its cone keeps to the cone, and the set is solved again (at most max_rounds);
// loaded points of an open gap are released (at rest their law wants r = 0). The caller keeps the
// result only where the error drops (solve_nlgs), so a wrong active set costs time, never accuracy.
class StickPolish {
 public:
  // Not applicable (applied = false; rows and v may have changed: the caller restores them) when
  // a row has a bond or a compliance, a closed point touches a moving body with imposed velocity
  // components, no point is left, or J_S^T J_S is singular (a body the points do not lock).
  // open_speed: tolerance x V (a gap below open_speed x h counts as closed).
  PolishResult polish(std::vector<ContactRow>& rows, std::vector<Vec6>& v, const std::vector<InverseMass>& inv,
                      double open_speed, bool whole);

  // Rest with cone-feasible impulses: on the same set and bodies as polish, the least-norm r in
  // the cones with J_S^T r = b (b = -M v + J_S^T r_S: the bodies at rest), by semismooth Newton on
  // its dual, max_y b.y - |P_K(J_S y)|^2 / 2, with r = P_K(J_S y) (P_K: projection on each point's
  // Coulomb cone; the Newton matrix J_S^T dP_K J_S has polish's 6 x 6 block pattern). No point is
  // pulled and none leaves its cone, so no active-set guess is needed (an arch's least-norm
  // impulses pull at hundreds of points). y starts from the last step's (a static structure: its
  // bodies' y still solves, verified without a factorisation); the numeric factorisation is
  // reused while the matrix is the same bit for bit. Applied where the points' velocities reach
  // rest_speed_factor x open_speed within max_newton iterations, else not (applied = false).
  PolishResult rest(std::vector<ContactRow>& rows, std::vector<Vec6>& v, const std::vector<InverseMass>& inv,
                    double open_speed);

  // Least-norm impulses (WorldSettings::bond_impulses, docs/design.md, Bonds): on the points `set`
  // (rows without compliance: contacts, rigid bond points), the impulses r of least
  // sum |r_k|^2 / w_k (w_k: a bond point's shift c_n S_k h, its tension capacity, so that the cost
  // is sum (stress / strength)^2 x S h; a contact's: the median bond point's) inside each point's
  // cone, shifted for a bond (r_n >= -shift, |r_t| <= mu (r_n + shift)), with the same velocity
  // change of every body,
  // M^-1 J_S^T r = M^-1 J_S^T r_S (r_S: the set's present impulses; zero rows of M^-1, imposed
  // components, constrain nothing): unique (a strictly convex cost on a convex set), whatever
  // impulses r_S the solver's path gave. The same semismooth Newton as rest, on
  // max_y b.y - sum (|w|^2 - |w - P_K(w)|^2) / 2, w = J_S y. Solved when the velocity change that
  // the new impulses make at every point is within `speed`; then each point's status is stick
  // where it is more than `boundary` x shift inside its cone, else slide (open at the apex, the
  // tension limit), its impulse set and v changed by the (within `speed`) difference; also where
  // Newton stalls (an iteration less than halves that velocity) within stalled_factor x `speed`.
  // Not solved (applied = false): nothing changed.
  PolishResult least_norm(std::vector<ContactRow>& rows, const std::vector<int>& set, std::vector<Vec6>& v,
                          const std::vector<InverseMass>& inv, double speed, double boundary);

  // The polish's retry rule (solve_nlgs), one per kind of try: a try is due at every step that
  // asks while tries keep succeeding; after a failure (a polish rejected or not applicable) only
  // every 2, 4, ..., 64 steps that ask. `settle`: rest on a converged step (bodies that move fail
  // it); `converge`: the polishes of a step above tolerance (a step whose tries all fail fails it),
  // so that a scene where the polish never helps pays it at most once every 64 steps.
  class Backoff {
   public:
    bool due() {
      if (skip_ > 0) --skip_;
      return skip_ == 0;
    }
    void record(bool ok) {
      backoff_ = ok ? 0 : std::min(64, std::max(1, 2 * backoff_));
      skip_ = backoff_;
    }

   private:
    int backoff_ = 0, skip_ = 0;
  };
  Backoff settle, converge;

  // A copy (a copied World) starts with an empty work space: the analysis is only a cache.
  StickPolish() = default;
  StickPolish(const StickPolish&) {}
  StickPolish& operator=(const StickPolish&) {
    solver_.reset();
    pattern_.clear();
    factored_.clear();
    rest_y_.clear();
    frozen_valid_ = false;
    return *this;
  }

 private:
  using Sparse = Eigen::SparseMatrix<double, Eigen::ColMajor, int>;
  using Solver = Eigen::SimplicialLDLT<Sparse, Eigen::Lower, Eigen::AMDOrdering<int>>;
  static constexpr int max_rounds = 16;  // active-set rounds (solves) at most
  static constexpr int max_newton = 40;  // rest: Newton iterations at most
  static constexpr double rest_speed_factor = 1e-6;  // rest: point velocities within this x open_speed
  static constexpr double regularization = 1e-9;      // rest: added to the Jacobi-scaled Newton matrix's diagonal
  static constexpr double stalled_factor = 10;  // least_norm: a stalled Newton is accepted within this x speed
  // least_norm: Newton iterations at most (from the last step's y it converges in a few; where it
  // does not, the set has no strictly feasible point, the dual's optimum is at infinity, and the
  // solver's impulses are kept)
  static constexpr int max_newton_least_norm = 15;
  // The closed points touching only bodies they lock (`stick`), with the loaded points of open
  // gaps beside them released; false where the polish is not applicable (see polish).
  bool prepare(std::vector<ContactRow>& rows, std::vector<Vec6>& v, const std::vector<InverseMass>& inv,
               double open_speed, std::vector<int>& stick, PolishResult& result);
  // rest's and least_norm's solve on the points `stick` (keep_velocities: least_norm's problem).
  void cone_least_norm(std::vector<ContactRow>& rows, const std::vector<int>& stick, std::vector<Vec6>& v,
                       const std::vector<InverseMass>& inv, double speed, bool keep_velocities, double boundary,
                       PolishResult& result);
  // Factorises H (pattern `pattern`: its body pairs, its last entry the body count; the ordering and
  // symbolic analysis are kept while it holds) unless H equals the last factorised matrix bit for
  // bit; false where a pivot of the Jacobi-scaled H is not above min_pivot.
  bool factorize(const Sparse& H, const std::vector<int>& pattern, double min_pivot, PolishResult& result);
  // dr (one per point of `stick`) = J_S y with (J_S^T J_S) y = -M v over the bodies the set
  // touches; false where J_S^T J_S is singular.
  bool solve(const std::vector<ContactRow>& rows, const std::vector<int>& stick, const std::vector<Vec6>& v,
             const std::vector<InverseMass>& inv, std::vector<Vec3>& dr, PolishResult& result);
  // Row i of the set's part of u for side a or b, J (free point) or e e^T J (direction_[i] = e).
  Eigen::Matrix<double, 3, 6> projected_jacobian(const ContactRow& row, bool b_side, std::size_t i) const;
  Sparse scaled_lower_blocks(int m, const std::vector<Eigen::Matrix<double, 6, 6>>& diagonal, const std::vector<Eigen::Matrix<double, 6, 6>>& off,
                             const std::vector<int>& pattern, const Eigen::VectorXd& s, double regularization);
  bool whole_ = false;           // this polish solves for the set's whole impulses (else their change)
  std::vector<Vec3> direction_;  // per point of the set: its cone line (unit), or 0 (free)
  std::unique_ptr<Solver> solver_;
  std::vector<double> factored_;  // values of the matrix solver_ holds (empty: none)
  std::vector<Vec6> rest_y_;      // rest: per body, the last step's dual variable y (0: none)
  // rest's and least_norm's work arrays, per point of the set: sides' Jacobians and polished-body indices, body-pair
  // block, impulses, derivatives and statuses (at y and at a line-search trial)
  // (least_norm: its velocity Jacobians va_, vb_, the weights a_k and the scaled cones' shifts)
  std::vector<Eigen::Matrix<double, 3, 6>> ja_, jb_, va_, vb_;
  std::vector<double> weight_, shift_;
  bool frozen_valid_ = false;  // least_norm: the factorisation in solver_ is that of frozen_status_
  std::vector<ContactStatus> frozen_status_;
  Eigen::VectorXd frozen_scale_;  // and of this Jacobi scaling
  std::vector<int> ia_, ib_, block_;
  std::vector<Vec3> r_, r_trial_;
  std::vector<Mat3> d_, d_trial_;
  std::vector<ContactStatus> status_, status_trial_;
  std::vector<int> pattern_;  // body pairs of the last analysed pattern (the analysis is reused while it holds)
  std::vector<char> locked_;  // per body: locked by the candidate points (or not movable)
  std::vector<int> index_;    // per body: its index among the polished bodies, or -1
  std::vector<Eigen::Triplet<double, int>> triplets_;
};

}  // namespace grainbreak
