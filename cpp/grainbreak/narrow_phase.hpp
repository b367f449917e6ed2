// Narrow phase between two convex polyhedra: contact manifold with one normal and <= 4 points.
#pragma once
#include <array>
#include <cstdint>

#include "grainbreak/convex_shape.hpp"

namespace grainbreak {

struct ManifoldPoint {
  Vec3 point = Vec3::Zero();  // world position, midway between the two surfaces along the normal
  double gap = 0;             // signed distance along the normal, negative = penetration
  uint64_t feature_id = 0;    // which features produced it; stable while the features persist
};

struct Manifold {
  Vec3 normal = Vec3::UnitZ();  // unit, from body A to body B
  int count = 0;                // 0..4 points
  std::array<ManifoldPoint, 4> points;
  // Face-face manifold (at least 3 points within alert): area of the clipped overlap polygon
  // projected on the reference face (shared equally by the points); 0 otherwise.
  double area = 0;
};

// Fills `out` and returns true when the shapes are closer than `alert` (or overlap).
bool collide(const ConvexShape& a, const Pose& pose_a, const ConvexShape& b, const Pose& pose_b,
             double alert, Manifold& out);

}  // namespace grainbreak
