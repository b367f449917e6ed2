// A given frictional contact problem (W, q, mu), as in fclib's fclib_local: u = W r + q.
#pragma once
#include <vector>

#include "grainbreak/types.hpp"

namespace grainbreak {

// W in compressed sparse rows, n = 3 * contacts, unknowns ordered (n, t1, t2) per contact.
struct FrictionProblemData {
  int contacts = 0;
  std::vector<int> row_ptr;     // n+1
  std::vector<int> col_index;   // nnz
  std::vector<double> values;   // nnz
  std::vector<double> q;        // n
  std::vector<double> mu;       // contacts
};

struct SolveInfo {
  double error = 0;       // MODEL.md §6 error at exit
  int iterations = 0;     // sweeps done
  bool converged = false;
  double seconds = 0;     // wall time of the sweeps
};

// Checks shapes, finiteness, mu >= 0 and positive diagonal 3x3 blocks; throws InputError.
void validate(const FrictionProblemData& problem);

// u = W r + q.
std::vector<double> velocity(const FrictionProblemData& problem, const std::vector<double>& r);

// Relative error of MODEL.md §6 for given r (u recomputed as W r + q).
double frictional_error(const FrictionProblemData& problem, const std::vector<double>& r);

// Nonlinear Gauss-Seidel with the exact local solver; r is the initial guess and the result.
SolveInfo solve_nlgs(const FrictionProblemData& problem, std::vector<double>& r, double tolerance,
                     int max_iterations);

}  // namespace grainbreak
