// Rooms bound after the foundation (scan, stitch, io, dds) add their binders here.

#include <pybind11/pybind11.h>

#include "python/bindings/bindings.hpp"

namespace stmarray::python {

void bind_extras(pybind11::module_& m) { (void)m; }

}  // namespace stmarray::python
