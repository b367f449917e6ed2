// One registration function per domain; module.cpp calls them all.
#pragma once
#include <pybind11/pybind11.h>

#include <vector>

#include "grainbreak/types.hpp"

namespace grainbreak_bindings {

// #N by 3 numpy arrays as seen from C++.
using RowMatrixX3d = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;

inline std::vector<grainbreak::Vec3> to_points(const Eigen::Ref<const RowMatrixX3d>& V) {
  std::vector<grainbreak::Vec3> pts(V.rows());
  for (Eigen::Index i = 0; i < V.rows(); ++i) pts[i] = V.row(i).transpose();
  return pts;
}

void bind_geometry(pybind11::module_& m);
void bind_solver(pybind11::module_& m);
void bind_world(pybind11::module_& m);
}  // namespace grainbreak_bindings
