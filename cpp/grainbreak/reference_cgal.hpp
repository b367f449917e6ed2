// Exact references for the narrow phase, computed with CGAL (used by tests and benchmarks only).
#pragma once
#include <vector>

#include "grainbreak/types.hpp"

namespace grainbreak {

// Distance between the convex hulls of two point sets and a pair of closest points
// (CGAL::Polytope_distance_d, exact arithmetic; only the results are rounded to double).
struct ReferenceDistance {
  double distance = 0;
  Vec3 point_a = Vec3::Zero();  // on hull(A)
  Vec3 point_b = Vec3::Zero();  // on hull(B); point_b - point_a is unique even when the points are not
};
ReferenceDistance reference_distance(const std::vector<Vec3>& a, const std::vector<Vec3>& b);

// Intersection of the convex hulls of two point sets, computed exactly (CGAL's exact kernel):
// corners are the vertices of each hull inside the other and the crossings of each hull's edges
// with the other hull's triangles; their convex hull is the intersection polytope.
struct ReferenceIntersection {
  bool solid = false;             // the intersection has positive volume
  std::vector<Vec3> vertices;     // #K corners (all candidate corners when not solid; may be empty)
  double volume = 0;
  std::vector<Vec3> normals;      // #P outward unit facet normals (solid only)
  std::vector<double> offsets;    // #P: n.x <= offset inside
  // Width of the polytope along a unit direction: max - min of direction.x over the corners.
  double extent(const Vec3& direction) const;
};
ReferenceIntersection reference_intersection(const std::vector<Vec3>& a, const std::vector<Vec3>& b);

}  // namespace grainbreak
