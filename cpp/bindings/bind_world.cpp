// Bindings of the World (filled in by the engine work).
#include "bindings.hpp"

namespace grainbreak_bindings {
void bind_world(pybind11::module_&) {}
}  // namespace grainbreak_bindings
