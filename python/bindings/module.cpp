// stmarray._core: thin pybind11 bindings mirroring the C++ names. The Python package
// (python/stmarray) adds keyword arguments with units, NumPy records, progress and plots.

#include <pybind11/pybind11.h>

#include "python/bindings/bindings.hpp"

namespace py = pybind11;

PYBIND11_MODULE(_core, m) {
  m.doc() = "stmarray C++ core: multiplexer DSP, simulated tip banks, the array engine";
  stmarray::python::bind_errors(m);
  stmarray::python::bind_multiplexer(m);
  stmarray::python::bind_sim(m);
  stmarray::python::bind_planner(m);
  stmarray::python::bind_engine(m);
  stmarray::python::bind_extras(m);
}
