// A World step's rows as a given problem (W assembled from the rows' Jacobians), and the hybrid on them.
#include "grainbreak/row_problem.hpp"

#include <algorithm>
#include <cmath>

#include "grainbreak/newton_solver.hpp"

namespace grainbreak {

namespace {

// One side of a row: the body, the sign of the row's Jacobian on it and its lever-arm rows.
struct Side {
  int row;
  double sign;  // -1 on body a, +1 on body b
};

// J_a M_s^-1 J_b^T on the shared body s (sides sa of row a, sb of row b).
Mat3 coupling(const ContactRow& a, const Mat3& arm_a, const ContactRow& b, const Mat3& arm_b, const InverseMass& m) {
  return a.basis * m.linear.asDiagonal() * b.basis.transpose() + arm_a * m.angular * arm_b.transpose();
}

}  // namespace

FrictionProblemData row_problem(const std::vector<ContactRow>& rows, const std::vector<InverseMass>& inv,
                                std::vector<double>* r_out) {
  const int nr = int(rows.size());
  int bodies = 0;
  for (const ContactRow& row : rows) bodies = std::max({bodies, row.a + 1, row.b + 1});
  // The rows on each responding body.
  std::vector<std::vector<Side>> on_body(bodies);
  for (int k = 0; k < nr; ++k) {
    const ContactRow& row = rows[k];
    if (row.a_responds) on_body[row.a].push_back({k, -1.0});
    if (row.b_responds) on_body[row.b].push_back({k, +1.0});
  }
  FrictionProblemData p;
  p.contacts = nr;
  p.row_ptr.assign(3 * std::size_t(nr) + 1, 0);
  p.q.resize(3 * std::size_t(nr));
  p.mu.resize(nr);
  // Block row a: the blocks W_ab of every row b sharing a responding body with a (slot[b]: its
  // place in `blocks`, -1 if none yet).
  std::vector<int> slot(nr, -1), columns;
  std::vector<Mat3> blocks;
  for (int a = 0; a < nr; ++a) {
    const ContactRow& ra = rows[a];
    columns.clear();
    blocks.clear();
    for (int side = 0; side < 2; ++side) {
      const bool responds = side == 0 ? ra.a_responds : ra.b_responds;
      if (!responds) continue;
      const int body = side == 0 ? ra.a : ra.b;
      const double sign_a = side == 0 ? -1.0 : 1.0;
      const Mat3& arm_a = side == 0 ? ra.arm_a : ra.arm_b;
      for (const Side& s : on_body[body]) {
        const ContactRow& rb = rows[s.row];
        const Mat3& arm_b = rb.a == body ? rb.arm_a : rb.arm_b;
        if (slot[s.row] < 0) {
          slot[s.row] = int(blocks.size());
          columns.push_back(s.row);
          blocks.push_back(Mat3::Zero());
        }
        blocks[slot[s.row]] += (sign_a * s.sign) * coupling(ra, arm_a, rb, arm_b, inv[body]);
      }
    }
    // An elastic bond point's law holds on u~ = u + C r (nlgs.hpp): its diagonal block is W + C.
    if (ra.compliance_n != 0 || ra.compliance_t != 0) {
      if (slot[a] < 0) {
        slot[a] = int(blocks.size());
        columns.push_back(a);
        blocks.push_back(Mat3::Zero());
      }
      blocks[slot[a]].diagonal() += Vec3(ra.compliance_n, ra.compliance_t, ra.compliance_t);
    }
    std::vector<int> order(columns.size());
    for (std::size_t k = 0; k < order.size(); ++k) order[k] = int(k);
    std::sort(order.begin(), order.end(), [&](int x, int y) { return columns[x] < columns[y]; });
    // q~ = q - W (s e_n) on bond points (shifted variables; W + C on elastic ones).
    Vec3 q = ra.q;
    for (int k : order)
      if (rows[columns[k]].shift != 0) q -= rows[columns[k]].shift * blocks[k].col(0);
    for (int i = 0; i < 3; ++i) {
      for (int k : order)
        for (int c = 0; c < 3; ++c) {
          p.col_index.push_back(3 * columns[k] + c);
          p.values.push_back(blocks[k](i, c));
        }
      p.row_ptr[3 * a + i + 1] = int(p.values.size());
      p.q[3 * a + i] = q[i];
    }
    p.mu[a] = ra.mu;
    for (int b : columns) slot[b] = -1;
  }
  if (r_out) {
    r_out->resize(3 * std::size_t(nr));
    for (int k = 0; k < nr; ++k) {
      (*r_out)[3 * k] = rows[k].r[0] + rows[k].shift;
      (*r_out)[3 * k + 1] = rows[k].r[1];
      (*r_out)[3 * k + 2] = rows[k].r[2];
    }
  }
  return p;
}

NlgsResult solve_rows_hybrid(std::vector<ContactRow>& rows, std::vector<Vec6>& v, const std::vector<InverseMass>& inv,
                             const NlgsSettings& settings) {
  if (rows.empty()) return NlgsResult{};
  std::vector<double> r;
  PreparedProblem P;
  try {
    P = prepare(row_problem(rows, inv, &r));
  } catch (const InputError&) {
    // A diagonal block that is not positive definite (a point on a driven body, whose W is
    // singular): the given-problem solvers need them regular, the World's NLGS does not.
    return solve_nlgs(rows, v, inv, settings);
  }
  const std::vector<Vec6> free = v;
  double tolerance = settings.tolerance;
  NlgsResult result;
  // The World's error (its criterion's) may be above the tolerance where the given-problem error
  // (Siconos', over the whole problem) passes: Siconos' normalises bond points by their shifted r
  // and q, the World by the physical ones; and the velocity criterion scores every point alone,
  // where the scene-wide scale hides a light body's violated law (issue 11 §4: a 1e-5 kg
  // tetrahedron kept 1e-4 N s at points separating at 33 m/s, and sank 62 % of its size into a
  // box). Then the step is polished again, to a tolerance tightened by the ratio of the two
  // errors, at most max_attempts times (each from the last iterate: Newton's quadratic steps).
  constexpr int max_attempts = 4;
  for (int attempt = 0; attempt < max_attempts; ++attempt) {
    // At least one sweep, as the World's NLGS: a warm start whose error is below the tolerance
    // can still be far from the law at the contacts of light bodies, which the scene-wide
    // normalisation hides (issue 11: the 1 mm - 10 cm pile gained energy on 0-sweep steps).
    NewtonSettings newton;
    newton.min_sweeps = attempt == 0 ? 1 : 0;
    // A World step's iterates must not depend on the clock: the switch to Newton is decided on
    // counts only (issue 11 §5: with the timed switch two runs of one pile differed).
    newton.timed_switch = false;
    const SolveInfo info = solve_hybrid(P, r, tolerance, settings.max_iterations - result.iterations, newton);
    v = free;
    for (std::size_t k = 0; k < rows.size(); ++k) {
      ContactRow& row = rows[k];
      const Vec3 shifted(r[3 * k], r[3 * k + 1], r[3 * k + 2]);
      // Status from the impulse in the row's own (shifted) variables: at the apex open, on the
      // cone's surface (to 1e-6) slide, inside stick.
      const double rt = std::hypot(shifted[1], shifted[2]);
      row.status = !(shifted[0] > 0)                        ? ContactStatus::open
                   : rt >= (1 - 1e-6) * row.mu * shifted[0] ? ContactStatus::slide
                                                            : ContactStatus::stick;
      row.r = shifted - Vec3(row.shift, 0, 0);
      apply_impulse(row, row.r, inv, v);
    }
    result.iterations += info.iterations + info.newton_iterations;
    result.error = settings.criterion == StopCriterion::velocity
                       ? velocity_error(rows, v, settings.velocity_scale, settings.tolerance, &result.scale,
                                        &result.worst_row)
                       : nlgs_error(rows, v, settings.tolerance, &result.scale);
    result.converged = result.error <= settings.tolerance;
    if (result.converged || !info.converged || !(info.error > 0)) break;
    tolerance *= 0.5 * info.error / result.error;
  }
  return result;
}

}  // namespace grainbreak
