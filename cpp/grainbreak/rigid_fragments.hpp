// The rigid-fragment step (WorldSettings::rigid_fragments, docs/design.md "Rigid fragments"):
// an intact grain moves as one rigid body in the step's contact problem, and its bond impulses
// come from a per-grain problem afterwards.
#pragma once
#include <vector>

#include "grainbreak/body.hpp"
#include "grainbreak/bond.hpp"
#include "grainbreak/nlgs.hpp"

namespace grainbreak {

// What a rigid-fragment step did (StepStats::rigid).
struct RigidFragmentStats {
  int clusters = 0;            // fragments solved as one rigid body
  int global_rows = 0;         // rows of the global problem (between clusters and other bodies)
  int fast_path_clusters = 0;  // clusters whose min-norm bond impulses were admissible (all stick)
  int fallback_clusters = 0;   // clusters whose internal rows and contacts NLGS solved instead
  int fallback_sweeps = 0;     // NLGS sweeps of those fallbacks, summed
  // Diagnostics (which part of a step did not converge; residuals are Siconos' error x its scale,
  // sqrt(sum |e|^2) over the solve's points, m/s).
  bool global_converged = true;     // the global problem (rigid clusters and other bodies)
  double global_residual = 0;       // m/s
  int fallback_hinges = 0;          // fallbacks whose intact points could not hold the cluster rigid
                                    // (min-norm system singular or its residual B r - f above 1e-9)
  int fallback_unconverged = 0;     // fallbacks that stopped at the sweep limit
  int worst_fallback_members = 0;   // the unconverged fallback of largest residual: its members,
  int worst_fallback_intact = 0;    // its intact bond points,
  double worst_fallback_residual = 0;  // its residual, m/s,
  bool worst_fallback_hinge = false;   // and whether it was a hinge
};

// Clusters: fragments (labels as World::fragments) of at least 2 bodies with no fixed body, no
// imposed velocity component and no elastic intact bond. Fills cluster_of (per body: its cluster,
// numbered in order of first body, or -1) and returns the number of clusters.
int rigid_clusters(const std::vector<int>& fragment, const std::vector<BodyModel>& models,
                   const std::vector<BodyDrive>& drives, const std::vector<Bond>& bonds, std::vector<int>& cluster_of);

// Solves a step's rows with every cluster rigid: same contract as solve_nlgs (rows warm-started,
// `velocities` in free and out at the end of the step, statuses set). Rows between two bodies of
// one cluster are its internal rows (its bond points: detection never pairs bodies of one
// fragment); every other row enters the global problem, where a cluster is one body (its mass,
// centre of mass and inertia at q_m, from `models` and `poses`, the step's q_m). Then each
// cluster's internal impulses: the min-norm distribution that gives its bodies the cluster's rigid
// velocity, kept (all stick) when every intact point is inside its Mohr-Coulomb set; otherwise
// NLGS on the internal rows and the cluster's contacts, the bodies beyond them immovable. The returned error and scale are
// the global problem's (the error raised to a fallback's where that is larger).
NlgsResult solve_rigid_fragments(std::vector<ContactRow>& rows, std::vector<Vec6>& velocities,
                                 const std::vector<InverseMass>& inverse_masses, const std::vector<BodyModel>& models,
                                 const std::vector<Pose>& poses, const std::vector<int>& cluster_of, int clusters,
                                 const NlgsSettings& settings, const RowGroups* groups, RigidFragmentStats& stats);

// After the position update: a free cluster whose bodies had one angular velocity before and after
// the step (a rigid motion: every fast-path step) moves as one rigid body, x_i = X + dR (x_i0 - X_0)
// (X: centre of mass, dR: the bodies' common rotation), instead of each body's own first-order
// update, which would spread a spinning cluster by h^2 |w|^2 |x_i - X| / 2 per step.
void rigid_cluster_positions(const std::vector<int>& cluster_of, int clusters, const std::vector<BodyModel>& models,
                             const std::vector<BodyState>& before, std::vector<BodyState>& states);

}  // namespace grainbreak
