// NLGS on a given sparse problem u = W r + q (fclib_local), with the exact local solver.
#include "grainbreak/frictional_problem.hpp"

#include <chrono>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <cmath>

#include "grainbreak/local_solver.hpp"

namespace grainbreak {

namespace {

// Row block i of W r, added to out (3 values).
inline void add_row_block(const FrictionProblemData& p, const std::vector<double>& r, int i,
                          double out[3]) {
  for (int k = 0; k < 3; ++k) {
    const int row = 3 * i + k;
    double s = 0;
    for (int j = p.row_ptr[row]; j < p.row_ptr[row + 1]; ++j) s += p.values[j] * r[p.col_index[j]];
    out[k] += s;
  }
}

// Diagonal 3x3 block of contact i.
Mat3 diagonal_block(const FrictionProblemData& p, int i) {
  Mat3 W = Mat3::Zero();
  for (int k = 0; k < 3; ++k) {
    const int row = 3 * i + k;
    for (int j = p.row_ptr[row]; j < p.row_ptr[row + 1]; ++j) {
      const int col = p.col_index[j] - 3 * i;
      if (col >= 0 && col < 3) W(k, col) += p.values[j];
    }
  }
  return W;
}

double norm2(const std::vector<double>& x) {
  double s = 0;
  for (double v : x) s += v * v;
  return std::sqrt(s);
}

}  // namespace

void validate(const FrictionProblemData& p) {
  const long n = 3L * p.contacts;
  if (p.contacts <= 0) throw InputError("frictional problem: no contacts");
  if (long(p.row_ptr.size()) != n + 1)
    throw InputError("frictional problem: W has " + std::to_string(p.row_ptr.size() - 1) +
                     " rows, expected 3 x " + std::to_string(p.contacts));
  if (long(p.q.size()) != n) throw InputError("frictional problem: q has wrong length");
  if (long(p.mu.size()) != p.contacts) throw InputError("frictional problem: mu has wrong length");
  if (p.row_ptr[0] != 0 || p.row_ptr[n] != long(p.values.size()) ||
      p.col_index.size() != p.values.size())
    throw InputError("frictional problem: W's compressed-row arrays are inconsistent");
  for (long row = 0; row < n; ++row) {
    if (p.row_ptr[row + 1] < p.row_ptr[row])
      throw InputError("frictional problem: W's row pointers decrease at row " + std::to_string(row));
    for (int j = p.row_ptr[row]; j < p.row_ptr[row + 1]; ++j) {
      if (p.col_index[j] < 0 || p.col_index[j] >= n)
        throw InputError("frictional problem: W has column index " + std::to_string(p.col_index[j]) +
                         " out of range in row " + std::to_string(row));
      if (!std::isfinite(p.values[j]))
        throw InputError("frictional problem: W has a non-finite entry in row " + std::to_string(row));
    }
  }
  for (long k = 0; k < n; ++k)
    if (!std::isfinite(p.q[k])) throw InputError("frictional problem: q[" + std::to_string(k) + "] is not finite");
  for (int i = 0; i < p.contacts; ++i) {
    if (!(p.mu[i] >= 0) || !std::isfinite(p.mu[i]))
      throw InputError("frictional problem: mu[" + std::to_string(i) + "] must be finite and >= 0");
    // Positive definite in the sense x.W x > 0 for x != 0: the symmetric part's eigenvalues (W is
    // not exactly symmetric in real fclib problems).
    const Mat3 W = diagonal_block(p, i);
    const Mat3 S = 0.5 * (W + W.transpose());
    const Eigen::SelfAdjointEigenSolver<Mat3> eig(S, Eigen::EigenvaluesOnly);
    if (!(W(0, 0) > 0) || eig.info() != Eigen::Success || !(eig.eigenvalues().minCoeff() > 0))
      throw InputError("frictional problem: diagonal block of contact " + std::to_string(i) +
                       " is not positive definite");
  }
}

std::vector<double> velocity(const FrictionProblemData& p, const std::vector<double>& r) {
  std::vector<double> u(p.q);
  for (int i = 0; i < p.contacts; ++i) add_row_block(p, r, i, &u[3 * i]);
  return u;
}

double frictional_error(const FrictionProblemData& p, const std::vector<double>& r) {
  const std::vector<double> u = velocity(p, r);
  double sum = 0;
  for (int i = 0; i < p.contacts; ++i)
    sum += local_error_squared(Vec3(r[3 * i], r[3 * i + 1], r[3 * i + 2]),
                               Vec3(u[3 * i], u[3 * i + 1], u[3 * i + 2]), p.mu[i]);
  const double scale = std::max({norm2(p.q), norm2(r), norm2(u)});
  return scale > 0 ? std::sqrt(sum) / scale : std::sqrt(sum);
}

SolveInfo solve_nlgs(const FrictionProblemData& p, std::vector<double>& r, double tolerance,
                     int max_iterations) {
  validate(p);
  if (long(r.size()) != 3L * p.contacts) r.assign(3 * p.contacts, 0.0);
  std::vector<Mat3> Wii(p.contacts);
  for (int i = 0; i < p.contacts; ++i) Wii[i] = diagonal_block(p, i);

  SolveInfo info;
  const auto t0 = std::chrono::steady_clock::now();
  info.error = frictional_error(p, r);
  while (info.error > tolerance && info.iterations < max_iterations) {
    // One Gauss-Seidel sweep: local velocity from the latest impulses, exact local solve.
    for (int i = 0; i < p.contacts; ++i) {
      Vec3 ri(r[3 * i], r[3 * i + 1], r[3 * i + 2]);
      double u[3] = {p.q[3 * i], p.q[3 * i + 1], p.q[3 * i + 2]};
      add_row_block(p, r, i, u);
      const Vec3 qloc = Vec3(u[0], u[1], u[2]) - Wii[i] * ri;
      solve_local_coulomb(Wii[i], qloc, p.mu[i], ri);
      r[3 * i] = ri[0];
      r[3 * i + 1] = ri[1];
      r[3 * i + 2] = ri[2];
    }
    ++info.iterations;
    info.error = frictional_error(p, r);
    if (!std::isfinite(info.error))
      throw NumericalError("frictional problem: NaN in the solver at sweep " + std::to_string(info.iterations));
  }
  info.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  info.converged = info.error <= tolerance;
  return info;
}

}  // namespace grainbreak
