#pragma once
// The in-process reference for node / orchestrator tests: one engine over the whole array (or
// any tip range), driven exactly as a node drives its chip: approach until no tip is busy,
// switch-over until no tip is busy (both in blocks of kProcedureBlockSeconds), then a scan by
// scan::ScanRunner. Nodes synchronised by the orchestrator after each procedure end at the same
// engine samples, so their lines must equal these bit for bit.

#include <cmath>
#include <cstdint>

#include "core/dds/node.hpp"
#include "core/dds/simulated_chip.hpp"
#include "core/scan/scan_runner.hpp"

namespace stmarray::dds::test {

struct ReferenceSteps {
  double setpoint_A = 0.5e-9;
  double approach_timeout_s = 60.0;
  double settle_s = 0.4;
  double average_s = 0.2;
  double switch_timeout_s = 10.0;
};

struct ReferenceRun {
  scan::ScanResult scan;
  std::int64_t approach_end_sample = 0;
  std::int64_t switch_end_sample = 0;
};

inline ReferenceRun run_reference(const SimulatedChipSpec& spec, int first, int count,
                                  const ReferenceSteps& steps, const scan::ScanJobSpec& job) {
  SimulatedChip chip(spec, first, count);
  auto& eng = chip.engine();
  const double fs = eng.sample_rate_hz();
  engine::RunControl ctl;
  ctl.decimation = std::llround(fs * kProcedureBlockSeconds);
  ctl.until_idle = true;
  for (Eigen::Index k = 0; k < eng.n_tips(); ++k) {
    loop::ApproachParams a;
    a.setpoint_A = steps.setpoint_A;
    eng.begin_approach(k, steps.setpoint_A, spec.bias_V, a);
  }
  eng.run(std::llround(steps.approach_timeout_s * fs), ctl);
  ReferenceRun out;
  out.approach_end_sample = eng.sample();
  loop::SwitchOverParams sp;
  sp.settle_s = steps.settle_s;
  sp.average_s = steps.average_s;
  for (Eigen::Index k = 0; k < eng.n_tips(); ++k) eng.begin_switch_over(k, sp);
  eng.run(std::llround(steps.switch_timeout_s * fs), ctl);
  out.switch_end_sample = eng.sample();
  scan::ScanRunOptions opt;
  opt.truth = false;
  opt.truth_heights = false;
  scan::ScanRunner runner(eng, chip.geometry());
  out.scan = runner.run(job, opt);
  return out;
}

}  // namespace stmarray::dds::test
