// Node: executing one job on the engine thread (approach, switch-over, scan, parameters).
// Construction, the command and engine threads and shutdown are in node.cpp.
#include "core/dds/node.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "core/dds/node_detail.hpp"
#include "core/dds/tile_subset_scan.hpp"
#include "core/scan/scan_runner.hpp"

namespace stmarray::dds {

using detail::engaged;
using detail::num;

void Node::execute(const NodeJob& job, JobStatusMsg& status) {
  auto& eng = chip_->engine();
  const double fs = eng.sample_rate_hz();
  status.progress = 0.0;
  publish_status(status, JobState::running);
  switch (job.kind) {
    case JobKind::approach:
      run_approach(job, std::get<ApproachJob>(job.params), status);
      return;
    case JobKind::switch_over:
      run_switch_over(job, std::get<SwitchOverJob>(job.params), status);
      return;
    case JobKind::scan:
      run_scan(job, std::get<ScanJob>(job.params), status);
      return;
    case JobKind::set_parameters:
      run_set_parameters(job, std::get<SetParametersJob>(job.params), status);
      return;
    case JobKind::withdraw: {
      for (int k : job.tips) eng.withdraw(k);
      engine::RunControl ctl;
      ctl.decimation = std::max<std::int64_t>(1, std::llround(fs * kProcedureBlockSeconds));
      ctl.observer = telemetry_.get();
      eng.run_seconds(std::get<WithdrawJob>(job.params).retract_s, ctl);
      status.progress = 1.0;
      publish_status(status, JobState::done);
      return;
    }
    case JobKind::run: {
      const auto& p = std::get<RunJob>(job.params);
      std::int64_t samples = 0;
      if (p.until_sample >= 0) {
        if (p.until_sample < eng.sample()) {
          publish_status(status, JobState::failed,
                         "run: the engine is already at sample " + std::to_string(eng.sample()) +
                             ", past until_sample " + std::to_string(p.until_sample));
          return;
        }
        samples = p.until_sample - eng.sample();
      } else {
        samples = std::llround(p.duration_s * fs);
      }
      engine::RunControl ctl;
      ctl.decimation = std::max<std::int64_t>(1, std::llround(fs * kProcedureBlockSeconds));
      ctl.observer = telemetry_.get();
      ctl.cancel = &cancel_;
      ctl.progress = [&](double f) {
        status.progress = f;
        publish_status(status, JobState::progress);
      };
      const auto rr = eng.run(samples, ctl);
      engine_sample_.store(eng.sample());
      if (rr.cancelled) {
        publish_status(status, JobState::failed, cancel_reason());
      } else {
        status.progress = 1.0;
        publish_status(status, JobState::done);
      }
      return;
    }
    case JobKind::litho:
      break;
  }
  publish_status(status, JobState::failed,
                 std::string("job kind ") + to_string(job.kind) + " cannot run on this node");
}

void Node::run_approach(const NodeJob& job, const ApproachJob& p, JobStatusMsg& status) {
  auto& eng = chip_->engine();
  const double fs = eng.sample_rate_hz();
  const double bias = p.bias_V != 0.0 ? p.bias_V : config_.chip.bias_V;
  // Ranges were checked by parse_node_job; the engine fills in its own speed and coarse step,
  // and checks every tip before it starts any (a refusal leaves every tip as it was).
  std::vector<Eigen::Index> tips;
  std::vector<loop::ApproachParams> params;
  for (int k : job.tips) {
    loop::ApproachParams a;
    a.setpoint_A = p.setpoint_A;
    if (p.speed_nm_per_s > 0.0) a.speed_V_per_s = p.speed_nm_per_s / eng.z_gain_nm_per_V(k);
    a.detect_fraction = p.detect_fraction;
    a.coarse_step_nm = p.coarse_step_nm;
    a.max_coarse_steps = p.max_coarse_steps;
    tips.push_back(k);
    params.push_back(a);
  }
  try {
    eng.begin_approach(tips, p.setpoint_A, bias, params);
  } catch (const std::exception& e) {  // invalid_argument (settings) or logic_error (tip state)
    publish_status(status, JobState::failed,
                   "approach: " + std::string(e.what()) + " (tips numbered on this node: global tip = " +
                       std::to_string(limits_.first_tip) + " + node tip)");
    return;
  }

  status.items_total = static_cast<std::uint32_t>(job.tips.size());
  engine::RunControl ctl;
  ctl.decimation = std::max<std::int64_t>(1, std::llround(fs * kProcedureBlockSeconds));
  ctl.observer = telemetry_.get();
  ctl.cancel = &cancel_;
  ctl.until_idle = p.duration_s == 0.0;
  auto count_done = [&] {
    std::uint32_t n = 0;
    for (int k : job.tips) n += eng.loops().busy(k) ? 0 : 1;
    return n;
  };
  ctl.progress = [&](double) {
    status.items_done = count_done();
    status.progress = status.items_total ? double(status.items_done) / status.items_total : 1.0;
    publish_status(status, JobState::progress);
  };
  const double seconds = p.duration_s > 0.0 ? p.duration_s : p.timeout_s;
  const auto rr = eng.run(std::llround(seconds * fs), ctl);
  engine_sample_.store(eng.sample());
  status.items_done = count_done();
  if (rr.cancelled) {
    status.progress = status.items_total ? double(status.items_done) / status.items_total : 1.0;
    publish_status(status, JobState::failed, cancel_reason());
    return;
  }
  std::string bad;
  std::uint32_t failed = 0;
  for (int k : job.tips) {
    const auto m = eng.loops().mode(k);
    if (engaged(m)) continue;
    ++failed;
    bad += (bad.empty() ? "" : "; ") + std::string("tip ") + std::to_string(limits_.first_tip + k) +
           " " + loop::to_string(m) + "/" + loop::to_string(eng.loops().status(k));
  }
  status.tips_failed = failed;
  status.progress = 1.0;
  if (failed == 0) {
    publish_status(status, JobState::done);
  } else {
    publish_status(status, JobState::failed,
                   "approach: " + std::to_string(failed) + " of " +
                       std::to_string(job.tips.size()) + " tips did not engage after " +
                       num(static_cast<double>(rr.samples) / fs) + " s (" + bad + ")");
  }
}

void Node::run_switch_over(const NodeJob& job, const SwitchOverJob& p, JobStatusMsg& status) {
  auto& eng = chip_->engine();
  const double fs = eng.sample_rate_hz();
  std::vector<int> todo;
  for (int k : job.tips) {
    const auto m = eng.loops().mode(k);
    if (m == loop::ZMode::constant_didz) continue;
    if (m != loop::ZMode::constant_current) {
      publish_status(status, JobState::failed,
                     "switch_over: tip " + std::to_string(limits_.first_tip + k) + " is " +
                         loop::to_string(m) +
                         ": switch-over needs constant current (approach first)");
      return;
    }
    todo.push_back(k);
  }
  loop::SwitchOverParams sp;
  sp.settle_s = p.settle_s;
  sp.average_s = p.average_s;
  try {
    sp.validate();
  } catch (const std::invalid_argument& e) {
    publish_status(status, JobState::failed, e.what());
    return;
  }
  for (int k : todo) eng.begin_switch_over(k, sp);
  status.items_total = static_cast<std::uint32_t>(job.tips.size());
  engine::RunControl ctl;
  ctl.decimation = std::max<std::int64_t>(1, std::llround(fs * kProcedureBlockSeconds));
  ctl.observer = telemetry_.get();
  ctl.cancel = &cancel_;
  ctl.until_idle = true;
  ctl.progress = [&](double f) {
    status.progress = std::min(1.0, f * p.timeout_s / std::max(1e-9, p.settle_s + p.average_s));
    publish_status(status, JobState::progress);
  };
  const auto rr = eng.run(std::llround(p.timeout_s * fs), ctl);
  engine_sample_.store(eng.sample());
  if (rr.cancelled) {
    publish_status(status, JobState::failed, cancel_reason());
    return;
  }
  std::uint32_t failed = 0;
  std::string bad;
  for (int k : job.tips) {
    const auto m = eng.loops().mode(k);
    if (m == loop::ZMode::constant_didz) continue;
    ++failed;
    bad += (bad.empty() ? "" : "; ") + std::string("tip ") + std::to_string(limits_.first_tip + k) +
           " " + loop::to_string(m) + "/" + loop::to_string(eng.loops().status(k));
  }
  status.items_done = status.items_total - failed;
  status.tips_failed = failed;
  status.progress = 1.0;
  if (failed == 0) {
    publish_status(status, JobState::done);
  } else {
    publish_status(
        status, JobState::failed,
        "switch_over: " + std::to_string(failed) + " tips not in constant di/dz (" + bad + ")");
  }
}

void Node::run_scan(const NodeJob& job, const ScanJob& p, JobStatusMsg& status) {
  auto& eng = chip_->engine();
  // Lines are volatile: make sure a reader (the orchestrator) is matched before the first one.
  if (!endpoints_->line_writer.wait_for_subscriptions(1, 5.0)) {
    publish_status(status, JobState::failed, "scan: no ScanLine reader matched within 5 s");
    return;
  }
  const auto on_line = [&](const scan::ScanLineRecord& r) { publish_line(r, p.channels); };
  const bool full = p.tiles.empty() || static_cast<int>(p.tiles.size()) == p.spec.n_tiles();
  if (full) {
    scan::ScanRunOptions opt;
    opt.on_line = on_line;
    opt.on_status = [&](const scan::ScanStatus& s) {
      status.items_done = s.items_done;
      status.items_total = s.items_total;
      status.tips_failed = s.tips_failed;
      status.progress = s.progress;
      engine_sample_.store(eng.sample());
      switch (s.state) {
        case scan::JobState::progress:
          publish_status(status, JobState::progress);
          break;
        case scan::JobState::done:
          publish_status(status, JobState::done, s.reason);
          break;
        case scan::JobState::failed:
        case scan::JobState::rejected:
          publish_status(status, JobState::failed,
                         s.reason == "cancelled" ? cancel_reason() : "scan: " + s.reason);
          break;
        case scan::JobState::accepted:
        case scan::JobState::running:
          break;  // already said
      }
    };
    opt.cancel = &cancel_;
    opt.blocks_per_pixel = p.blocks_per_pixel;
    opt.truth = false;
    opt.truth_heights = false;
    opt.first_tip_id = limits_.first_tip;
    opt.observer = telemetry_.get();
    scan::ScanRunner runner(eng, chip_->geometry());
    try {
      runner.run(p.spec, opt);
    } catch (const std::invalid_argument&) {
      // Already reported through on_status (rejected -> failed with the reason).
    }
    return;
  }
  TileSubsetScanOptions opt;
  opt.on_line = on_line;
  opt.on_progress = [&](double f, std::uint32_t lines) {
    status.progress = f;
    status.items_done = lines;
    engine_sample_.store(eng.sample());
    publish_status(status, JobState::progress);
  };
  opt.cancel = &cancel_;
  opt.observer = telemetry_.get();
  opt.blocks_per_pixel = p.blocks_per_pixel;
  opt.first_tip_id = limits_.first_tip;
  const TileSubsetScanResult r = run_tile_subset(eng, chip_->geometry(), p.spec, p.tiles, opt);
  engine_sample_.store(eng.sample());
  status.items_done = r.lines;
  status.items_total = r.items_total;
  status.tips_failed = r.tips_failed;
  if (r.cancelled) {
    publish_status(status, JobState::failed, cancel_reason());
  } else if (r.tips_failed >= job.tips.size()) {
    publish_status(status, JobState::failed,
                   "scan: no target tip delivered a fully valid scan (" +
                       std::to_string(r.tips_failed) + " tips not tracking)");
  } else {
    status.progress = 1.0;
    publish_status(status, JobState::done,
                   r.tips_failed ? std::to_string(r.tips_failed) + " tips not tracking" : "");
  }
}

void Node::run_set_parameters(const NodeJob& job, const SetParametersJob& p, JobStatusMsg& status) {
  auto& eng = chip_->engine();
  const double fs = eng.sample_rate_hz();
  // Compute and check every tip's new settings first; apply only if all are valid.
  std::vector<loop::LoopGains> gains;
  std::vector<mux::LockInParams> lock_ins;
  for (int k : job.tips) {
    loop::LoopGains g = eng.loops().gains(k);
    mux::LockInParams li = eng.lock_ins().params(k);
    for (const auto& kv : p.values) {
      if (kv.key == "cc_ki_V_per_s") g.cc_ki_V_per_s = kv.value;
      if (kv.key == "didz_ki_V_per_s") g.didz_ki_V_per_s = kv.value;
      if (kv.key == "omega_c_rad_s") g.omega_c_rad_s = kv.value;
      if (kv.key == "modulation_frequency_hz") li.frequency_hz = kv.value;
    }
    try {
      g.validate();
      li.validate(fs);
    } catch (const std::invalid_argument& e) {
      publish_status(status, JobState::failed,
                     "set_parameters: tip " + std::to_string(limits_.first_tip + k) + ": " +
                         e.what() + " (nothing changed)");
      return;
    }
    gains.push_back(g);
    lock_ins.push_back(li);
  }
  // Apply; a change a setter still refuses (a bias out of range, a retune under an engaged loop)
  // puts back what was applied, so the job changes all or nothing.
  struct Before {
    int k;
    double bias_V, cc_sp_A, didz_sp_A, f_hz, mod_V;
    loop::LoopGains gains;
  };
  std::vector<Before> before;
  // What the job touches: only that is put back (set_gains re-presets the PI integrator, so
  // putting back gains nobody changed had moved every checked tip by pm).
  bool touches_modulation = false, touches_bias = false, touches_setpoints = false, touches_gains = false;
  for (const auto& kv : p.values) {
    touches_modulation |= kv.key == "modulation_frequency_hz" || kv.key == "modulation_V" || kv.key == "modulation_nm";
    touches_bias |= kv.key == "bias_V";
    touches_setpoints |= kv.key == "cc_setpoint_A" || kv.key == "didz_setpoint_A";
    touches_gains |= kv.key == "cc_ki_V_per_s" || kv.key == "didz_ki_V_per_s" || kv.key == "omega_c_rad_s";
  }
  // In constant di/dz a new amplitude rescales the set-point: put that back too.
  touches_setpoints |= touches_modulation;
  // Puts back what was applied, newest first.
  const auto put_back = [&] {
    const auto restore = [](auto&& set) {
      try {
        set();
      } catch (const std::exception&) {  // a value that was in place is valid; never expected
      }
    };
    for (auto b = before.rbegin(); b != before.rend(); ++b) {
      // The modulation first: in constant di/dz a new amplitude rescales the set-point, which
      // is then put back as it was.
      if (touches_modulation) restore([&] { eng.set_modulation(b->k, b->f_hz, b->mod_V); });
      if (touches_bias) restore([&] { eng.bank().set_bias_V(b->k, b->bias_V); });
      if (touches_setpoints) {
        restore([&] { eng.loops().set_cc_setpoint_A(b->k, b->cc_sp_A); });
        restore([&] { eng.loops().set_didz_setpoint_A(b->k, b->didz_sp_A); });
      }
      if (touches_gains) restore([&] { eng.set_gains(b->k, b->gains); });
    }
  };
  try {
    for (std::size_t i = 0; i < job.tips.size(); ++i) {
      const int k = job.tips[i];
      before.push_back({k, eng.bank().bias_V(k), eng.loops().cc_setpoint_A(k),
                        eng.loops().didz_setpoint_A(k), eng.modulation_frequency_hz(k),
                        eng.modulation_amplitude_V(k), eng.loops().gains(k)});
      bool gains_changed = false;
      for (const auto& kv : p.values) {
        if (kv.key == "bias_V") eng.set_bias_V(k, kv.value);
        if (kv.key == "cc_setpoint_A") eng.set_cc_setpoint_A(k, kv.value);
        if (kv.key == "didz_setpoint_A") eng.set_didz_setpoint_A(k, kv.value);
        if (kv.key == "cc_ki_V_per_s" || kv.key == "didz_ki_V_per_s" || kv.key == "omega_c_rad_s")
          gains_changed = true;
        if (kv.key == "modulation_frequency_hz") eng.set_modulation(k, kv.value);
        if (kv.key == "modulation_V") eng.set_modulation(k, eng.modulation_frequency_hz(k), kv.value);
      }
      for (const auto& kv : p.values)  // at the tip, at the tone the loop above left
        if (kv.key == "modulation_nm") eng.set_modulation_nm(k, kv.value);
      if (gains_changed) eng.set_gains(k, gains[i]);
    }
  } catch (const std::exception& e) {
    put_back();
    // The engine names the tip by its index on this node: said once, as the global tip id.
    const int k = before.back().k;
    std::string why = e.what();
    const std::string local = "tip " + std::to_string(k) + ": ";
    if (why.rfind(local, 0) == 0) why.erase(0, local.size());
    publish_status(status, JobState::failed,
                   "set_parameters: tip " + std::to_string(limits_.first_tip + k) + ": " + why +
                       " (nothing changed)");
    return;
  }
  if (p.check_only) put_back();
  status.progress = 1.0;
  status.items_done = status.items_total = static_cast<std::uint32_t>(job.tips.size());
  publish_status(status, JobState::done, p.check_only ? "checked (nothing changed)" : "");
}

// --- stop --------------------------------------------------------------------------------------

}  // namespace stmarray::dds
