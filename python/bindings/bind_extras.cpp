// Rooms bound after the foundation (scan, stitch, io, dds) add their binders here.

#include <pybind11/pybind11.h>

#include "python/bindings/bindings.hpp"

namespace stmarray::python {

void bind_stitch(pybind11::module_& m);  // bind_stitch.cpp: _core.stitch, _core.io
void bind_scan(pybind11::module_& m);    // bind_scan.cpp: _core.Si100Surface, _core.scan
#ifdef STMARRAY_HAVE_DDS
void bind_dds(pybind11::module_& m);  // bind_dds.cpp: _core.dds (node, orchestrator)
#endif

void bind_extras(pybind11::module_& m) {
  bind_stitch(m);
  bind_scan(m);
#ifdef STMARRAY_HAVE_DDS
  bind_dds(m);
#endif
}

}  // namespace stmarray::python
