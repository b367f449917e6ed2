// A force that grows linearly in time on one body, stepped in C++: the quasi-static load ramp of
// a crushing test (crushing.crush), without a round trip to Python per step.
#pragma once
#include "grainbreak/world.hpp"

namespace grainbreak {

// Over step k (the step that ends at time k dt of the ramp) the body is pushed by
//   force = offset + load_k direction,  load_k = rate k dt,
// set before the step (World::apply_force, kept afterwards). With scale_warm_start, each step
// k > 1 starts its solve from the last impulses times (load_k + carried) / (load_k - rate dt +
// carried) (World::set_warm_start_scale): the ratio of the force the scene carries to come to
// the last one's, `carried` being what it carries besides the ramp (a grain's weight). The
// arithmetic is that of crushing.crush's Python loop, operation for operation.
struct ForceRamp {
  int body = -1;
  double rate = 0;                        // N/s
  Vec3 direction = Vec3(0, 0, -1);        // unit vector of the ramp's force
  Vec3 offset = Vec3::Zero();             // N, constant part (e.g. the body's weight compensated)
  double carried = 0;                     // N, see above
  bool scale_warm_start = true;
  bool stop_on_break = true;              // stop after a step in which bond points broke
  std::vector<int> kinetic_bodies;        // bodies whose kinetic energy bound is reported
};

// What the steps of step_ramp did, summed or maxed over them.
struct RampStats {
  long last_step = 0;          // the ramp step k the run stopped after (first - 1 if none ran)
  int unconverged = 0;         // steps that hit the sweep limit
  double worst_error = 0;      // largest solver error of a step (0 if none ran)
  long sweeps = 0;             // NLGS sweeps
  double peak_reaction = 0;    // largest reaction on the body against direction (N), floored at 0
  int broken_points = 0;       // bond points broken in the last step run
  int least_norm_unsolved = 0;  // steps whose least-norm bond impulses did not converge (World: bond_impulses)
  // After the last step run: an upper bound on the kinetic energy (J) of ramp.kinetic_bodies,
  // translational + rotational, that holds for any evaluation order of its sums (see kinetic_bound).
  double kinetic_bound = 0;
};

// KE + 1e-9 x (sum m |v|^2 + I_max |w|^2) / 2 over the bodies (fixed ones contribute nothing):
// above the kinetic energy of their states as any double-precision evaluation of it rounds (the
// rounding of each term is a few epsilon of m |v|^2 or I_max |w|^2, whatever the inertia ratio).
// crushing.crush skips the exact (numpy) evaluation of a check whose bound cannot raise the
// largest ratio seen: the same result, computed once where it matters.
double kinetic_bound(const World& world, const std::vector<int>& bodies);

// Runs ramp steps k = first ... last (first >= 1), stopping early after a step in which bond
// points broke when ramp.stop_on_break. Throws InputError on a bad body, rate or step range.
RampStats step_ramp(World& world, const ForceRamp& ramp, long first, long last);

}  // namespace grainbreak
