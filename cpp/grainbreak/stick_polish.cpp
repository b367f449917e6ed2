// Stick polish: the stick set's exact solve in body space (stick_polish.hpp, docs/design.md).
#include "grainbreak/stick_polish.hpp"

#include <algorithm>
#include <cmath>
#include <unordered_map>

#include <Eigen/Cholesky>

namespace grainbreak {

namespace {

using Mat6 = Eigen::Matrix<double, 6, 6>;
using Jac = Eigen::Matrix<double, 3, 6>;

// The body's inverse mass is complete (no imposed component): 6 free directions.
bool fully_free(const InverseMass& m) {
  return m.linear.minCoeff() > 0 && std::abs(m.angular.determinant()) > 0;
}

// Row side b's part of u (u = J_b v_b + J_a v_a): [basis, arm_b]; side a's: -[basis, arm_a].
Jac side_jacobian(const ContactRow& row, bool b_side) {
  Jac J;
  J << row.basis, (b_side ? row.arm_b : row.arm_a);
  return b_side ? J : Jac(-J);
}

// A loaded point set open: its impulse taken off the bodies.
void release(ContactRow& row, const std::vector<InverseMass>& inv, std::vector<Vec6>& v, PolishResult& result) {
  apply_impulse(row, -row.r, inv, v);
  row.r.setZero();
  row.status = ContactStatus::open;
  ++result.released;
}

}  // namespace

bool StickPolish::prepare(std::vector<ContactRow>& rows, std::vector<Vec6>& v, const std::vector<InverseMass>& inv,
                          double open_speed, std::vector<int>& stick, PolishResult& result) {
  // The points of a closed gap (u_n at rest = max(0, gap) / h <= open_speed), loaded or not, are
  // candidates; the loaded ones of an open gap (at rest their law wants r = 0) are released below.
  std::vector<int> candidates, open;
  for (std::size_t k = 0; k < rows.size(); ++k) {
    const ContactRow& row = rows[k];
    if (row.shift != 0 || row.compliance_n != 0 || row.compliance_t != 0) return false;
    const bool closed = !(row.bias[0] > open_speed);
    if (!closed && !(row.r[0] > 0)) continue;
    for (const auto& [body, moves, responds] : {std::tuple{row.a, row.a_moves, row.a_responds},
                                               std::tuple{row.b, row.b_moves, row.b_responds}})
      if (moves && !(responds && fully_free(inv[body]))) return false;
    (closed ? candidates : open).push_back(int(k));
  }
  // Only bodies the candidates lock on their own (their 6 x 6 block of J^T J regular) come to
  // rest; a point touching another body is left as it is, which can unlock its other body too.
  locked_.assign(v.size(), 1);
  const auto touches_unlocked = [&](const ContactRow& row) {
    return (row.a_responds && !locked_[row.a]) || (row.b_responds && !locked_[row.b]);
  };
  for (int pass = 0; pass < 8; ++pass) {
    std::vector<Mat6> block(v.size(), Mat6::Zero());
    stick.clear();
    for (const int k : candidates) {
      const ContactRow& row = rows[k];
      if (touches_unlocked(row)) continue;
      stick.push_back(k);
      if (row.a_responds) block[row.a] += side_jacobian(row, false).transpose() * side_jacobian(row, false);
      if (row.b_responds) block[row.b] += side_jacobian(row, true).transpose() * side_jacobian(row, true);
    }
    bool changed = false;
    for (std::size_t i = 0; i < v.size(); ++i) {
      if (!locked_[i] || !inv[i].responds()) continue;
      const Vec6 d = block[i].diagonal();
      const Vec6 scale = (d.array() > 0).select(d.cwiseSqrt().cwiseInverse(), 0.0);
      const Eigen::LDLT<Mat6> ldlt(scale.asDiagonal() * block[i] * scale.asDiagonal());
      if (!(scale.minCoeff() > 0 && ldlt.vectorD().minCoeff() > 1e-10)) locked_[i] = 0, changed = true;
    }
    if (!changed) break;
  }
  for (const int k : open)
    if (!touches_unlocked(rows[k])) release(rows[k], inv, v, result);
  return true;
}

PolishResult StickPolish::polish(std::vector<ContactRow>& rows, std::vector<Vec6>& v,
                                 const std::vector<InverseMass>& inv, double open_speed, bool whole) {
  whole_ = whole;
  PolishResult result;
  std::vector<int> stick;
  if (!prepare(rows, v, inv, open_speed, stick, result)) return result;
  const auto release = [&](int k) { grainbreak::release(rows[k], inv, v, result); };
  std::vector<int> kept;
  // Points on their cone (|r_t| = mu r_n) keep their impulse on it: dr along the cone's line
  // through r, (1, mu t^) (a 1-dimensional set, `direction_`); the others take any dr.
  const auto cone_direction = [&](const ContactRow& row, const Vec3& r) -> Vec3 {
    const double rt = std::hypot(r[1], r[2]);
    if (!(rt >= row.mu * r[0] * (1 - 1e-9)) || !(rt > 0)) return Vec3::Zero();
    return Vec3(1, row.mu * r[1] / rt, row.mu * r[2] / rt).normalized();
  };
  // whole: every point starts free (the least-norm impulses do not depend on NLGS's iterate);
  // else the points NLGS left on their cones keep to them.
  direction_.clear();
  for (const int k : stick) direction_.push_back(whole ? Vec3::Zero() : cone_direction(rows[k], rows[k].r));
  // Active-set rounds: a point the solve would pull (r_n < 0) is released, a free one it would push
  // outside its cone keeps to the cone from there, and the set is solved again.
  std::vector<Vec3> dr;
  for (int round = 0; round < max_rounds; ++round) {
    if (stick.empty() || !solve(rows, stick, v, inv, dr, result)) return result;
    kept.clear();
    bool changed = false;
    std::vector<Vec3> directions;
    for (std::size_t i = 0; i < stick.size(); ++i) {
      const ContactRow& row = rows[stick[i]];
      const Vec3 next = row.r + dr[i];
      if (next[0] < 0 && round + 1 < max_rounds) {
        release(stick[i]);
        changed = true;
        continue;
      }
      Vec3 e = direction_[i];
      if (e.isZero() && std::hypot(next[1], next[2]) > row.mu * next[0] && round + 1 < max_rounds) {
        Vec3 on_cone = next;
        on_cone.tail<2>() *= row.mu * next[0] / std::hypot(next[1], next[2]);
        e = cone_direction(row, on_cone);
        changed = true;
      }
      kept.push_back(stick[i]);
      directions.push_back(e);
    }
    result.rounds = round + 1;
    if (!changed) break;
    stick.swap(kept);
    direction_.swap(directions);
  }
  // The new impulses, brought back to their cones where the solve left them.
  for (std::size_t i = 0; i < stick.size(); ++i) {
    ContactRow& row = rows[stick[i]];
    Vec3 next = row.r + dr[i];
    bool clamped = false;
    if (next[0] < 0) {
      next.setZero();
      clamped = true;
    } else {
      const double rt = std::hypot(next[1], next[2]), limit = row.mu * next[0];
      if (rt > limit) {
        next.tail<2>() *= limit / rt;
        clamped = true;
      }
    }
    result.clamped += clamped;
    row.status = clamped ? (next[0] > 0 ? ContactStatus::slide : ContactStatus::open) : ContactStatus::stick;
    apply_impulse(row, next - row.r, inv, v);
    row.r = next;
  }
  result.applied = true;
  result.rows = int(stick.size());
  return result;
}

Eigen::Matrix<double, 3, 6> StickPolish::projected_jacobian(const ContactRow& row, bool b_side, std::size_t i) const {
  const Jac J = side_jacobian(row, b_side);
  const Vec3& e = direction_[i];
  return e.isZero() ? J : Jac(e * (e.transpose() * J));
}

bool StickPolish::solve(const std::vector<ContactRow>& rows, const std::vector<int>& stick,
                        const std::vector<Vec6>& v, const std::vector<InverseMass>& inv, std::vector<Vec3>& dr,
                        PolishResult& result) {
  const int n = int(v.size());
  index_.assign(n, -1);
  int m = 0;
  for (const int k : stick) {
    const ContactRow& row = rows[k];
    if (row.a_responds && index_[row.a] < 0) index_[row.a] = m++;
    if (row.b_responds && index_[row.b] < 0) index_[row.b] = m++;
  }
  if (m == 0) return false;
  // J_S^T J_S by 6 x 6 blocks: one per body, one per body pair (lower part: larger index first).
  std::vector<Mat6> diagonal(m, Mat6::Zero());
  std::vector<Mat6> off;
  std::vector<int> pattern;
  std::unordered_map<uint64_t, int> block_of;
  std::size_t i_row = 0;
  for (const int k : stick) {
    const ContactRow& row = rows[k];
    const int ia = row.a_responds ? index_[row.a] : -1, ib = row.b_responds ? index_[row.b] : -1;
    const Jac Ja = projected_jacobian(row, false, i_row), Jb = projected_jacobian(row, true, i_row);
    ++i_row;
    if (ia >= 0) diagonal[ia] += Ja.transpose() * Ja;
    if (ib >= 0) diagonal[ib] += Jb.transpose() * Jb;
    if (ia >= 0 && ib >= 0) {
      const int hi = std::max(ia, ib), lo = std::min(ia, ib);
      const uint64_t key = (uint64_t(hi) << 32) | uint64_t(lo);
      auto [it, inserted] = block_of.try_emplace(key, int(off.size()));
      if (inserted) {
        off.push_back(Mat6::Zero());
        pattern.push_back(hi);
        pattern.push_back(lo);
      }
      // Block (hi, lo) of J^T J: J_hi^T J_lo.
      off[it->second] += ia == hi ? Mat6(Ja.transpose() * Jb) : Mat6(Jb.transpose() * Ja);
    }
  }
  // Jacobi scaling (unit diagonal), so that the pivots measure how well J_S locks each direction.
  Eigen::VectorXd s(6 * m);
  for (int i = 0; i < m; ++i)
    for (int c = 0; c < 6; ++c) s[6 * i + c] = diagonal[i](c, c) > 0 ? 1.0 / std::sqrt(diagonal[i](c, c)) : 0.0;
  if (!(s.minCoeff() > 0)) return false;
  const Sparse H = scaled_lower_blocks(m, diagonal, off, pattern, s, 0.0);
  // A pivot near zero: a direction the stick points do not lock (the bodies need not be at rest).
  pattern.push_back(m);
  if (!factorize(H, pattern, 1e-10, result)) return false;
  // Right-hand side -M v of the polished bodies (momentum to remove), scaled.
  Eigen::VectorXd b(6 * m);
  for (int body = 0; body < n; ++body) {
    const int i = index_[body];
    if (i < 0) continue;
    const Vec3 p = v[body].head<3>().cwiseQuotient(inv[body].linear);
    const Vec3 L = inv[body].angular.inverse() * v[body].tail<3>();
    b.segment<3>(6 * i) = -p;
    b.segment<3>(6 * i + 3) = -L;
  }
  // The set's own impulses are solved for whole (least-norm r, not least-norm change): b also
  // takes back the momentum J_S^T r they carry.
  for (const int k : whole_ ? stick : std::vector<int>{}) {
    const ContactRow& row = rows[k];
    if (row.a_responds) b.segment<6>(6 * index_[row.a]) += side_jacobian(row, false).transpose() * row.r;
    if (row.b_responds) b.segment<6>(6 * index_[row.b]) += side_jacobian(row, true).transpose() * row.r;
  }
  const Eigen::VectorXd y = s.cwiseProduct(solver_->solve(s.cwiseProduct(b)));
  // dr = J_S y - r at each point of the set.
  dr.resize(stick.size());
  for (std::size_t i = 0; i < stick.size(); ++i) {
    const ContactRow& row = rows[stick[i]];
    dr[i] = whole_ ? Vec3(-row.r) : Vec3::Zero();
    if (row.a_responds) dr[i] += projected_jacobian(row, false, i) * y.segment<6>(6 * index_[row.a]);
    if (row.b_responds) dr[i] += projected_jacobian(row, true, i) * y.segment<6>(6 * index_[row.b]);
  }
  return true;
}

// The lower part of S B S + regularization I for the symmetric 6 x 6-block matrix B of m bodies:
// diagonal blocks `diagonal` (m), off-diagonal blocks `off` at the body pairs (pattern[2b],
// pattern[2b + 1]), S = diag(s) (6 m).
StickPolish::Sparse StickPolish::scaled_lower_blocks(int m, const std::vector<Mat6>& diagonal, const std::vector<Mat6>& off,
                                                     const std::vector<int>& pattern, const Eigen::VectorXd& s,
                                                     double regularization) {
  triplets_.clear();
  triplets_.reserve(std::size_t(21 * m + 36 * off.size()));
  for (int i = 0; i < m; ++i)
    for (int c = 0; c < 6; ++c)
      for (int r = c; r < 6; ++r) {
        double value = s[6 * i + r] * diagonal[i](r, c) * s[6 * i + c];
        if (r == c && regularization != 0.0) value += regularization;
        triplets_.emplace_back(6 * i + r, 6 * i + c, value);
      }
  for (std::size_t b = 0; b < off.size(); ++b) {
    const int hi = pattern[2 * b], lo = pattern[2 * b + 1];
    for (int c = 0; c < 6; ++c)
      for (int r = 0; r < 6; ++r)
        triplets_.emplace_back(6 * hi + r, 6 * lo + c, s[6 * hi + r] * off[b](r, c) * s[6 * lo + c]);
  }
  Sparse H(6 * m, 6 * m);
  H.setFromTriplets(triplets_.begin(), triplets_.end());
  return H;
}

bool StickPolish::factorize(const Sparse& H, const std::vector<int>& pattern, double min_pivot, PolishResult& result) {
  if (!solver_ || pattern != pattern_) {
    solver_ = std::make_unique<Solver>();
    solver_->analyzePattern(H);
    pattern_ = pattern;
    factored_.clear();
  }
  const double* values = H.valuePtr();
  const std::size_t nnz = std::size_t(H.nonZeros());
  if (factored_.size() == nnz && std::equal(values, values + nnz, factored_.begin())) return true;
  factored_.clear();
  solver_->factorize(H);
  ++result.factorizations;
  if (solver_->info() != Eigen::Success || !(solver_->vectorD().minCoeff() > min_pivot)) return false;
  factored_.assign(values, values + nnz);
  return true;
}

namespace {

// Projection r of w on the cone |r_t| <= mu r_n and, where D is given, its derivative (the Newton matrix's block);
// returns the point's status at r: open (w in the polar cone, r = 0), stick (inside) or slide.
ContactStatus project_on_cone(const Vec3& w, double mu, Vec3& r, Mat3* D) {
  const double s = std::sqrt(w[1] * w[1] + w[2] * w[2]);
  if (w[0] >= 0 && s <= mu * w[0]) {
    r = w;
    if (D) D->setIdentity();
    return ContactStatus::stick;
  }
  if (mu * s <= -w[0]) {
    r.setZero();
    if (D) D->setZero();
    return ContactStatus::open;
  }
  // On the cone: r = alpha (1, mu t), alpha = (w_n + mu s) / (1 + mu^2), t = w_t / s (s > 0 here).
  const double alpha = (w[0] + mu * s) / (1 + mu * mu);
  const Eigen::Vector2d t(w[1] / s, w[2] / s);
  r = Vec3(alpha, mu * alpha * t[0], mu * alpha * t[1]);
  if (D) {
    const Vec3 e(1, mu * t[0], mu * t[1]);
    *D = e * e.transpose() / (1 + mu * mu);
    D->bottomRightCorner<2, 2>() += (mu * alpha / s) * (Eigen::Matrix2d::Identity() - t * t.transpose());
  }
  return ContactStatus::slide;
}

}  // namespace

PolishResult StickPolish::rest(std::vector<ContactRow>& rows, std::vector<Vec6>& v, const std::vector<InverseMass>& inv,
                               double open_speed) {
  PolishResult result;
  std::vector<int> stick;
  if (!prepare(rows, v, inv, open_speed, stick, result) || stick.empty()) return result;
  cone_least_norm(rows, stick, v, inv, rest_speed_factor * open_speed, false, 0.0, result);
  return result;
}

PolishResult StickPolish::least_norm(std::vector<ContactRow>& rows, const std::vector<int>& set, std::vector<Vec6>& v,
                                     const std::vector<InverseMass>& inv, double speed, double boundary) {
  PolishResult result;
  if (!set.empty()) cone_least_norm(rows, set, v, inv, speed, true, boundary, result);
  return result;
}

void StickPolish::cone_least_norm(std::vector<ContactRow>& rows, const std::vector<int>& stick, std::vector<Vec6>& v,
                                  const std::vector<InverseMass>& inv, double speed, bool keep_velocities,
                                  double boundary, PolishResult& result) {
  const int n = int(v.size());
  // The bodies whose momentum balance constrains the set (index_) and each point's sides (-1: none).
  index_.assign(n, -1);
  std::vector<int> bodies;
  for (const int k : stick) {
    const ContactRow& row = rows[k];
    if (row.a_responds && index_[row.a] < 0) index_[row.a] = int(bodies.size()), bodies.push_back(row.a);
    if (row.b_responds && index_[row.b] < 0) index_[row.b] = int(bodies.size()), bodies.push_back(row.b);
  }
  const int m = int(bodies.size());
  if (m == 0) return;
  const std::size_t np = stick.size();
  // Per body, the 6 x 6 inverse mass (keep_velocities: the balance is written on velocities,
  // M^-1 J^T r = M^-1 b, so that imposed components, zero rows of M^-1, constrain nothing).
  std::vector<Mat6> mobility(keep_velocities ? m : 0, Mat6::Zero());
  for (int i = 0; i < int(mobility.size()); ++i) {
    mobility[i].topLeftCorner<3, 3>() = inv[bodies[i]].linear.asDiagonal();
    mobility[i].bottomRightCorner<3, 3>() = inv[bodies[i]].angular;
  }
  // Work arrays (members: their memory is kept from step to step). Ja, Jb: the dual's Jacobians
  // (keep_velocities: a_k J M^-1); va_, vb_: the points' velocity Jacobians (keep_velocities only).
  std::vector<Jac>& Ja = ja_;
  std::vector<Jac>& Jb = jb_;
  std::vector<int>& ia = ia_;
  std::vector<int>& ib = ib_;
  std::vector<int>& block = block_;
  Ja.resize(np), Jb.resize(np), ia.resize(np), ib.resize(np), block.assign(np, -1);
  va_.resize(keep_velocities ? np : 0), vb_.resize(keep_velocities ? np : 0);
  weight_.assign(np, 1.0), shift_.assign(np, 0.0);
  // keep_velocities: each point's weight a_k = sqrt(shift_k) (a contact's: the median bond point's
  // shift, 1 without bond points), so that |rho|^2 with rho_k = r_k / a_k is least_norm's cost.
  double reference = 1.0;
  if (keep_velocities) {
    std::vector<double> shifts;
    for (const int k : stick)
      if (rows[k].shift > 0) shifts.push_back(rows[k].shift);
    if (!shifts.empty()) {
      std::nth_element(shifts.begin(), shifts.begin() + shifts.size() / 2, shifts.end());
      reference = shifts[shifts.size() / 2];
    }
  }
  std::vector<int> pattern;
  Eigen::VectorXd diag = Eigen::VectorXd::Zero(6 * m);
  for (std::size_t i = 0; i < np; ++i) {
    const ContactRow& row = rows[stick[i]];
    ia[i] = row.a_responds ? index_[row.a] : -1;
    ib[i] = row.b_responds ? index_[row.b] : -1;
    Ja[i] = side_jacobian(row, false);
    Jb[i] = side_jacobian(row, true);
    if (keep_velocities) {
      va_[i] = Ja[i], vb_[i] = Jb[i];
      // min |rho|^2 / 2 over the cone shifted by shift_k / a_k (a cone scaled by 1 / a_k).
      weight_[i] = std::sqrt(row.shift > 0 ? row.shift : reference);
      shift_[i] = row.shift / weight_[i];
      if (ia[i] >= 0) Ja[i] = weight_[i] * Ja[i] * mobility[ia[i]];
      if (ib[i] >= 0) Jb[i] = weight_[i] * Jb[i] * mobility[ib[i]];
    }
    if (ia[i] >= 0) diag.segment<6>(6 * ia[i]) += Ja[i].colwise().squaredNorm().transpose();
    if (ib[i] >= 0) diag.segment<6>(6 * ib[i]) += Jb[i].colwise().squaredNorm().transpose();
  }
  // The Newton matrix's body-pair blocks (pattern, block), made at the first Newton iteration:
  // a still structure's step needs none.
  const auto make_pattern = [&]() {
    std::unordered_map<uint64_t, int> block_of;
    for (std::size_t i = 0; i < np; ++i) {
      if (ia[i] < 0 || ib[i] < 0) continue;
      const int hi = std::max(ia[i], ib[i]), lo = std::min(ia[i], ib[i]);
      const auto [it, inserted] = block_of.try_emplace((uint64_t(hi) << 32) | uint64_t(lo), int(pattern.size() / 2));
      if (inserted) pattern.push_back(hi), pattern.push_back(lo);
      block[i] = it->second;
    }
    pattern.push_back(m);
    pattern.push_back(keep_velocities ? -2 : -1);  // marks rest's / least_norm's matrix (never a polish pattern)
  };
  // Jacobi scaling of J_S^T J_S (z = y / s), fixed over the iterations (keep_velocities: an
  // imposed component, a zero column, is scaled by 1 and held at 0 by the regularisation).
  if (keep_velocities) diag = (diag.array() > 0).select(diag, 1.0);
  if (!(diag.minCoeff() > 0)) return;
  const Eigen::VectorXd s = diag.cwiseSqrt().cwiseInverse();
  // b per body: the momentum whose balance the set's impulses must give, -M v + J_S^T r_S (rest:
  // the bodies at rest), or M^-1 J_S^T r_S (keep_velocities: the converged step's velocities).
  Eigen::VectorXd b = Eigen::VectorXd::Zero(6 * m);
  if (!keep_velocities)
    for (int i = 0; i < m; ++i) {
      const int body = bodies[i];
      b.segment<3>(6 * i) = -v[body].head<3>().cwiseQuotient(inv[body].linear);
      b.segment<3>(6 * i + 3) = -(inv[body].angular.inverse() * v[body].tail<3>());
    }
  for (std::size_t i = 0; i < np; ++i) {
    const Vec3 r = rows[stick[i]].r / weight_[i];
    if (ia[i] >= 0) b.segment<6>(6 * ia[i]) += Ja[i].transpose() * r;
    if (ib[i] >= 0) b.segment<6>(6 * ib[i]) += Jb[i].transpose() * r;
  }
  // y from the last step's solve where a body had one.
  if (int(rest_y_.size()) != n) rest_y_.assign(n, Vec6::Zero());
  Eigen::VectorXd y(6 * m), g(6 * m), trial(6 * m), g_trial(6 * m);
  for (int i = 0; i < m; ++i) y.segment<6>(6 * i) = rest_y_[bodies[i]];
  std::vector<Vec3>&r = r_, &r_trial = r_trial_;
  std::vector<Mat3>&D = d_, &D_trial = d_trial_;
  std::vector<ContactStatus>&status = status_, &status_trial = status_trial_;
  r.resize(np), r_trial.resize(np), D.resize(np), D_trial.resize(np), status.resize(np), status_trial.resize(np);
  // The dual's value b.y - sum (|w|^2 - |w - r|^2) / 2 at y, with w = J y and r = P_K(w) per point
  // (K: the point's cone, shifted by shift_ along -n), and the gradient b - J^T r. (Unshifted:
  // w.r = |r|^2, and the sum is |r|^2.)
  const auto evaluate = [&](const Eigen::VectorXd& at, std::vector<Vec3>& rr, std::vector<Mat3>* DD,
                            std::vector<ContactStatus>& st, Eigen::VectorXd& grad) {
    double value = b.dot(at);
    grad = b;
    for (std::size_t i = 0; i < np; ++i) {
      Vec3 w = Vec3::Zero();
      if (ia[i] >= 0) w += Ja[i] * at.segment<6>(6 * ia[i]);
      if (ib[i] >= 0) w += Jb[i] * at.segment<6>(6 * ib[i]);
      if (shift_[i] == 0) {
        st[i] = project_on_cone(w, rows[stick[i]].mu, rr[i], DD ? &(*DD)[i] : nullptr);
        value -= 0.5 * rr[i].squaredNorm();
      } else {
        st[i] = project_on_cone(w + Vec3(shift_[i], 0, 0), rows[stick[i]].mu, rr[i], DD ? &(*DD)[i] : nullptr);
        rr[i][0] -= shift_[i];
        value -= 0.5 * (w.squaredNorm() - (w - rr[i]).squaredNorm());
      }
      if (ia[i] >= 0) grad.segment<6>(6 * ia[i]) -= Ja[i].transpose() * rr[i];
      if (ib[i] >= 0) grad.segment<6>(6 * ib[i]) -= Jb[i].transpose() * rr[i];
    }
    return value;
  };
  // The largest velocity of a point under the bodies' velocity change (rest: v = -M^-1 g, the
  // bodies' velocities with r; keep_velocities: -g, the change from the set's present impulses).
  const auto worst_speed = [&](const Eigen::VectorXd& grad) {
    std::vector<Vec6> u(m);
    for (int i = 0; i < m; ++i) {
      if (keep_velocities) {
        u[i] = -grad.segment<6>(6 * i);
        continue;
      }
      const InverseMass& mi = inv[bodies[i]];
      u[i] << -mi.linear.cwiseProduct(grad.segment<3>(6 * i)), -(mi.angular * grad.segment<3>(6 * i + 3));
    }
    double worst = 0;
    for (std::size_t i = 0; i < np; ++i) {
      Vec3 w = Vec3::Zero();
      const Jac& A = keep_velocities ? va_[i] : Ja[i];
      const Jac& B = keep_velocities ? vb_[i] : Jb[i];
      if (ia[i] >= 0) w += A * u[ia[i]];
      if (ib[i] >= 0) w += B * u[ib[i]];
      const double w2 = w.squaredNorm();
      if (!std::isfinite(w2)) return double(INFINITY);
      worst = std::max(worst, w2);
      if (!(worst <= speed * speed) && !keep_velocities) break;  // rest: only whether it is within speed
    }
    return std::sqrt(worst);
  };
  // Solved when that velocity is within `speed`; least_norm also where it stalls (less than
  // halved by an iteration) within stalled_factor x speed, or ends there.
  const double accept = keep_velocities ? stalled_factor * speed : speed;
  double last_worst = INFINITY;
  // The derivatives D are computed only where a Newton iteration needs them.
  double value = evaluate(y, r, nullptr, status, g);
  std::vector<Mat6> dblock(m), oblock;
  const int iterations = keep_velocities ? max_newton_least_norm : max_newton;
  for (int it = 0; it <= iterations; ++it) {
    const double worst = worst_speed(g);
    if (worst <= speed || (worst <= accept && (it == iterations || worst > 0.5 * last_worst))) {
      result.converged = true;
      break;
    }
    last_worst = worst;
    if (it == iterations) break;
    result.rounds = it + 1;
    if (it == 0) {
      make_pattern();
      oblock.resize(pattern.size() / 2 - 1);
      value = evaluate(y, r, &D, status, g);
    }
    // least_norm: at the first iteration, where the points' statuses (so the active set) and the
    // pattern are those of the last factorised matrix, that factorisation is used as it is (a frozen Newton matrix: from
    // step to step the geometry changes by round-off, the step by a little more than that; the
    // iteration still stops on the exact gradient).
    const bool frozen = keep_velocities && it == 0 && frozen_valid_ && pattern == pattern_ && status == frozen_status_;
    if (!frozen) {
      // Newton matrix J^T D J by 6 x 6 blocks (lower part), Jacobi-scaled and regularised.
      for (Mat6& B : dblock) B.setZero();
      for (Mat6& B : oblock) B.setZero();
      for (std::size_t i = 0; i < np; ++i) {
        if (status[i] == ContactStatus::open) continue;
        const Jac DJa = D[i] * Ja[i], DJb = D[i] * Jb[i];
        if (ia[i] >= 0) dblock[ia[i]] += Ja[i].transpose() * DJa;
        if (ib[i] >= 0) dblock[ib[i]] += Jb[i].transpose() * DJb;
        if (block[i] >= 0) oblock[block[i]] += ia[i] > ib[i] ? Mat6(Ja[i].transpose() * DJb) : Mat6(Jb[i].transpose() * DJa);
      }
      const Sparse H = scaled_lower_blocks(m, dblock, oblock, pattern, s, regularization);
      frozen_valid_ = false;
      if (!factorize(H, pattern, 0.0, result)) return;
      if (keep_velocities) frozen_valid_ = true, frozen_status_ = status, frozen_scale_ = s;
    }
    const Eigen::VectorXd& scale = frozen ? frozen_scale_ : s;
    const Eigen::VectorXd step = scale.cwiseProduct(solver_->solve(scale.cwiseProduct(g)));
    // Armijo backtracking on the (concave) dual; near the solution its increase is below the
    // round-off of its value (b.y and |r|^2 / 2 cancel), so a step that reduces the scaled
    // gradient is accepted too.
    const double slope = g.dot(step);
    if (!(slope > 0)) break;
    const double residual = s.cwiseProduct(g).norm();
    double t = 1;
    bool accepted = false;
    for (int halving = 0; halving < 30 && !accepted; ++halving, t *= 0.5) {
      trial = y + t * step;
      const double next = evaluate(trial, r_trial, &D_trial, status_trial, g_trial);
      accepted = next >= value + 1e-4 * t * slope || s.cwiseProduct(g_trial).norm() <= (1 - 1e-4 * t) * residual;
      if (accepted) {
        y.swap(trial);
        g.swap(g_trial);
        r.swap(r_trial);
        D.swap(D_trial);
        status.swap(status_trial);
        value = next;
      }
    }
    // A frozen matrix that does not take the scaled gradient down tenfold is made afresh.
    if (frozen && (!accepted || !(s.cwiseProduct(g).norm() <= 0.1 * residual))) {
      frozen_valid_ = false;
      if (!accepted) continue;
    }
    if (!accepted) break;
  }
  if (!result.converged) return;
  // The impulses r = P_K(J y) (keep_velocities: a point within `boundary` x its shift of its
  // cone's surface is on it), and y kept for the next step (0 for the bodies not solved).
  for (std::size_t i = 0; i < np; ++i) {
    ContactRow& row = rows[stick[i]];
    const Vec3 next = weight_[i] * r[i];
    if (keep_velocities) {
      const Vec3 shifted = next + Vec3(row.shift, 0, 0);
      const double inside = (row.mu * shifted[0] - std::hypot(shifted[1], shifted[2])) / std::sqrt(1 + row.mu * row.mu);
      status[i] = !(inside > boundary * row.shift)
                      ? (shifted.norm() > boundary * row.shift ? ContactStatus::slide : ContactStatus::open)
                      : ContactStatus::stick;
    }
    apply_impulse(row, next - row.r, inv, v);
    row.r = next;
    row.status = status[i];
  }
  // rest: the polished bodies are at rest: their velocities are set to zero exactly, not left at
  // the round-off of the impulses' sum (within rest_speed of it), so that their poses stay the
  // same bit for bit and a still structure's next step sees the same geometry.
  std::fill(rest_y_.begin(), rest_y_.end(), Vec6::Zero());
  for (int i = 0; i < m; ++i) {
    rest_y_[bodies[i]] = y.segment<6>(6 * i);
    if (!keep_velocities) v[bodies[i]].setZero();
  }
  result.applied = true;
  result.rows = int(np);
}

}  // namespace grainbreak
