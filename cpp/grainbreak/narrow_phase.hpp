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
// - Overlapping: the normal is a minimum-penetration direction (SAT over face normals and the edge
//   pairs that form faces of the Minkowski difference); faces are preferred over edge axes, and
//   one body's face over the other's, when within 1e-6 of the smaller shape size and the face's
//   clipped manifold contains the deepest point. The smallest gap is then minus the depth.
// - Separated: the smallest gap is the exact distance and the normal the exact closest direction
//   (from the SAT axis when a feature pair realises it, else from the closest features).
// - Points: face contacts clip the incident face against the reference face's side planes and
//   keep at most 4 (deepest, farthest from it, then the two adding most area); edge-edge,
//   vertex-edge and vertex-vertex give 1 point, parallel edges 2. No point has gap > alert.
// - feature_id = code(feature of A) << 32 | code(feature of B), with vertex v -> 3v, edge e ->
//   3e + 1, face f -> 3f + 2 (indices into the ConvexShape arrays): the same for a point whichever
//   body holds the reference face. No heap allocation for shapes with up to ~30 edges per body.
bool collide(const ConvexShape& a, const Pose& pose_a, const ConvexShape& b, const Pose& pose_b,
             double alert, Manifold& out);

// A body at its pose, for the pre-test below: position, vertices rotated to the world (R v, #V)
// and face normals rotated to the world (R n, #F).
struct PosedShape {
  const ConvexShape* shape;
  Vec3 position;
  const Vec3* rotated_vertices;
  const Vec3* rotated_normals;
};

// True when a face plane of one body has every vertex of the other more than alert + margin
// beyond it, evaluated in world axes. collide() tests every face plane of both bodies against
// alert (in A's body frame) and returns false when one is farther, so for such a pair it would
// return false: the pair can be skipped without changing any result. The margin, 1e-12 of the
// distance between the bodies plus their radii, covers the round-off between the two evaluations
// (a few 1e-16 of those lengths). Cheaper than collide's rejection: no frame change.
bool separated_by_face_plane(const PosedShape& a, const PosedShape& b, double alert);

}  // namespace grainbreak
