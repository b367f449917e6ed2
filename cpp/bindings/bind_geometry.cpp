// Bindings of convex hulls, mass properties and convex shapes.
#include <pybind11/eigen.h>
#include <cmath>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include "bindings.hpp"
#include "grainbreak/convex_shape.hpp"
#include "grainbreak/narrow_phase.hpp"
#include "grainbreak/reference_cgal.hpp"

namespace py = pybind11;
using namespace grainbreak;

namespace grainbreak_bindings {

using RowMatrixX3i = Eigen::Matrix<int, Eigen::Dynamic, 3, Eigen::RowMajor>;

HullMesh to_hull_mesh(const Eigen::Ref<const RowMatrixX3d>& V, const Eigen::Ref<const RowMatrixX3i>& T) {
  HullMesh mesh;
  mesh.vertices = to_points(V);
  for (Eigen::Index i = 0; i < T.rows(); ++i) {
    for (int k = 0; k < 3; ++k)
      if (T(i, k) < 0 || T(i, k) >= V.rows())
        throw InputError("triangle " + std::to_string(i) + " has vertex index out of range");
    mesh.triangles.push_back({T(i, 0), T(i, 1), T(i, 2)});
  }
  return mesh;
}

using RowVector3d = Eigen::Matrix<double, 1, 3>;
using RowVector4d = Eigen::Matrix<double, 1, 4>;

// Convex shape of the hull of #P by 3 points, in the frame of the points (no recentering).
ConvexShape shape_of_points(const Eigen::Ref<const RowMatrixX3d>& points, const std::string& what) {
  return make_convex_shape(convex_hull(to_points(points), what));
}

// Pose from a position and a unit quaternion (w, x, y, z).
Pose to_pose(const RowVector3d& position, const RowVector4d& orientation, const std::string& what) {
  if (!position.allFinite() || !orientation.allFinite()) throw InputError(what + ": pose is not finite");
  const double norm = orientation.norm();
  if (!(std::abs(norm - 1) < 1e-6))
    throw InputError(what + ": orientation must be a unit quaternion (w, x, y, z), its norm is " + std::to_string(norm));
  Pose pose;
  pose.x = position.transpose();
  pose.R = Quat(orientation[0], orientation[1], orientation[2], orientation[3]).normalized().toRotationMatrix();
  return pose;
}

py::dict shape_dict(const ConvexShape& s) {
  py::list faces;
  for (int f = 0; f < s.num_faces(); ++f) {
    Eigen::VectorXi loop(s.face_offsets[f + 1] - s.face_offsets[f]);
    for (int k = 0; k < loop.size(); ++k) loop[k] = s.face_vertices[s.face_offsets[f] + k];
    faces.append(loop);
  }
  RowMatrixX3d V(s.vertices.size(), 3), N(s.num_faces(), 3);
  for (size_t i = 0; i < s.vertices.size(); ++i) V.row(i) = s.vertices[i].transpose();
  for (int f = 0; f < s.num_faces(); ++f) N.row(f) = s.face_normals[f].transpose();
  Eigen::Matrix<int, Eigen::Dynamic, 2, Eigen::RowMajor> E(s.edges.size(), 2), EF(s.edges.size(), 2);
  for (size_t e = 0; e < s.edges.size(); ++e) {
    E.row(e) << s.edges[e][0], s.edges[e][1];
    EF.row(e) << s.edge_faces[e][0], s.edge_faces[e][1];
  }
  py::dict d;
  d["vertices"] = V;
  d["faces"] = faces;
  d["normals"] = N;
  d["offsets"] = Eigen::VectorXd(Eigen::Map<const Eigen::VectorXd>(s.face_planes.data(), s.num_faces()));
  d["areas"] = Eigen::VectorXd(Eigen::Map<const Eigen::VectorXd>(s.face_areas.data(), s.num_faces()));
  d["edges"] = E;
  d["edge_faces"] = EF;
  d["bounding_radius"] = s.bounding_radius;
  d["volume"] = s.volume;
  return d;
}

void bind_geometry(py::module_& m) {
  m.def(
      "convex_hull",
      [](const Eigen::Ref<const RowMatrixX3d>& points, const std::string& what) {
        const HullMesh h = convex_hull(to_points(points), what);
        RowMatrixX3d V(h.vertices.size(), 3);
        RowMatrixX3i T(h.triangles.size(), 3);
        for (size_t i = 0; i < h.vertices.size(); ++i) V.row(i) = h.vertices[i].transpose();
        for (size_t i = 0; i < h.triangles.size(); ++i) T.row(i) << h.triangles[i][0], h.triangles[i][1], h.triangles[i][2];
        return py::make_tuple(V, T);
      },
      py::arg("points"), py::arg("what") = "polyhedron",
      "Convex hull of #P by 3 points: (#V by 3 vertices, #T by 3 triangles, CCW from outside), in a canonical order: "
      "vertices in the order of the points, each triangle from its smallest index, triangles sorted. "
      "ValueError naming `what` for degenerate input.");
  m.def(
      "mass_properties",
      [](const Eigen::Ref<const RowMatrixX3d>& V, const Eigen::Ref<const RowMatrixX3i>& T) {
        const MassProperties mp = mass_properties(to_hull_mesh(V, T));
        return py::make_tuple(mp.volume, Vec3(mp.centroid), Mat3(mp.inertia));
      },
      py::arg("vertices"), py::arg("triangles"),
      "(volume, centroid (3,), inertia about the centroid per unit density (3,3)) of a closed, "
      "outward-oriented triangle mesh.");
  m.def(
      "convex_shape",
      [](const Eigen::Ref<const RowMatrixX3d>& points, const std::string& what) {
        return shape_dict(shape_of_points(points, what));
      },
      py::arg("points"), py::arg("what") = "polyhedron",
      "Convex polyhedron of the hull of #P by 3 points, in their frame: dict with vertices (#V,3: "
      "corners only), faces (list of #F index arrays, CCW from outside), normals (#F,3 outward), "
      "offsets (#F: n.x = offset on the face), areas (#F), edges (#E,2 feature edges), edge_faces "
      "(#E,2: edge i->j runs CCW in the first face), bounding_radius, volume.");
  m.def(
      "collide",
      [](const Eigen::Ref<const RowMatrixX3d>& vertices_a, const RowVector3d& position_a, const RowVector4d& orientation_a,
         const Eigen::Ref<const RowMatrixX3d>& vertices_b, const RowVector3d& position_b, const RowVector4d& orientation_b,
         double alert) -> py::object {
        if (!std::isfinite(alert)) throw InputError("collide: alert distance is not finite");
        const ConvexShape a = shape_of_points(vertices_a, "body A"), b = shape_of_points(vertices_b, "body B");
        const Pose pa = to_pose(position_a, orientation_a, "body A"), pb = to_pose(position_b, orientation_b, "body B");
        Manifold mf;
        if (!collide(a, pa, b, pb, alert, mf)) return py::none();
        RowMatrixX3d points(mf.count, 3);
        Eigen::VectorXd gaps(mf.count);
        py::array_t<uint64_t> ids(mf.count);
        for (int k = 0; k < mf.count; ++k) {
          points.row(k) = mf.points[k].point.transpose();
          gaps[k] = mf.points[k].gap;
          ids.mutable_at(k) = mf.points[k].feature_id;
        }
        py::dict d;
        d["normal"] = Vec3(mf.normal);
        d["points"] = points;
        d["gaps"] = gaps;
        d["feature_ids"] = ids;
        d["area"] = mf.area;
        return d;
      },
      py::arg("vertices_a"), py::arg("position_a"), py::arg("orientation_a"), py::arg("vertices_b"),
      py::arg("position_b"), py::arg("orientation_b"), py::arg("alert"),
      "Contact manifold of two convex hulls of #V by 3 body-frame vertices placed at position (3,) "
      "with orientation (4,: w, x, y, z): None when farther apart than alert, else a dict with "
      "normal (3,: unit, from A to B), points (k,3: world, midway between the surfaces), gaps (k,: "
      "negative = penetration), feature_ids (k,: uint64), area (overlap area of a face-face "
      "contact, else 0).");
  m.def(
      "separated_by_face_plane",
      [](const Eigen::Ref<const RowMatrixX3d>& vertices_a, const RowVector3d& position_a, const RowVector4d& orientation_a,
         const Eigen::Ref<const RowMatrixX3d>& vertices_b, const RowVector3d& position_b, const RowVector4d& orientation_b,
         double alert) {
        if (!std::isfinite(alert)) throw InputError("separated_by_face_plane: alert distance is not finite");
        const ConvexShape a = shape_of_points(vertices_a, "body A"), b = shape_of_points(vertices_b, "body B");
        const Pose pa = to_pose(position_a, orientation_a, "body A"), pb = to_pose(position_b, orientation_b, "body B");
        const auto rotated = [](const std::vector<Vec3>& v, const Mat3& R) {
          std::vector<Vec3> out;
          for (const Vec3& x : v) out.push_back(R * x);
          return out;
        };
        const std::vector<Vec3> va = rotated(a.vertices, pa.R), na = rotated(a.face_normals, pa.R);
        const std::vector<Vec3> vb = rotated(b.vertices, pb.R), nb = rotated(b.face_normals, pb.R);
        return separated_by_face_plane(PosedShape{&a, pa.x, va.data(), na.data()}, PosedShape{&b, pb.x, vb.data(), nb.data()},
                                       alert);
      },
      py::arg("vertices_a"), py::arg("position_a"), py::arg("orientation_a"), py::arg("vertices_b"),
      py::arg("position_b"), py::arg("orientation_b"), py::arg("alert"),
      "The World's pre-test before collide (same arguments): True when a face plane of one hull has "
      "every vertex of the other more than alert (plus a 1e-12 round-off margin) beyond it, in which "
      "case collide returns None.");
  m.def(
      "reference_distance",
      [](const Eigen::Ref<const RowMatrixX3d>& a, const Eigen::Ref<const RowMatrixX3d>& b) {
        const ReferenceDistance r = reference_distance(to_points(a), to_points(b));
        return py::make_tuple(r.distance, Vec3(r.point_a), Vec3(r.point_b));
      },
      py::arg("points_a"), py::arg("points_b"),
      "Exact (CGAL) distance between the convex hulls of two #P by 3 point sets: (distance, "
      "closest point on A (3,), closest point on B (3,)). For tests and benchmarks.");
  m.def(
      "reference_intersection",
      [](const Eigen::Ref<const RowMatrixX3d>& a, const Eigen::Ref<const RowMatrixX3d>& b) {
        const ReferenceIntersection r = reference_intersection(to_points(a), to_points(b));
        RowMatrixX3d V(r.vertices.size(), 3), N(r.normals.size(), 3);
        for (size_t i = 0; i < r.vertices.size(); ++i) V.row(i) = r.vertices[i].transpose();
        for (size_t i = 0; i < r.normals.size(); ++i) N.row(i) = r.normals[i].transpose();
        py::dict d;
        d["solid"] = r.solid;
        d["vertices"] = V;
        d["volume"] = r.volume;
        d["normals"] = N;
        d["offsets"] = Eigen::VectorXd(Eigen::Map<const Eigen::VectorXd>(r.offsets.data(), Eigen::Index(r.offsets.size())));
        return d;
      },
      py::arg("points_a"), py::arg("points_b"),
      "Exact (CGAL) intersection of the convex hulls of two #P by 3 point sets: dict with solid "
      "(positive volume), vertices (#K,3 corners), volume, normals (#P,3) and offsets (#P) of its "
      "facets (n.x <= offset inside). For tests and benchmarks.");
}

}  // namespace grainbreak_bindings
