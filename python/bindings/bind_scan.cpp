// Bindings for sim/si100_surface (the Si(100)-2x1:H surface) and core/scan (chip geometry, scan
// jobs, the scan runner and its records and results).
//
// Layout mirrors the C++ tree: _core.Si100Surface / _core.Si100SurfaceParams beside the other
// surfaces, _core.scan.{ChipGeometry, ScanJobSpec, ScanRunner, ScanResult, ...}. ScanRunner.run
// releases the GIL; on_line / on_status / progress callables are called with the GIL held from
// the engine's thread, and Ctrl-C cancels the job at the next block and raises
// KeyboardInterrupt. Images are returned as NumPy float32 arrays (rows = scan lines).

#include <Python.h>
#include <pybind11/eigen.h>
#include <pybind11/functional.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <atomic>
#include <chrono>
#include <memory>
#include <string>

#include "core/scan/chip_geometry.hpp"
#include "core/scan/scan_job.hpp"
#include "core/scan/scan_runner.hpp"
#include "python/bindings/bindings.hpp"
#include "sim/si100_surface.hpp"

namespace py = pybind11;

namespace stmarray::python {

void bind_scan(py::module_& m);

namespace {

py::array_t<float> floats(const std::vector<float>& v) {
  return py::array_t<float>(static_cast<py::ssize_t>(v.size()), v.data());
}

void bind_si100(py::module_& m) {
  using S = sim::Si100Surface;
  using P = S::Params;
  py::enum_<S::Steps>(m, "Si100Steps")
      .value("none", S::Steps::kNone)
      .value("single_straight", S::Steps::kSingleStraight)
      .value("vicinal", S::Steps::kVicinal);
  py::class_<P>(m, "Si100SurfaceParams")
      .def(py::init<>())
      .def_readwrite("seed", &P::seed)
      .def_readwrite("dimer_spacing_nm", &P::dimer_spacing_nm)
      .def_readwrite("row_spacing_nm", &P::row_spacing_nm)
      .def_readwrite("h_pair_separation_nm", &P::h_pair_separation_nm)
      .def_readwrite("row_corrugation_nm", &P::row_corrugation_nm)
      .def_readwrite("dimer_corrugation_nm", &P::dimer_corrugation_nm)
      .def_readwrite("steps", &P::steps)
      .def_readwrite("step_height_nm", &P::step_height_nm)
      .def_readwrite("single_step_x_nm", &P::single_step_x_nm)
      .def_readwrite("terrace_width_nm", &P::terrace_width_nm)
      .def_readwrite("staircase_direction_rad", &P::staircase_direction_rad)
      .def_readwrite("sb_meander_nm", &P::sb_meander_nm)
      .def_readwrite("sa_meander_nm", &P::sa_meander_nm)
      .def_readwrite("meander_wavelength_nm", &P::meander_wavelength_nm)
      .def_readwrite("step_edge_width_nm", &P::step_edge_width_nm)
      .def_readwrite("level_mean_plane", &P::level_mean_plane)
      .def_readwrite("barrier_eV", &P::barrier_eV)
      .def_readwrite("conductance_S", &P::conductance_S)
      .def_readwrite("barrier_rel_rms", &P::barrier_rel_rms)
      .def_readwrite("conductance_rel_rms", &P::conductance_rel_rms)
      .def_readwrite("phi_sigma_correlation", &P::phi_sigma_correlation)
      .def_readwrite("electronic_dimer_share", &P::electronic_dimer_share)
      .def_readwrite("long_wave_fraction", &P::long_wave_fraction)
      .def_readwrite("long_wave_min_nm", &P::long_wave_min_nm)
      .def_readwrite("long_wave_max_nm", &P::long_wave_max_nm)
      .def_readwrite("natural_db_fraction", &P::natural_db_fraction)
      .def_readwrite("db_height_nm", &P::db_height_nm)
      .def_readwrite("db_radius_nm", &P::db_radius_nm)
      .def_readwrite("db_barrier_ratio", &P::db_barrier_ratio)
      .def_readwrite("db_conductance_ratio", &P::db_conductance_ratio)
      .def_readwrite("defect_density_per_nm2", &P::defect_density_per_nm2)
      .def_readwrite("vacancy_share", &P::vacancy_share)
      .def_readwrite("vacancy_depth_nm", &P::vacancy_depth_nm)
      .def_readwrite("vacancy_radius_nm", &P::vacancy_radius_nm)
      .def_readwrite("vacancy_conductance_ratio", &P::vacancy_conductance_ratio)
      .def_readwrite("adsorbate_height_nm", &P::adsorbate_height_nm)
      .def_readwrite("adsorbate_radius_nm", &P::adsorbate_radius_nm);
  // dynamic_attr: the Python factory records its size hint (size_nm) on the object.
  py::class_<S, sim::Surface, std::shared_ptr<S>>(m, "Si100Surface", py::dynamic_attr())
      .def(py::init<const P&>(), py::arg("params"))
      .def_property_readonly("params", &S::params)
      .def("terrace_at", &S::terrace_at, py::arg("x_nm"), py::arg("y_nm"))
      .def_property_readonly("depassivated_count", &S::depassivated_count)
      .def("clear_lithography", &S::clear_lithography)
      .def("__repr__", [](const S& s) {
        const P& p = s.params();
        const char* steps = p.steps == S::Steps::kNone             ? "none"
                            : p.steps == S::Steps::kSingleStraight ? "single_straight"
                                                                   : "vicinal";
        return "Si100Surface(seed=" + std::to_string(p.seed) + ", steps=" + steps +
               ", db_fraction=" + std::to_string(p.natural_db_fraction) + ")";
      });
}

void bind_geometry(py::module_& s) {
  using LE = tips::LateralError;
  py::class_<scan::CreepError>(s, "CreepError")
      .def(py::init<>())
      .def_readwrite("fraction", &scan::CreepError::fraction)
      .def_readwrite("tau_s", &scan::CreepError::tau_s);
  py::class_<scan::TipCalibration>(s, "TipCalibration")
      .def(py::init<>())
      .def_readwrite("lateral", &scan::TipCalibration::lateral)
      .def_readwrite("creep", &scan::TipCalibration::creep)
      .def("__repr__", [](const scan::TipCalibration& c) {
        const LE& l = c.lateral;
        char buf[320];
        std::snprintf(buf, sizeof buf,
                      "TipCalibration(scale=%.5f, rotation_rad=%.6f, offset_nm=(%.3f, %.3f), "
                      "drift_nm_per_s=(%.4f, %.4f), creep_fraction=%.4f, creep_tau_s=%.3f)",
                      l.scale, l.rotation_rad, l.offset_x_nm, l.offset_y_nm, l.drift_x_nm_per_s,
                      l.drift_y_nm_per_s, c.creep.fraction, c.creep.tau_s);
        return std::string(buf);
      });
  using CE = scan::CalibrationErrorSpread;
  py::class_<CE>(s, "CalibrationErrorSpread")
      .def(py::init<>())
      .def_static("none", &CE::none)
      .def_readwrite("scale_max", &CE::scale_max)
      .def_readwrite("rotation_max_rad", &CE::rotation_max_rad)
      .def_readwrite("offset_max_nm", &CE::offset_max_nm)
      .def_readwrite("drift_max_nm_per_s", &CE::drift_max_nm_per_s)
      .def_readwrite("creep_fraction_max", &CE::creep_fraction_max)
      .def_readwrite("creep_tau_s", &CE::creep_tau_s)
      .def("validate", &CE::validate);
  using GP = scan::ChipGeometryParams;
  py::class_<GP>(s, "ChipGeometryParams")
      .def(py::init<>())
      .def_readwrite("rows", &GP::rows)
      .def_readwrite("cols", &GP::cols)
      .def_readwrite("pitch_nm", &GP::pitch_nm)
      .def_readwrite("field_nm", &GP::field_nm)
      .def_readwrite("chip_origin_nm", &GP::chip_origin_nm)
      .def_readwrite("seed", &GP::seed)
      .def_readwrite("errors", &GP::errors)
      .def("validate", &GP::validate);
  using G = scan::ChipGeometry;
  py::class_<G, std::shared_ptr<G>>(s, "ChipGeometry")
      .def(py::init<const GP&>(), py::arg("params"))
      .def(py::init<const GP&, std::vector<scan::TipCalibration>>(), py::arg("params"),
           py::arg("calibration"))
      .def_property_readonly("params", &G::params)
      .def_property_readonly("n_tips", &G::n_tips)
      .def_property_readonly("rows", &G::rows)
      .def_property_readonly("cols", &G::cols)
      .def_property_readonly("pitch_nm", &G::pitch_nm)
      .def_property_readonly("field_nm", &G::field_nm)
      .def("row_of", &G::row_of, py::arg("tip"))
      .def("col_of", &G::col_of, py::arg("tip"))
      .def("tip_position_nm", &G::tip_position_nm, py::arg("tip"))
      .def("calibration", &G::calibration, py::arg("tip"))
      .def("true_position_nm", &G::true_position_nm, py::arg("tip"), py::arg("command_nm"),
           py::arg("t_s"))
      .def("apply_to", &G::apply_to, py::arg("config"),
           "Configure a SimulatedTipBankConfig in place: origins, grid, lateral errors.")
      .def("__repr__", [](const G& g) {
        return "ChipGeometry(" + std::to_string(g.rows()) + "x" + std::to_string(g.cols()) +
               " tips, pitch_nm=" + std::to_string(g.pitch_nm()) +
               ", field_nm=" + std::to_string(g.field_nm()) + ")";
      });
}

void bind_job(py::module_& s) {
  using J = scan::ScanJobSpec;
  py::class_<J>(s, "ScanJobSpec")
      .def(py::init<>())
      .def_readwrite("job_id", &J::job_id)
      .def_readwrite("tile_nm", &J::tile_nm)
      .def_readwrite("pixels", &J::pixels)
      .def_readwrite("lines", &J::lines)
      .def_readwrite("speed_nm_per_s", &J::speed_nm_per_s)
      .def_readwrite("overlap", &J::overlap)
      .def_readwrite("tiles_x", &J::tiles_x)
      .def_readwrite("tiles_y", &J::tiles_y)
      .def_readwrite("line_settle_s", &J::line_settle_s)
      .def_readwrite("tile_move_speed_nm_per_s", &J::tile_move_speed_nm_per_s)
      .def_readwrite("tile_settle_s", &J::tile_settle_s)
      .def_readwrite("check_tracking", &J::check_tracking)
      .def_readwrite("feature_ln_slope_per_nm", &J::feature_ln_slope_per_nm)
      .def_readwrite("tips", &J::tips)
      .def_property_readonly("lines_per_tile", &J::lines_per_tile)
      .def_property_readonly("pixel_nm", &J::pixel_nm)
      .def_property_readonly("n_tiles", &J::n_tiles)
      .def_property_readonly("span_nm", &J::span_nm)
      .def_property_readonly("seamless_pitch_nm", &J::seamless_pitch_nm)
      .def("tile_origin_nm", &J::tile_origin_nm, py::arg("tile"))
      .def("validate", py::overload_cast<>(&J::validate, py::const_))
      .def("validate", py::overload_cast<double, double>(&J::validate, py::const_),
           py::arg("field_nm"), py::arg("sample_rate_hz"));

  py::enum_<scan::Direction>(s, "Direction")
      .value("forward", scan::Direction::forward)
      .value("backward", scan::Direction::backward);
  py::enum_<scan::JobState>(s, "JobState")
      .value("accepted", scan::JobState::accepted)
      .value("rejected", scan::JobState::rejected)
      .value("running", scan::JobState::running)
      .value("progress", scan::JobState::progress)
      .value("done", scan::JobState::done)
      .value("failed", scan::JobState::failed);

  using St = scan::ScanStatus;
  py::class_<St>(s, "ScanStatus")
      .def_readonly("job_id", &St::job_id)
      .def_readonly("state", &St::state)
      .def_readonly("progress", &St::progress)
      .def_readonly("reason", &St::reason)
      .def_readonly("engine_time_s", &St::engine_time_s)
      .def_readonly("items_done", &St::items_done)
      .def_readonly("items_total", &St::items_total)
      .def_readonly("tips_failed", &St::tips_failed)
      .def("__repr__", [](const St& x) {
        return std::string("ScanStatus(") + scan::to_string(x.state) +
               ", progress=" + std::to_string(x.progress) + ", lines " +
               std::to_string(x.items_done) + "/" + std::to_string(x.items_total) +
               (x.reason.empty() ? "" : ", " + x.reason) + ")";
      });

  using L = scan::ScanLineRecord;
  py::class_<L>(s, "ScanLineRecord")
      .def_readonly("job_id", &L::job_id)
      .def_readonly("tip_id", &L::tip_id)
      .def_readonly("tip", &L::tip)
      .def_readonly("tile", &L::tile)
      .def_readonly("line", &L::line)
      .def_readonly("direction", &L::direction)
      .def_readonly("pixels", &L::pixels)
      .def_readonly("x_start_nm", &L::x_start_nm)
      .def_readonly("y_start_nm", &L::y_start_nm)
      .def_readonly("start_time_s", &L::start_time_s)
      .def_readonly("valid", &L::valid)
      .def_property_readonly("topography_nm", [](const L& l) { return floats(l.topography_nm); })
      .def_property_readonly("current_A", [](const L& l) { return floats(l.current_A); })
      .def_property_readonly("didz_raw_A", [](const L& l) { return floats(l.didz_raw_A); })
      .def_property_readonly("didz_A_per_m", [](const L& l) { return floats(l.didz_A_per_m); })
      .def_property_readonly("barrier_eV", [](const L& l) { return floats(l.barrier_eV); })
      .def("__repr__", [](const L& l) {
        return "ScanLineRecord(tip " + std::to_string(l.tip) + ", tile " + std::to_string(l.tile) +
               ", line " + std::to_string(l.line) +
               (l.direction == scan::Direction::forward ? ", forward" : ", backward") +
               (l.valid ? "" : ", INVALID") + ")";
      });
}

void bind_result(py::module_& s) {
  using C = scan::ScanChannels;
  py::class_<C>(s, "ScanChannels")
      .def_readonly("topography_nm", &C::topography_nm)
      .def_readonly("current_A", &C::current_A)
      .def_readonly("didz_raw_A", &C::didz_raw_A)
      .def_readonly("didz_A_per_m", &C::didz_A_per_m)
      .def_readonly("barrier_eV", &C::barrier_eV)
      .def_readonly("line_valid", &C::line_valid);
  using Tr = scan::ScanTruth;
  py::class_<Tr>(s, "ScanTruth")
      .def_readonly("x_nm", &Tr::x_nm)
      .def_readonly("y_nm", &Tr::y_nm)
      .def_readonly("height_nm", &Tr::height_nm)
      .def_readonly("sampled_gap_nm", &Tr::sampled_gap_nm)
      .def_readonly("sampled_height_nm", &Tr::sampled_height_nm);
  using T = scan::ScanTile;
  py::class_<T>(s, "ScanTile")
      .def_readonly("tip", &T::tip)
      .def_readonly("tip_id", &T::tip_id)
      .def_readonly("tile", &T::tile)
      .def_readonly("tile_x", &T::tile_x)
      .def_readonly("tile_y", &T::tile_y)
      .def_readonly("pixels", &T::pixels)
      .def_readonly("lines", &T::lines)
      .def_readonly("pixel_nm", &T::pixel_nm)
      .def_readonly("nominal_origin_nm", &T::nominal_origin_nm)
      .def_readonly("start_time_s", &T::start_time_s)
      .def_readonly("forward", &T::forward)
      .def_readonly("backward", &T::backward)
      .def_readonly("has_truth", &T::has_truth)
      .def_readonly("true_origin_nm", &T::true_origin_nm)
      .def_readonly("truth_forward", &T::truth_forward)
      .def_readonly("truth_backward", &T::truth_backward)
      .def("valid", &T::valid);
  using R = scan::ScanResult;
  py::class_<R>(s, "ScanResult")
      .def_readonly("job_id", &R::job_id)
      .def_readonly("spec", &R::spec)
      .def_readonly("samples_per_pixel", &R::samples_per_pixel)
      .def_readonly("effective_speed_nm_per_s", &R::effective_speed_nm_per_s)
      .def_readonly("start_time_s", &R::start_time_s)
      .def_readonly("end_time_s", &R::end_time_s)
      .def_readonly("tips", &R::tips)
      .def_readonly("tiles", &R::tiles)
      .def_readonly("calibration", &R::calibration)
      .def_readonly("status", &R::status)
      .def_readonly("cancelled", &R::cancelled)
      .def_readonly("tracking_limit_nm_per_s", &R::tracking_limit_nm_per_s)
      .def_readonly("tracking_note", &R::tracking_note);
}

// Checks for Ctrl-C every ~50 ms of wall time between engine blocks: the scan's own callbacks
// (lines, ~20 progress reports) can be seconds apart.
class SignalPoll final : public engine::Observer {
 public:
  explicit SignalPoll(std::function<void()> poll) : poll_(std::move(poll)) {}
  void on_block(const engine::ArrayEngine&, std::int64_t) override {
    const auto now = std::chrono::steady_clock::now();
    if (now < next_) return;
    next_ = now + std::chrono::milliseconds(50);
    poll_();
  }

 private:
  std::function<void()> poll_;
  std::chrono::steady_clock::time_point next_ = std::chrono::steady_clock::now();
};

scan::ScanResult run_scan(scan::ScanRunner& runner, const scan::ScanJobSpec& spec,
                          py::object on_line, py::object on_status, py::object progress,
                          int blocks_per_pixel, bool truth, bool truth_heights, bool sampled_truth,
                          bool accept_hold) {
  std::atomic<bool> cancel{false};
  bool interrupted = false;
  py::object pending;  // a Python exception raised by a callback, re-raised after the run
  scan::ScanRunOptions opt;
  opt.cancel = &cancel;
  opt.blocks_per_pixel = blocks_per_pixel;
  opt.truth = truth;
  opt.truth_heights = truth_heights;
  opt.sampled_truth = sampled_truth;
  opt.accept_hold = accept_hold;
  auto guard = [&](auto&& call) {
    py::gil_scoped_acquire acquire;
    if (cancel) return;
    if (PyErr_CheckSignals() != 0) {
      PyErr_Clear();
      interrupted = true;
      cancel = true;
      return;
    }
    try {
      call();
    } catch (py::error_already_set& e) {
      if (e.matches(PyExc_KeyboardInterrupt)) interrupted = true;
      pending = py::reinterpret_borrow<py::object>(e.value());
      cancel = true;
    }
  };
  if (!on_line.is_none())
    opt.on_line = [&](const scan::ScanLineRecord& r) { guard([&] { on_line(r); }); };
  opt.on_status = [&](const scan::ScanStatus& st) {
    // Terminal and rejected states are reported even after a cancel.
    py::gil_scoped_acquire acquire;
    try {
      if (!on_status.is_none()) on_status(st);
      if (!progress.is_none() && st.state == scan::JobState::progress) progress(st.progress);
    } catch (py::error_already_set& e) {
      if (!pending) pending = py::reinterpret_borrow<py::object>(e.value());
      cancel = true;
    }
    if (PyErr_CheckSignals() != 0) {
      PyErr_Clear();
      interrupted = true;
      cancel = true;
    }
  };
  SignalPoll poll([&] {
    py::gil_scoped_acquire acquire;
    if (!cancel && PyErr_CheckSignals() != 0) {
      PyErr_Clear();
      interrupted = true;
      cancel = true;
    }
  });
  opt.observer = &poll;
  scan::ScanResult result;
  {
    py::gil_scoped_release release;
    result = runner.run(spec, opt);
  }
  if (interrupted) {
    PyErr_SetNone(PyExc_KeyboardInterrupt);
    throw py::error_already_set();
  }
  if (pending) {
    PyErr_SetObject(reinterpret_cast<PyObject*>(Py_TYPE(pending.ptr())), pending.ptr());
    throw py::error_already_set();
  }
  return result;
}

}  // namespace

void bind_scan(py::module_& m) {
  bind_si100(m);
  py::module_ s = m.def_submodule("scan", "core/scan: chip geometry, scan jobs and their results");
  bind_geometry(s);
  bind_job(s);
  bind_result(s);
  py::class_<scan::ScanRunner, std::shared_ptr<scan::ScanRunner>>(s, "ScanRunner")
      .def(py::init<engine::ArrayEngine&, const scan::ChipGeometry&>(), py::arg("engine"),
           py::arg("geometry"), py::keep_alive<1, 2>(), py::keep_alive<1, 3>())
      .def("run", &run_scan, py::arg("spec"), py::arg("on_line") = py::none(),
           py::arg("on_status") = py::none(), py::arg("progress") = py::none(),
           py::arg("blocks_per_pixel") = 1, py::arg("truth") = true,
           py::arg("truth_heights") = true, py::arg("sampled_truth") = false,
           py::arg("accept_hold") = false,
           "Run a scan job on the engine (GIL released). Callbacks: on_line(ScanLineRecord), "
           "on_status(ScanStatus), progress(fraction). Returns a ScanResult.");
}

}  // namespace stmarray::python
