// The load ramp of a crushing test, stepped in C++ (force_ramp.hpp).
#include "grainbreak/force_ramp.hpp"

#include <cmath>
#include <string>

namespace grainbreak {

double kinetic_bound(const World& world, const std::vector<int>& bodies) {
  double energy = 0, scale = 0;
  for (const int i : bodies) {
    const BodyModel& m = world.model(i);
    if (m.fixed) continue;
    const BodyState& s = world.state(i);
    // The angular velocity in the principal frame: R^T w.
    const Vec3 w = s.orientation.conjugate() * s.angular_velocity;
    const double translation = m.mass * s.velocity.squaredNorm();
    energy += translation + m.inertia.dot(w.cwiseProduct(w));
    scale += translation + m.inertia.maxCoeff() * s.angular_velocity.squaredNorm();
  }
  return 0.5 * energy + 0.5e-9 * scale;
}

RampStats step_ramp(World& world, const ForceRamp& ramp, long first, long last) {
  if (ramp.body < 0 || ramp.body >= world.num_bodies())
    throw InputError("step_ramp: body " + std::to_string(ramp.body) + " out of range (" +
                     std::to_string(world.num_bodies()) + " bodies)");
  if (!(std::isfinite(ramp.rate) && ramp.rate >= 0)) throw InputError("step_ramp: rate must be finite and >= 0");
  if (!ramp.direction.allFinite() || !ramp.offset.allFinite() || !std::isfinite(ramp.carried))
    throw InputError("step_ramp: direction, offset and carried must be finite");
  for (const int i : ramp.kinetic_bodies)
    if (i < 0 || i >= world.num_bodies())
      throw InputError("step_ramp: kinetic body " + std::to_string(i) + " out of range");
  if (first < 1) throw InputError("step_ramp: first must be >= 1, got " + std::to_string(first));
  const double dt = world.settings().dt;
  RampStats out;
  out.last_step = first - 1;
  for (long k = first; k <= last; ++k) {
    // As crushing.crush: load = rate k dt, the warm-start ratio, then the force (this file is
    // compiled without floating-point contraction, so each operation rounds as Python's).
    const double load = ramp.rate * double(k) * dt;
    if (ramp.scale_warm_start && k > 1)
      world.set_warm_start_scale((load + ramp.carried) / (load - ramp.rate * dt + ramp.carried));
    world.apply_force(ramp.body, ramp.offset + load * ramp.direction, Vec3::Zero());
    const StepStats& s = world.step();
    out.last_step = k;
    out.unconverged += !s.converged;
    out.least_norm_unsolved += !s.least_norm_solved;
    if (s.error > out.worst_error) out.worst_error = s.error;
    out.sweeps += s.iterations;
    const double reaction = -ramp.direction.dot(world.reaction(ramp.body));
    if (reaction > out.peak_reaction) out.peak_reaction = reaction;
    out.broken_points = s.broken_points;
    if (ramp.stop_on_break && s.broken_points > 0) break;
  }
  if (!ramp.kinetic_bodies.empty()) out.kinetic_bound = kinetic_bound(world, ramp.kinetic_bodies);
  return out;
}

}  // namespace grainbreak
