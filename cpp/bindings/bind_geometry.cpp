// Bindings of convex hulls, mass properties and convex shapes.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include "bindings.hpp"
#include "grainbreak/convex_shape.hpp"

namespace py = pybind11;
using namespace grainbreak;

namespace grainbreak_bindings {

using RowMatrixX3d = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;
using RowMatrixX3i = Eigen::Matrix<int, Eigen::Dynamic, 3, Eigen::RowMajor>;

std::vector<Vec3> to_points(const Eigen::Ref<const RowMatrixX3d>& V) {
  std::vector<Vec3> pts(V.rows());
  for (Eigen::Index i = 0; i < V.rows(); ++i) pts[i] = V.row(i).transpose();
  return pts;
}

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
      "Convex hull of #P by 3 points: (#V by 3 vertices, #T by 3 triangles, CCW from outside). "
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
}

}  // namespace grainbreak_bindings
