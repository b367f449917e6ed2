// Bindings of convex shapes and the narrow phase (filled in by the geometry work).
#include "bindings.hpp"

namespace grainbreak_bindings {
void bind_geometry(pybind11::module_&) {}
}  // namespace grainbreak_bindings
