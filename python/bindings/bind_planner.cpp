// Bindings for multiplexer/frequency_planner: plans, requests and the InfeasiblePlan error.

#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "multiplexer/frequency_planner.hpp"
#include "multiplexer/interference_model.hpp"
#include "python/bindings/bindings.hpp"

namespace py = pybind11;

namespace stmarray::python {

void bind_planner(py::module_& m) {
  using R = mux::FrequencyPlanRequest;
  py::class_<R>(m, "FrequencyPlanRequest")
      .def(py::init<>())
      .def_readwrite("tips_per_channel", &R::tips_per_channel)
      .def_readwrite("band_lo_hz", &R::band_lo_hz)
      .def_readwrite("band_hi_hz", &R::band_hi_hz)
      .def_readwrite("lpf_order", &R::lpf_order)
      .def_readwrite("lpf_cutoff_hz", &R::lpf_cutoff_hz)
      .def_property(
          "lpf_kind", [](const R& r) { return lowpass_kind_name(r.lpf_kind); },
          [](R& r, const std::string& k) { r.lpf_kind = parse_lowpass_kind(k); })
      .def_readwrite("harmonics", &R::harmonics)
      .def_readwrite("sample_rate_hz", &R::sample_rate_hz)
      .def_readwrite("actuator_resonance_hz", &R::actuator_resonance_hz)
      .def_readwrite("resonance_guard_hz", &R::resonance_guard_hz)
      .def_readwrite("resonance_guard_2f", &R::resonance_guard_2f)
      .def_readwrite("intermod_order", &R::intermod_order)
      .def_readwrite("min_rejection_db", &R::min_rejection_db)
      .def_readwrite("periodic_comb", &R::periodic_comb)
      .def_readwrite("comb_base_hz", &R::comb_base_hz)
      .def_readwrite("modulation_depth", &R::modulation_depth)
      .def_readwrite("intermod_level", &R::intermod_level)
      .def_readwrite("tones_for_tips", &R::tones_for_tips)
      .def_readwrite("tones_reason", &R::tones_reason)
      .def("validate", &R::validate);

  using P = mux::FrequencyPlan;
  py::class_<P>(m, "FrequencyPlan")
      .def_readonly("frequencies_hz", &P::frequencies_hz)
      .def_readonly("guaranteed_rejection_db", &P::guaranteed_rejection_db)
      .def_readonly("aggregate_rejection_db", &P::aggregate_rejection_db)
      .def_readonly("removal_rejection_db", &P::removal_rejection_db)
      .def_readonly("unmodelled_harmonic_db", &P::unmodelled_harmonic_db)
      .def_readonly("required_rejection_db", &P::required_rejection_db)
      .def_readonly("min_offset_hz", &P::min_offset_hz)
      .def_readonly("worst_interferer", &P::worst_interferer)
      .def_readonly("lpf_order", &P::lpf_order)
      .def_readonly("lpf_cutoff_hz", &P::lpf_cutoff_hz)
      .def_readonly("loop_bandwidth_limit_hz", &P::loop_bandwidth_limit_hz)
      .def_readonly("max_lpf_cutoff_hz", &P::max_lpf_cutoff_hz)
      .def_readonly("max_loop_bandwidth_hz", &P::max_loop_bandwidth_hz)
      .def_readonly("comb_base_hz", &P::comb_base_hz)
      .def_readonly("sample_rate_hz", &P::sample_rate_hz)
      .def("max_scan_speed_nm_per_s", &P::max_scan_speed_nm_per_s, py::arg("feature_period_nm"))
      .def("describe", &P::describe)
      .def("__repr__", &P::describe);

  // InfeasiblePlan -> stmarray.InfeasiblePlanError (a ValueError) carrying the counts (tones per
  // channel; largest_feasible_tips_per_channel in tips, where they differ).
  static py::exception<mux::InfeasiblePlan> infeasible(m, "InfeasiblePlanError", PyExc_ValueError);
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const mux::InfeasiblePlan& e) {
      py::object err = py::handle(infeasible.ptr())(e.what());
      err.attr("requested_count") = e.requested_count();
      err.attr("largest_feasible_count") = e.largest_feasible_count();
      // Only where tones are not tips (FrequencyPlanRequest::tones_for_tips).
      if (const std::optional<int> tips = e.largest_feasible_tips_per_channel())
        err.attr("largest_feasible_tips_per_channel") = *tips;
      err.attr("best_rejection_db") = e.best_rejection_db();
      // {FrequencyPlanRequest field: value}, each accepted by the planner when applied alone;
      // whole-number fields as int, periodic_comb as bool.
      py::dict changes;
      for (const mux::PlanChange& c : e.suggested_changes()) {
        if (c.field == "periodic_comb" || c.field == "resonance_guard_2f")
          changes[py::str(c.field)] = py::bool_(c.value != 0.0);
        else if (c.field == "lpf_order" || c.field == "harmonics" || c.field == "intermod_order" ||
                 c.field == "tips_per_channel")
          changes[py::str(c.field)] = py::int_(static_cast<long>(c.value));
        else
          changes[py::str(c.field)] = py::float_(c.value);
      }
      err.attr("suggested_changes") = changes;
      PyErr_SetObject(infeasible.ptr(), err.ptr());
    }
  });

  m.def("plan_frequencies", &mux::plan_frequencies, py::arg("request"),
        py::call_guard<py::gil_scoped_release>());
  m.def("harmonic_level_db", &mux::harmonic_level_db, py::arg("harmonic"), py::arg("depth"),
        "20 log10(I_1(x) / I_h(x)): the junction's h-th harmonic below the di/dz signal at depth x = 2 kappa a.");
  m.def("guaranteed_rejection_db", &mux::guaranteed_rejection_db, py::arg("frequencies_hz"),
        py::arg("request"));
}

}  // namespace stmarray::python
