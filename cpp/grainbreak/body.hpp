// Rigid bodies: immutable model (shape, mass) separate from mutable state and drive.
#pragma once
#include <array>
#include <string>
#include <vector>

#include "grainbreak/convex_shape.hpp"

namespace grainbreak {

// What never changes during a run: geometry in the principal body frame and mass properties.
struct BodyModel {
  ConvexShape shape;            // body frame: origin at the centre of mass, principal axes
  double density = 0;           // kg/m^3 (0 for a fixed body given without density)
  double mass = 0;              // kg
  Vec3 inertia = Vec3::Zero();  // principal moments, kg m^2
  bool fixed = false;           // fixed bodies have infinite mass and zero velocity
  int material = 0;             // index into the World's material names
};

// What the integrator advances.
struct BodyState {
  Vec3 position = Vec3::Zero();        // centre of mass, world
  Quat orientation = Quat::Identity(); // body frame -> world, unit
  Vec3 velocity = Vec3::Zero();
  Vec3 angular_velocity = Vec3::Zero();  // world frame
};

// Imposed velocity components (world frame) and external loads, set by the user.
struct BodyDrive {
  std::array<bool, 6> imposed{};      // linear x,y,z then angular x,y,z
  Vec6 imposed_value = Vec6::Zero();
  Vec3 force = Vec3::Zero();          // N, world, applied at the centre of mass
  Vec3 torque = Vec3::Zero();         // N m, world

  bool any_imposed() const {
    for (bool b : imposed) if (b) return true;
    return false;
  }
  bool all_imposed() const {
    for (bool b : imposed) if (!b) return false;
    return true;
  }
};

// The smallest body accepted (bounding-box diagonal of its vertices, m): below it the absolute
// round-off of positions (1e-16 of coordinates of order 1 m) is no longer small beside the body.
constexpr double kMinimumBodySize = 1e-9;

// Builds a body from world-space vertices: hull, mass properties, principal frame.
// `what` names the body in error messages. Density must be > 0 unless fixed (then it may be 0);
// a body smaller than kMinimumBodySize is an InputError.
BodyModel make_body_model(const std::vector<Vec3>& world_vertices, double density, bool fixed,
                          const std::string& what, BodyState& initial_state);

// Effective inverse mass of a body with some velocity components imposed (world frame).
struct InverseMass {
  Vec3 linear = Vec3::Zero();   // diagonal, world axes
  Mat3 angular = Mat3::Zero();  // world frame
  bool responds() const { return linear.any() || angular.any(); }
};
InverseMass inverse_mass(const BodyModel& model, const BodyDrive& drive, const Mat3& rotation);

}  // namespace grainbreak
