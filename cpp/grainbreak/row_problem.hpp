// A World step's rows as a given problem u = W r + q (fclib_local), and the hybrid solver on them.
#pragma once
#include <vector>

#include "grainbreak/frictional_problem.hpp"
#include "grainbreak/nlgs.hpp"

namespace grainbreak {

// The step's problem of `rows` (one contact per row, in order): W_ab = sum over the bodies that
// rows a and b share of J_a M^-1 J_b^T (3x3 blocks, only between rows sharing a body that
// responds to impulses), q = the rows' free local velocities, mu = the rows' friction.
// Bond points are written in their shifted variables (MODEL.md §6): r~ = r + s e_n with s the
// row's shift c_n S h, so q~ = q - W (s e_n) and the friction is c_t / c_n; their solutions are
// Coulomb solutions in r~. An elastic bond point's law is on u~ = u + C r: its diagonal block is
// W_aa + C (C = diag(compliance_n, compliance_t, compliance_t)), and W + C enters q~.
// `r` (optional) receives the rows' impulses in the same (shifted) variables, 3 per row.
FrictionProblemData row_problem(const std::vector<ContactRow>& rows, const std::vector<InverseMass>& inverse_masses,
                                std::vector<double>* r = nullptr);

// The hybrid NLGS + Newton solver (newton_solver.hpp) on a World step: same contract as
// solve_nlgs (nlgs.hpp): rows warm-started, velocities in free and out at the end of the step,
// statuses set from the final impulses, error as the settings' criterion (nlgs_error or velocity_error).
NlgsResult solve_rows_hybrid(std::vector<ContactRow>& rows, std::vector<Vec6>& velocities,
                             const std::vector<InverseMass>& inverse_masses, const NlgsSettings& settings);

}  // namespace grainbreak
