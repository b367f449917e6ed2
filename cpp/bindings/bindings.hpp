// One registration function per domain; module.cpp calls them all.
#pragma once
#include <pybind11/pybind11.h>

namespace grainbreak_bindings {
void bind_geometry(pybind11::module_& m);
void bind_solver(pybind11::module_& m);
void bind_world(pybind11::module_& m);
}  // namespace grainbreak_bindings
