#pragma once
// One binder per C++ room; each lives in its own bind_<room>.cpp.

#include <pybind11/pybind11.h>

#include <string>
#include <vector>

#include <pybind11/numpy.h>

#include "multiplexer/biquad.hpp"

namespace stmarray::python {

// Lock-in LPF kinds by their Python names, "butterworth" and "rc_cascade" (bind_multiplexer.cpp).
mux::LowpassKind parse_lowpass_kind(const std::string& kind);
std::string lowpass_kind_name(mux::LowpassKind kind);

void bind_errors(pybind11::module_& m);
void bind_multiplexer(pybind11::module_& m);
void bind_sim(pybind11::module_& m);
void bind_engine(pybind11::module_& m);
void bind_planner(pybind11::module_& m);
// Rooms that land later (scan, stitch, io, dds) register here; defined in bind_extras.cpp.
void bind_extras(pybind11::module_& m);

// Moves a vector into a NumPy array without copying (the array owns the storage).
template <typename T>
pybind11::array_t<T> to_numpy(std::vector<T>&& v, std::vector<pybind11::ssize_t> shape) {
  auto* heap = new std::vector<T>(std::move(v));
  pybind11::capsule owner(heap, [](void* p) { delete static_cast<std::vector<T>*>(p); });
  return pybind11::array_t<T>(shape, heap->data(), owner);
}

}  // namespace stmarray::python
