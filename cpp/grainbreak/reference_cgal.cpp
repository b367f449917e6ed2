// Exact CGAL references: polytope distance (Polytope_distance_d) and intersection polytope (Epeck).
#include "grainbreak/reference_cgal.hpp"

#include <CGAL/Exact_predicates_exact_constructions_kernel.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Gmpzf.h>
#include <CGAL/Polytope_distance_d.h>
#include <CGAL/Polytope_distance_d_traits_3.h>
#include <CGAL/Quotient.h>
#include <CGAL/Surface_mesh.h>
#include <CGAL/convex_hull_3.h>
#include <CGAL/intersections.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <set>

namespace grainbreak {

namespace {

using Epick = CGAL::Exact_predicates_inexact_constructions_kernel;
using Epeck = CGAL::Exact_predicates_exact_constructions_kernel;
using ExactPoint = Epeck::Point_3;
using ExactMesh = CGAL::Surface_mesh<ExactPoint>;

void check_points(const std::vector<Vec3>& points, const char* name) {
  if (points.empty()) throw InputError(std::string("reference: point set ") + name + " is empty");
  for (const Vec3& p : points)
    if (!p.allFinite()) throw InputError(std::string("reference: point set ") + name + " has a non-finite point");
}

Vec3 to_vec(const ExactPoint& p) { return {CGAL::to_double(p.x()), CGAL::to_double(p.y()), CGAL::to_double(p.z())}; }

// Exact convex hull as triangles (CCW from outside) of a point set spanning a volume.
struct ExactHull {
  std::vector<ExactPoint> vertices;
  std::vector<std::array<int, 3>> triangles;
  std::vector<Epeck::Plane_3> planes;  // positive side = outside
};

ExactHull exact_hull(const std::vector<ExactPoint>& points) {
  ExactMesh mesh;
  CGAL::convex_hull_3(points.begin(), points.end(), mesh);
  ExactHull hull;
  std::map<ExactMesh::Vertex_index, int> index;
  for (auto v : mesh.vertices()) {
    index[v] = int(hull.vertices.size());
    hull.vertices.push_back(mesh.point(v));
  }
  for (auto f : mesh.faces()) {
    std::array<int, 3> t{};
    int k = 0;
    for (auto v : CGAL::vertices_around_face(mesh.halfedge(f), mesh)) {
      if (k < 3) t[k] = index[v];
      ++k;
    }
    if (k != 3) continue;
    hull.triangles.push_back(t);
    hull.planes.emplace_back(hull.vertices[t[0]], hull.vertices[t[1]], hull.vertices[t[2]]);
  }
  return hull;
}

bool spans_volume(const std::vector<ExactPoint>& points) {
  if (points.size() < 4) return false;
  // Find two distinct points, a third off their line, a fourth off their plane.
  size_t i1 = 1;
  while (i1 < points.size() && points[i1] == points[0]) ++i1;
  if (i1 == points.size()) return false;
  size_t i2 = 0;
  while (i2 < points.size() && CGAL::collinear(points[0], points[i1], points[i2])) ++i2;
  if (i2 == points.size()) return false;
  for (const ExactPoint& p : points)
    if (!CGAL::coplanar(points[0], points[i1], points[i2], p)) return true;
  return false;
}

bool inside(const ExactHull& hull, const ExactPoint& p) {
  for (const auto& plane : hull.planes)
    if (plane.oriented_side(p) == CGAL::ON_POSITIVE_SIDE) return false;
  return true;
}

// Crossings of the edges of `from` with the triangles of `to`.
void edge_crossings(const ExactHull& from, const ExactHull& to, std::vector<ExactPoint>& out) {
  std::set<std::pair<int, int>> seen;
  for (const auto& t : from.triangles) {
    for (int k = 0; k < 3; ++k) {
      const int i = std::min(t[k], t[(k + 1) % 3]), j = std::max(t[k], t[(k + 1) % 3]);
      if (!seen.insert({i, j}).second) continue;
      const Epeck::Segment_3 segment(from.vertices[i], from.vertices[j]);
      for (const auto& u : to.triangles) {
        const Epeck::Triangle_3 triangle(to.vertices[u[0]], to.vertices[u[1]], to.vertices[u[2]]);
        if (!CGAL::do_intersect(segment, triangle)) continue;
        const auto result = CGAL::intersection(segment, triangle);
        if (!result) continue;
        if (const ExactPoint* p = boost::get<ExactPoint>(&*result)) {
          out.push_back(*p);
        } else if (const Epeck::Segment_3* s = boost::get<Epeck::Segment_3>(&*result)) {
          out.push_back(s->source());
          out.push_back(s->target());
        }
      }
    }
  }
}

}  // namespace

ReferenceDistance reference_distance(const std::vector<Vec3>& a, const std::vector<Vec3>& b) {
  check_points(a, "A");
  check_points(b, "B");
  using ET = CGAL::Gmpzf;
  using Traits = CGAL::Polytope_distance_d_traits_3<Epick, ET, double>;
  std::vector<Epick::Point_3> pa, pb;
  for (const Vec3& p : a) pa.emplace_back(p.x(), p.y(), p.z());
  for (const Vec3& p : b) pb.emplace_back(p.x(), p.y(), p.z());
  CGAL::Polytope_distance_d<Traits> pd(pa.begin(), pa.end(), pb.begin(), pb.end());
  ReferenceDistance r;
  r.distance = std::sqrt(CGAL::to_double(CGAL::Quotient<ET>(pd.squared_distance_numerator(), pd.squared_distance_denominator())));
  // Realising points in homogeneous coordinates (x, y, z, w).
  auto point = [](auto begin) {
    ET c[4];
    for (int k = 0; k < 4; ++k, ++begin) c[k] = *begin;
    return Vec3(CGAL::to_double(CGAL::Quotient<ET>(c[0], c[3])), CGAL::to_double(CGAL::Quotient<ET>(c[1], c[3])),
                CGAL::to_double(CGAL::Quotient<ET>(c[2], c[3])));
  };
  r.point_a = point(pd.realizing_point_p_coordinates_begin());
  r.point_b = point(pd.realizing_point_q_coordinates_begin());
  return r;
}

ReferenceIntersection reference_intersection(const std::vector<Vec3>& a, const std::vector<Vec3>& b) {
  check_points(a, "A");
  check_points(b, "B");
  std::vector<ExactPoint> ea, eb;
  for (const Vec3& p : a) ea.emplace_back(p.x(), p.y(), p.z());
  for (const Vec3& p : b) eb.emplace_back(p.x(), p.y(), p.z());
  if (!spans_volume(ea) || !spans_volume(eb)) throw InputError("reference: a point set spans no volume");
  const ExactHull ha = exact_hull(ea), hb = exact_hull(eb);

  std::vector<ExactPoint> corners;
  for (const ExactPoint& p : ha.vertices)
    if (inside(hb, p)) corners.push_back(p);
  for (const ExactPoint& p : hb.vertices)
    if (inside(ha, p)) corners.push_back(p);
  edge_crossings(ha, hb, corners);
  edge_crossings(hb, ha, corners);

  ReferenceIntersection r;
  if (!spans_volume(corners)) {
    for (const ExactPoint& p : corners) r.vertices.push_back(to_vec(p));
    return r;
  }
  const ExactHull hi = exact_hull(corners);
  r.solid = true;
  for (const ExactPoint& p : hi.vertices) r.vertices.push_back(to_vec(p));
  // Exact volume: signed tetrahedra from the first corner.
  Epeck::FT volume = 0;
  for (const auto& t : hi.triangles)
    volume += CGAL::volume(hi.vertices[0], hi.vertices[t[0]], hi.vertices[t[1]], hi.vertices[t[2]]);
  r.volume = CGAL::to_double(volume);
  for (size_t k = 0; k < hi.triangles.size(); ++k) {
    const auto& plane = hi.planes[k];
    Vec3 n(CGAL::to_double(plane.a()), CGAL::to_double(plane.b()), CGAL::to_double(plane.c()));
    const double len = n.norm();
    r.normals.push_back(n / len);
    r.offsets.push_back(-CGAL::to_double(plane.d()) / len);
  }
  return r;
}

double ReferenceIntersection::extent(const Vec3& direction) const {
  if (vertices.empty()) return 0;
  double lo = direction.dot(vertices[0]), hi = lo;
  for (const Vec3& p : vertices) {
    lo = std::min(lo, direction.dot(p));
    hi = std::max(hi, direction.dot(p));
  }
  return hi - lo;
}

}  // namespace grainbreak
