// Bindings for tips/ (simulated bank) and core/engine + core/loop (the array engine).

#include <pybind11/complex.h>
#include <pybind11/eigen.h>
#include <pybind11/functional.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <Python.h>

#include <unistd.h>

#include <atomic>
#include <cstdio>
#include <memory>
#include <optional>

#include "core/engine/array_engine.hpp"
#include "core/engine/trace_recorder.hpp"
#include "core/engine/version.hpp"
#include "core/scan/line_scan_trajectory.hpp"
#include "python/bindings/bindings.hpp"
#include "tips/simulated_tip_bank.hpp"

namespace py = pybind11;

namespace stmarray::python {

namespace {

// Runs the engine without the GIL; progress is reported to a Python callable (with the GIL),
// and Ctrl-C is honoured: the run stops at the next block and KeyboardInterrupt is raised.
py::dict run_engine(engine::ArrayEngine& eng, std::int64_t samples, std::int64_t decimation,
                    py::object progress, bool truth, bool until_idle, py::object line_scan) {
  if (decimation < 1) throw std::invalid_argument("decimation must be >= 1, got " + std::to_string(decimation));
  if (samples < 0) throw std::invalid_argument("samples must be >= 0");
  if (!progress.is_none() && !PyCallable_Check(progress.ptr()))
    throw py::type_error("progress must be None or a callable taking the fraction done, got " +
                         std::string(py::str(py::repr(progress))));
  const std::int64_t blocks = samples / decimation;
  {
    // The record is reserved up front: say so plainly when it cannot fit.
    const double per_cell = 7 * sizeof(double) + 2 + (truth ? 2 * sizeof(double) : 0);
    const double need = static_cast<double>(blocks) * static_cast<double>(eng.n_tips()) * per_cell;
    const long pages = sysconf(_SC_PHYS_PAGES), page = sysconf(_SC_PAGE_SIZE);
    const double have = pages > 0 && page > 0 ? static_cast<double>(pages) * static_cast<double>(page) : 0.0;
    if (have > 0 && need > 0.8 * have) {
      char m[256];
      std::snprintf(m, sizeof m,
                    "recording %lld blocks of %lld tips needs %.3g GB, more than this machine's "
                    "%.3g GB: record less often (a larger decimation) or run in pieces",
                    static_cast<long long>(blocks), static_cast<long long>(eng.n_tips()), need / 1e9,
                    have / 1e9);
      throw std::invalid_argument(m);
    }
  }
  engine::TraceRecorder rec(eng.n_tips(), blocks, truth);
  std::atomic<bool> cancel{false};
  bool interrupted = false;
  engine::RunControl ctl;
  ctl.decimation = decimation;
  ctl.observer = &rec;
  ctl.cancel = &cancel;
  ctl.until_idle = until_idle;
  std::unique_ptr<scan::LineScanTrajectory> traj;
  if (!line_scan.is_none()) {
    // (length_nm, speed_nm_per_s[, x0_nm, y0_nm])
    auto t = line_scan.cast<std::vector<double>>();
    if (t.size() != 2 && t.size() != 4)
      throw std::invalid_argument("line_scan must be (length_nm, speed_nm_per_s[, x0_nm, y0_nm])");
    traj = std::make_unique<scan::LineScanTrajectory>(eng.sample_rate_hz(), eng.sample(), t[0], t[1],
                                                      t.size() == 4 ? t[2] : 0.0, t.size() == 4 ? t[3] : 0.0);
    ctl.trajectory = traj.get();
  }
  // Signals are polled at the progress calls: about every 2^20 tip-samples (~30 ms here), at
  // most every 1000 samples (a time block), so Ctrl-C stops a long run soon.
  ctl.progress_every = std::max<std::int64_t>(1000, (std::int64_t{1} << 20) / std::max<Eigen::Index>(1, eng.n_tips()));
  py::object pending;  // an exception raised by the progress callback, re-raised after the run
  ctl.progress = [&](double fraction) {
    py::gil_scoped_acquire acquire;
    if (PyErr_CheckSignals() != 0) {
      // A signal handler raised: Ctrl-C's KeyboardInterrupt, or whatever a handler of the
      // caller's raises (a timeout, SystemExit with its code), which is re-raised as it was.
      py::error_already_set e;
      if (e.matches(PyExc_KeyboardInterrupt)) interrupted = true;
      pending = py::reinterpret_borrow<py::object>(e.value());
      cancel = true;
      return;
    }
    if (progress.is_none() || cancel) return;
    // Nothing may leave this callback as an exception: the run is in C++ without the GIL.
    try {
      progress(fraction);
    } catch (py::error_already_set& e) {
      if (e.matches(PyExc_KeyboardInterrupt)) interrupted = true;
      pending = py::reinterpret_borrow<py::object>(e.value());
      cancel = true;
    }
  };
  engine::RunResult result;
  {
    py::gil_scoped_release release;
    result = eng.run(samples, ctl);
  }
  if (interrupted) {
    PyErr_SetNone(PyExc_KeyboardInterrupt);
    throw py::error_already_set();
  }
  if (pending) {
    PyErr_SetObject(reinterpret_cast<PyObject*>(Py_TYPE(pending.ptr())), pending.ptr());
    throw py::error_already_set();
  }
  const auto n = static_cast<py::ssize_t>(eng.n_tips());
  const auto b = static_cast<py::ssize_t>(rec.n_blocks());
  py::dict out;
  out["samples"] = result.samples;
  out["cancelled"] = result.cancelled;
  out["idle"] = result.idle;
  out["time_s"] = to_numpy(std::move(rec.time_s), {b});
  out["topography_nm"] = to_numpy(std::move(rec.topography_nm), {b, n});
  out["current_A"] = to_numpy(std::move(rec.current_A), {b, n});
  out["didz_raw_A"] = to_numpy(std::move(rec.didz_raw_A), {b, n});
  out["didz_A_per_m"] = to_numpy(std::move(rec.didz_A_per_m), {b, n});
  out["barrier_eV"] = to_numpy(std::move(rec.barrier_eV), {b, n});
  out["u_V"] = to_numpy(std::move(rec.u_V), {b, n});
  out["error"] = to_numpy(std::move(rec.error), {b, n});
  out["mode"] = to_numpy(std::move(rec.mode), {b, n});
  out["status"] = to_numpy(std::move(rec.status), {b, n});
  if (rec.has_truth()) {
    out["gap_nm"] = to_numpy(std::move(rec.gap_nm), {b, n});
    out["height_nm"] = to_numpy(std::move(rec.height_nm), {b, n});
  }
  return out;
}

// The ZLoopBank and LockInBank accessors are unchecked (noexcept, per-sample code); every
// binding that passes a tip index straight to them checks it here first.
Eigen::Index tip_index(const engine::ArrayEngine& e, Eigen::Index k) {
  if (k < 0 || k >= e.n_tips())
    throw py::index_error("tip " + std::to_string(k) + " is out of range: this engine has " +
                          std::to_string(e.n_tips()) + " tips (0.." +
                          std::to_string(e.n_tips() - 1) + ")");
  return k;
}

// A tip index for a setter that goes straight to the loops: checked, and refused while a run
// steps the engine in another thread (the engine's own setters check that themselves).
Eigen::Index idle_tip(const engine::ArrayEngine& e, Eigen::Index k, const char* what) {
  tip_index(e, k);
  if (e.busy_elsewhere())
    throw std::logic_error(std::string(what) + ": a run is stepping this engine in another thread; call "
                           "it from the run's progress callback, or after the run returns");
  return k;
}

}  // namespace

void bind_engine(py::module_& m) {
  m.def("version", &stmarray::version);
  m.attr("PAPER_MODULATION_NM") = engine::kPaperModulation_nm;
  py::class_<engine::RejectionFloors>(m, "RejectionFloors",
                                      "Bounds (dB) from what no frequency plan can place: DAC and ADC "
                                      "quantization, own tone returned by coupled channel mates")
      .def_readonly("dac_db", &engine::RejectionFloors::dac_db)
      .def_readonly("adc_db", &engine::RejectionFloors::adc_db)
      .def_readonly("coupling_db", &engine::RejectionFloors::coupling_db)
      .def_property_readonly("min_db", &engine::RejectionFloors::min_db)
      .def("__repr__", [](const engine::RejectionFloors& f) {
        return "RejectionFloors(dac_db=" + std::to_string(f.dac_db) + ", adc_db=" + std::to_string(f.adc_db) +
               ", coupling_db=" + std::to_string(f.coupling_db) + ")";
      });

  py::class_<mux::ChannelTopology>(m, "ChannelTopology")
      .def_static("dedicated", &mux::ChannelTopology::dedicated, py::arg("n_tips"))
      .def_static("shared", &mux::ChannelTopology::shared, py::arg("n_tips"), py::arg("tips_per_channel"))
      .def_static("from_assignment", &mux::ChannelTopology::from_assignment, py::arg("channel_of_tip"))
      .def_property_readonly("n_tips", &mux::ChannelTopology::n_tips)
      .def_property_readonly("n_channels", &mux::ChannelTopology::n_channels)
      .def_property_readonly("channel_of_tip", &mux::ChannelTopology::channel_of_tip)
      .def("tips_on",
           [](const mux::ChannelTopology& t, Eigen::Index c) {
             if (c < 0 || c >= t.n_channels())
               throw py::index_error("channel " + std::to_string(c) + " is out of range: this topology has " +
                                     std::to_string(t.n_channels()) + " channels");
             return t.tips_on(c);
           },
           py::arg("channel"))
      .def("__repr__", &mux::ChannelTopology::describe);

  using XT = tips::CrosstalkParams;
  py::class_<XT>(m, "CrosstalkParams")
      .def(py::init<>())
      .def_readwrite("mechanical_coupling", &XT::mechanical_coupling)
      .def_readwrite("self_capacitance_F", &XT::self_capacitance_F)
      .def_readwrite("neighbour_capacitance_F", &XT::neighbour_capacitance_F);

  using LE = tips::LateralError;
  py::class_<LE>(m, "LateralError")
      .def(py::init<>())
      .def_readwrite("scale", &LE::scale)
      .def_readwrite("rotation_rad", &LE::rotation_rad)
      .def_readwrite("offset_x_nm", &LE::offset_x_nm)
      .def_readwrite("offset_y_nm", &LE::offset_y_nm)
      .def_readwrite("drift_x_nm_per_s", &LE::drift_x_nm_per_s)
      .def_readwrite("drift_y_nm_per_s", &LE::drift_y_nm_per_s);

  m.def("default_preamp_gain_V_per_A", &tips::default_preamp_gain_V_per_A, py::arg("tips_on_channel"),
        "1 V/nA up to 8 tips on a channel; above, 4 V / (k x 1 nA).");
  using BC = tips::SimulatedTipBankConfig;
  py::class_<BC>(m, "SimulatedTipBankConfig")
      .def(py::init<>())
      .def_readwrite("n_tips", &BC::n_tips)
      .def_readwrite("topology", &BC::topology)
      .def_readwrite("sample_rate_hz", &BC::sample_rate_hz)
      .def_readwrite("seed", &BC::seed)
      .def_readwrite("first_tip_id", &BC::first_tip_id)
      .def_readwrite("actuator", &BC::actuator)
      .def_readwrite("hv_amplifier", &BC::hv_amplifier)
      .def_readwrite("preamp", &BC::preamp)
      .def_readwrite("dac", &BC::dac)
      .def_readwrite("adc", &BC::adc)
      .def_readwrite("bias_V", &BC::bias_V)
      .def_readwrite("initial_gap_nm", &BC::initial_gap_nm)
      .def_readwrite("shot_noise", &BC::shot_noise)
      .def_readwrite("preamp_noise", &BC::preamp_noise)
      .def_readwrite("thermal_noise", &BC::thermal_noise)
      .def_readwrite("quantization", &BC::quantization)
      .def_readwrite("dac_dither", &BC::dac_dither)
      .def_readwrite("surface_cache", &BC::surface_cache)
      .def_readwrite("crosstalk", &BC::crosstalk)
      .def_readwrite("origin_nm", &BC::origin_nm)
      .def_readwrite("grid_cols", &BC::grid_cols)
      .def_readwrite("pitch_nm", &BC::pitch_nm)
      .def_readwrite("lateral_error", &BC::lateral_error)
      .def("validate", &BC::validate);

  py::class_<tips::TipBank, std::shared_ptr<tips::TipBank>>(m, "TipBank")
      .def_property_readonly("n_tips", &tips::TipBank::n_tips)
      .def_property_readonly("n_channels", &tips::TipBank::n_channels)
      .def_property_readonly("sample_rate_hz", &tips::TipBank::sample_rate_hz)
      .def_property_readonly("topology", &tips::TipBank::topology)
      .def("set_bias_V", &tips::TipBank::set_bias_V, py::arg("tip"), py::arg("bias_V"))
      .def("bias_V", &tips::TipBank::bias_V, py::arg("tip"))
      .def("z_response_nm_per_V", &tips::TipBank::z_response_nm_per_V, py::arg("tip"), py::arg("frequency_hz"))
      .def("current_response_V_per_A", &tips::TipBank::current_response_V_per_A, py::arg("channel"),
           py::arg("frequency_hz"))
      .def("__repr__", &tips::TipBank::describe);

  py::class_<tips::SimulatedTipBank, tips::TipBank, std::shared_ptr<tips::SimulatedTipBank>>(m, "SimulatedTipBank")
      .def(py::init<const BC&, std::shared_ptr<const sim::Surface>>(), py::arg("config"), py::arg("surface"))
      .def_property_readonly("config", &tips::SimulatedTipBank::config)
      .def_property_readonly("gap_nm", &tips::SimulatedTipBank::gap_nm)
      .def_property_readonly("current_A", &tips::SimulatedTipBank::current_A)
      .def_property_readonly("height_nm", &tips::SimulatedTipBank::height_nm)
      .def_property_readonly("barrier_eV", &tips::SimulatedTipBank::barrier_eV)
      .def_property_readonly("conductance_S", &tips::SimulatedTipBank::conductance_S)
      .def_property_readonly("extension_nm", &tips::SimulatedTipBank::extension_nm)
      .def_property_readonly("base_nm", &tips::SimulatedTipBank::base_nm)
      .def_property_readonly("true_x_nm", &tips::SimulatedTipBank::true_x_nm)
      .def_property_readonly("true_y_nm", &tips::SimulatedTipBank::true_y_nm)
      .def("min_gap_nm", &tips::SimulatedTipBank::min_gap_nm, py::arg("tip"))
      .def("contact_samples", &tips::SimulatedTipBank::contact_samples, py::arg("tip"))
      .def("set_surface", &tips::SimulatedTipBank::set_surface, py::arg("surface"))
      .def("origin_nm", &tips::SimulatedTipBank::origin_nm, py::arg("tip"));

  py::enum_<loop::ZMode>(m, "ZMode")
      .value("withdrawn", loop::ZMode::withdrawn)
      .value("approaching", loop::ZMode::approaching)
      .value("constant_current", loop::ZMode::constant_current)
      .value("switching_over", loop::ZMode::switching_over)
      .value("constant_didz", loop::ZMode::constant_didz)
      .value("hold", loop::ZMode::hold);
  py::enum_<loop::TipStatus>(m, "TipStatus")
      .value("idle", loop::TipStatus::idle)
      .value("tracking", loop::TipStatus::tracking)
      .value("saturated", loop::TipStatus::saturated)
      .value("tip_crash", loop::TipStatus::tip_crash)
      .value("pull_in", loop::TipStatus::pull_in)
      .value("fault", loop::TipStatus::fault)
      .value("channel_blinded", loop::TipStatus::channel_blinded)
      .value("approaching", loop::TipStatus::approaching);
  py::enum_<loop::LoopEvent>(m, "LoopEvent")
      .value("none", loop::LoopEvent::none)
      .value("tunnelling_detected", loop::LoopEvent::tunnelling_detected)
      .value("coarse_step", loop::LoopEvent::coarse_step)
      .value("approach_failed", loop::LoopEvent::approach_failed)
      .value("switch_over_done", loop::LoopEvent::switch_over_done)
      .value("crash_withdrawn", loop::LoopEvent::crash_withdrawn)
      .value("blinded_withdrawn", loop::LoopEvent::blinded_withdrawn)
      .value("engage_window_exceeded", loop::LoopEvent::engage_window_exceeded)
      .value("engage_window_undershot", loop::LoopEvent::engage_window_undershot)
      .value("bias_withdrawn", loop::LoopEvent::bias_withdrawn)
      .value("approach_failed_too_close", loop::LoopEvent::approach_failed_too_close)
      .value("pull_in_withdrawn", loop::LoopEvent::pull_in_withdrawn)
      .value("withdrawn", loop::LoopEvent::withdrawn);
  py::enum_<loop::Detection>(m, "Detection")
      .value("current", loop::Detection::current)
      .value("tone", loop::Detection::tone);

  py::class_<loop::LoopGains>(m, "LoopGains")
      .def(py::init<>())
      .def_readwrite("cc_ki_V_per_s", &loop::LoopGains::cc_ki_V_per_s)
      .def_readwrite("didz_ki_V_per_s", &loop::LoopGains::didz_ki_V_per_s)
      .def_readwrite("omega_c_rad_s", &loop::LoopGains::omega_c_rad_s)
      .def("__repr__", [](const loop::LoopGains& g) {
        return "LoopGains(cc_ki_V_per_s=" + std::to_string(g.cc_ki_V_per_s) + ", didz_ki_V_per_s=" +
               std::to_string(g.didz_ki_V_per_s) + ", omega_c_rad_s=" + std::to_string(g.omega_c_rad_s) + ")";
      });
  py::class_<loop::ApproachParams>(m, "ApproachParams")
      .def(py::init<>())
      .def_readwrite("speed_V_per_s", &loop::ApproachParams::speed_V_per_s)
      .def_readwrite("detect_fraction", &loop::ApproachParams::detect_fraction)
      .def_readwrite("coarse_step_nm", &loop::ApproachParams::coarse_step_nm)
      .def_readwrite("back_step_nm", &loop::ApproachParams::back_step_nm)
      .def_readwrite("back_holdoff_s", &loop::ApproachParams::back_holdoff_s)
      .def_readwrite("max_coarse_steps", &loop::ApproachParams::max_coarse_steps)
      .def_readwrite("retract_wait_s", &loop::ApproachParams::retract_wait_s)
      .def_readwrite("detect_holdoff_s", &loop::ApproachParams::detect_holdoff_s)
      .def_readwrite("coarse_step_s", &loop::ApproachParams::coarse_step_s)
      .def_readwrite("null_feedthrough", &loop::ApproachParams::null_feedthrough)
      .def_readwrite("null_settle_s", &loop::ApproachParams::null_settle_s)
      .def_readwrite("null_window_s", &loop::ApproachParams::null_window_s);
  py::class_<loop::SwitchOverParams>(m, "SwitchOverParams")
      .def(py::init<>())
      .def_readwrite("settle_s", &loop::SwitchOverParams::settle_s)
      .def_readwrite("average_s", &loop::SwitchOverParams::average_s);
  py::class_<loop::SafetyParams>(m, "SafetyParams")
      .def(py::init<>())
      .def_readwrite("crash_ln_margin", &loop::SafetyParams::crash_ln_margin)
      .def_readwrite("crash_samples", &loop::SafetyParams::crash_samples);

  using EC = engine::EngineConfig;
  py::class_<EC>(m, "EngineConfig")
      .def(py::init<>())
      .def_readwrite("lock_in", &EC::lock_in)
      .def_readwrite("modulation_amplitude_V", &EC::modulation_amplitude_V)
      .def_readwrite("modulation_amplitude_nm", &EC::modulation_amplitude_nm)
      .def_readwrite("modulation_ramp_s", &EC::modulation_ramp_s)
      .def_readwrite("nominal_barrier_eV", &EC::nominal_barrier_eV)
      .def_readwrite("cc_crossover_hz", &EC::cc_crossover_hz)
      .def_readwrite("didz_crossover_hz", &EC::didz_crossover_hz)
      .def_readwrite("threads", &EC::threads)
      .def_readwrite("min_tips_per_thread", &EC::min_tips_per_thread)
      .def_readwrite("min_tips_per_thread_sample_by_sample",
                     &EC::min_tips_per_thread_sample_by_sample)
      .def_readwrite("chunk_tips", &EC::chunk_tips)
      .def_readwrite("max_block_samples", &EC::max_block_samples)
      .def_property(
          "notch_bandwidth_hz", [](const EC& c) { return c.notch.bandwidth_hz; },
          [](EC& c, double v) { c.notch.bandwidth_hz = v; })
      .def_property(
          "notch_depth_db", [](const EC& c) { return c.notch.depth_db; },
          [](EC& c, double v) { c.notch.depth_db = v; })
      .def_property(
          "notch_harmonics", [](const EC& c) { return c.notch.harmonics; },
          [](EC& c, int v) { c.notch.harmonics = v; });

  using E = engine::ArrayEngine;
  py::class_<E, std::shared_ptr<E>>(m, "ArrayEngine")
      .def(py::init<std::shared_ptr<tips::TipBank>, const EC&>(), py::arg("bank"), py::arg("config") = EC{})
      .def_property_readonly("n_tips", &E::n_tips)
      .def_property_readonly("sample_rate_hz", &E::sample_rate_hz)
      .def_property_readonly("time_s", &E::time_s)
      .def_property_readonly("sample", &E::sample)
      .def_property_readonly("threads", &E::threads)
      .def("effective_threads", &E::effective_threads, py::arg("sample_by_sample") = false,
           py::arg("decimation") = engine::RunControl{}.decimation)
      .def("set_threads", &E::set_threads, py::arg("threads"))
      .def("set_modulation", &E::set_modulation, py::arg("tip"), py::arg("frequency_hz"),
           py::arg("amplitude_V") = py::none(),
           "The tip's tone and its amplitude on the z command (V, in [0, 0.1]); amplitude_V=None (the "
           "default) keeps the present amplitude in volts. Everything is checked before anything changes.")
      .def("modulation_frequency_hz", &E::modulation_frequency_hz, py::arg("tip"))
      .def("modulation_amplitude_V", &E::modulation_amplitude_V, py::arg("tip"))
      .def("set_modulation_nm", &E::set_modulation_nm, py::arg("tip"), py::arg("amplitude_nm"))
      .def("set_lock_in", &E::set_lock_in, py::arg("tip"), py::arg("params"))
      .def("lock_in_params", [](const E& e, Eigen::Index k) { return e.lock_ins().params(tip_index(e, k)); }, py::arg("tip"))
      .def("set_gains", &E::set_gains, py::arg("tip"), py::arg("gains"),
           "Refused when the loop's phase margin falls below 20 deg or its gain margin below 1.5x "
           "(loop_margins).")
      .def(
          "loop_margins",
          [](const E& e, Eigen::Index k, double ki, double omega_c, bool didz) {
            const auto m = e.loop_margins(tip_index(e, k), ki, omega_c, didz);
            py::dict d;
            d["phase_margin_deg"] = m.phase_margin_deg;
            d["gain_margin"] = m.gain_margin;
            d["crossover_hz"] = m.crossover_hz;
            return d;
          },
          py::arg("tip"), py::arg("ki_V_per_s"), py::arg("omega_c_rad_s"), py::arg("didz"),
          "Phase margin (deg) at the first crossover, gain margin (x) and crossover (Hz) of a tip's "
          "di/dz (didz=True) or constant-current loop with these gains, from the model's responses.")
      .def("apply_frequency_plan", &E::apply_frequency_plan, py::arg("plan"))
      .def("frequency_plan_request", &E::frequency_plan_request,
           py::arg("disjoint_neighbour_channels") = false)
      .def("drive_leaks_across_channels", &E::drive_leaks_across_channels,
           "Whether a tip's drive reaches a neighbour's current node on another channel "
           "(neighbour capacitance): plans then want disjoint_neighbour_channels.")
      .def("gains", [](const E& e, Eigen::Index k) { return e.loops().gains(tip_index(e, k)); }, py::arg("tip"))
      .def("designed_gains", &E::designed_gains, py::arg("tip"))
      .def("tone_tilt_db", &E::tone_tilt_db)
      .def("rejection_floors", &E::rejection_floors)
      .def("begin_approach",
           py::overload_cast<Eigen::Index, double, double, const loop::ApproachParams&>(&E::begin_approach),
           py::arg("tip"), py::arg("setpoint_A"), py::arg("bias_V"), py::arg("params") = loop::ApproachParams{})
      .def("begin_approach",
           py::overload_cast<const std::vector<Eigen::Index>&, double, double,
                             const std::vector<loop::ApproachParams>&>(&E::begin_approach),
           py::arg("tips"), py::arg("setpoint_A"), py::arg("bias_V"), py::arg("params"),
           "All or nothing: every tip and bias is checked before any tip changes.")
      .def("begin_switch_over", &E::begin_switch_over, py::arg("tip"),
           py::arg("params") = loop::SwitchOverParams{})
      .def("engage_constant_current", &E::engage_constant_current, py::arg("tip"), py::arg("setpoint_A"))
      .def("withdraw", &E::withdraw, py::arg("tip"))
      // modulation_on None keeps the modulation as it is (a held di/dz tip's lock-in keeps reading).
      .def("hold",
           [](E& e, Eigen::Index k, std::optional<bool> modulation_on) {
             if (modulation_on) e.hold(k, *modulation_on);
             else e.hold(k);
           },
           py::arg("tip"), py::arg("modulation_on") = py::none())
      .def("engage_didz", &E::engage_didz, py::arg("tip"), py::arg("setpoint_A"))
      .def("predicted_didz_raw_A", &E::predicted_didz_raw_A, py::arg("tip"), py::arg("setpoint_A"))
      .def("tip_modulation_nm", &E::tip_modulation_nm, py::arg("tip"))
      .def("feedthrough_null_A", &E::feedthrough_null_A, py::arg("tip"),
           "The lock-in background subtracted from the tip's reading (A, raw amplitude, at its drive "
           "now), measured by its tone-detecting approach at full retraction; 0 until measured.")
      .def("requested_modulation_nm", &E::requested_modulation_nm, py::arg("tip"))
      .def("channel_is_shared", &E::channel_is_shared, py::arg("tip"))
      .def("set_lateral_nm", &E::set_lateral_nm, py::arg("tip"), py::arg("x_nm"), py::arg("y_nm"))
      .def("z_gain_nm_per_V", [](const E& e, Eigen::Index k) { return e.z_gain_nm_per_V(tip_index(e, k)); },
           py::arg("tip"))
      .def("mode", [](const E& e, Eigen::Index k) { return e.loops().mode(tip_index(e, k)); }, py::arg("tip"))
      .def("status", [](const E& e, Eigen::Index k) { return e.loops().status(tip_index(e, k)); }, py::arg("tip"))
      .def("last_event", [](const E& e, Eigen::Index k) { return e.loops().last_event(tip_index(e, k)); }, py::arg("tip"))
      .def("event_time_s",
           [](const E& e, Eigen::Index k) { return static_cast<double>(e.loops().event_sample(tip_index(e, k))) / e.sample_rate_hz(); },
           py::arg("tip"))
      .def("coarse_steps_taken", [](const E& e, Eigen::Index k) { return e.loops().coarse_steps_taken(tip_index(e, k)); },
           py::arg("tip"))
      .def("cc_setpoint_A", [](const E& e, Eigen::Index k) { return e.loops().cc_setpoint_A(tip_index(e, k)); }, py::arg("tip"))
      .def("didz_setpoint_A", [](const E& e, Eigen::Index k) { return e.loops().didz_setpoint_A(tip_index(e, k)); },
           py::arg("tip"))
      .def("set_cc_setpoint_A", [](E& e, Eigen::Index k, double v) { e.set_cc_setpoint_A(tip_index(e, k), v); },
           py::arg("tip"), py::arg("setpoint_A"))
      .def("set_didz_setpoint_A", [](E& e, Eigen::Index k, double v) { e.set_didz_setpoint_A(tip_index(e, k), v); },
           py::arg("tip"), py::arg("setpoint_A"))
      .def("set_bias_V", [](E& e, Eigen::Index k, double v) { e.set_bias_V(tip_index(e, k), v); }, py::arg("tip"),
           py::arg("bias_V"),
           "The tip's sample bias, refused below 1 mV while its loop reads the current (the bank's own "
           "set_bias_V is not checked: a loop found reading an unbiased junction is withdrawn as a fault)")
      .def("held_current_A", [](const E& e, Eigen::Index k) { return e.held_current_A(tip_index(e, k)); },
           py::arg("tip"))
      .def("set_safety", [](E& e, Eigen::Index k, const loop::SafetyParams& p) { e.loops().set_safety(idle_tip(e, k, "set_safety"), p); },
           py::arg("tip"), py::arg("params"))
      .def("safety", [](const E& e, Eigen::Index k) { return e.loops().safety(tip_index(e, k)); }, py::arg("tip"))
      .def("busy", [](const E& e, Eigen::Index k) { return e.loops().busy(tip_index(e, k)); }, py::arg("tip"))
      .def("u_V", [](const E& e) { return e.loops().u_V(); })
      .def("running", &E::running,
           "A run is in progress (in any thread): setters from other threads than the run's are refused.")
      .def_property_readonly("bank", [](E& e) { return &e.bank(); }, py::return_value_policy::reference_internal)
      .def("run", &run_engine, py::arg("samples"), py::arg("decimation") = 100,
           py::arg("progress") = py::none(), py::arg("truth") = true, py::arg("until_idle") = false,
           py::arg("line_scan") = py::none(),
           "Advance the engine by `samples`; returns a dict of NumPy arrays shaped (blocks, n_tips) "
           "of the means of the samples // decimation whole blocks. A trailing partial block is "
           "stepped but not recorded (Array.run refuses such a duration instead).");
}

}  // namespace stmarray::python
