// grainbreak._core: the compiled core, re-exported by the grainbreak package.
#include "bindings.hpp"

#include "grainbreak/types.hpp"

namespace py = pybind11;

PYBIND11_MODULE(_core, m) {
  m.doc() = "grainbreak's C++ core (private: use the grainbreak package)";
  // Bad input raises ValueError, numerical failures raise FloatingPointError.
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const grainbreak::InputError& e) {
      PyErr_SetString(PyExc_ValueError, e.what());
    } catch (const grainbreak::NumericalError& e) {
      PyErr_SetString(PyExc_FloatingPointError, e.what());
    }
  });
  grainbreak_bindings::bind_geometry(m);
  grainbreak_bindings::bind_solver(m);
  grainbreak_bindings::bind_world(m);
}
