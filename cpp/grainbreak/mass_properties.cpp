// Exact volume, centroid and inertia of a closed triangle mesh (signed tetrahedra from the origin).
#include <cmath>

#include "grainbreak/convex_shape.hpp"

namespace grainbreak {

MassProperties mass_properties(const HullMesh& mesh) {
  // Accumulate about a reference point inside the hull (the vertex mean) for accuracy.
  Vec3 ref = Vec3::Zero();
  for (const Vec3& p : mesh.vertices) ref += p;
  ref /= double(mesh.vertices.size());

  double volume = 0;
  Vec3 first = Vec3::Zero();
  Mat3 second = Mat3::Zero();  // integral of x x^T about ref
  for (const auto& t : mesh.triangles) {
    const Vec3 a = mesh.vertices[t[0]] - ref, b = mesh.vertices[t[1]] - ref, c = mesh.vertices[t[2]] - ref;
    const double v = a.dot(b.cross(c)) / 6.0;  // signed volume of tetrahedron (0, a, b, c)
    volume += v;
    first += v * (a + b + c) / 4.0;
    // Integral of x x^T over a tetrahedron with one vertex at the origin: v/20 (sum + sum of outer products).
    const Vec3 s = a + b + c;
    second += v / 20.0 * (a * a.transpose() + b * b.transpose() + c * c.transpose() + s * s.transpose());
  }
  MassProperties mp;
  mp.volume = volume;
  if (!(volume > 0)) return mp;
  const Vec3 centroid_rel = first / volume;
  mp.centroid = ref + centroid_rel;
  // Covariance about the centroid, then the inertia tensor trace(C) I - C.
  const Mat3 C = second - volume * centroid_rel * centroid_rel.transpose();
  mp.inertia = C.trace() * Mat3::Identity() - C;
  return mp;
}

}  // namespace grainbreak
