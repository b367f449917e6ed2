// Convex hull of a point set with CGAL (the only translation unit that includes CGAL's hull code).
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Surface_mesh.h>
#include <CGAL/convex_hull_3.h>

#include <cmath>
#include <unordered_map>

#include "grainbreak/convex_shape.hpp"

namespace grainbreak {

namespace {
using Kernel = CGAL::Exact_predicates_inexact_constructions_kernel;
using Point = Kernel::Point_3;
using Mesh = CGAL::Surface_mesh<Point>;
}  // namespace

HullMesh convex_hull(const std::vector<Vec3>& points, const std::string& what) {
  if (points.size() < 4)
    throw InputError(what + ": a polyhedron needs at least 4 vertices, got " + std::to_string(points.size()));
  std::vector<Point> cgal_points;
  cgal_points.reserve(points.size());
  for (size_t i = 0; i < points.size(); ++i) {
    const Vec3& p = points[i];
    if (!p.allFinite())
      throw InputError(what + ": vertex " + std::to_string(i) + " is not finite");
    cgal_points.emplace_back(p.x(), p.y(), p.z());
  }
  // Exact predicates: the hull is combinatorially correct even for nearly coplanar input.
  Mesh mesh;
  CGAL::convex_hull_3(cgal_points.begin(), cgal_points.end(), mesh);
  if (mesh.number_of_faces() < 4 || !CGAL::is_closed(mesh) || !CGAL::is_triangle_mesh(mesh))
    throw InputError(what + ": the vertices are coplanar or collinear (no volume)");

  HullMesh hull;
  std::unordered_map<Mesh::Vertex_index, int> index;
  for (Mesh::Vertex_index v : mesh.vertices()) {
    const Point& p = mesh.point(v);
    index[v] = int(hull.vertices.size());
    hull.vertices.emplace_back(p.x(), p.y(), p.z());
  }
  for (Mesh::Face_index f : mesh.faces()) {
    std::array<int, 3> tri{};
    int k = 0;
    for (Mesh::Vertex_index v : CGAL::vertices_around_face(mesh.halfedge(f), mesh)) tri[k++] = index[v];
    hull.triangles.push_back(tri);
  }
  // A hull of positive but negligible volume (a sliver) is degenerate input too.
  const MassProperties mp = mass_properties(hull);
  double extent = 0;
  for (const Vec3& p : hull.vertices) extent = std::max(extent, (p - hull.vertices[0]).norm());
  if (!(mp.volume > 1e-12 * extent * extent * extent))
    throw InputError(what + ": the vertices span no volume (coplanar within round-off)");
  return hull;
}

}  // namespace grainbreak
