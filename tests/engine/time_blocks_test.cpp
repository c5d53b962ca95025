// Time blocks: chunks of whole channels stepped through many samples before the next chunk must
// give exactly the bits of stepping every tip one sample at a time, whatever the chunk size,
// block length, thread count, channel sizes, trajectory, progress reporting and events.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>
#include <set>
#include <tuple>
#include <atomic>
#include <vector>

#include "core/engine/array_engine.hpp"
#include "core/engine/trace_recorder.hpp"
#include "sim/surface.hpp"
#include "tips/simulated_tip_bank.hpp"

using namespace stmarray;

namespace {

// Uneven channels: sizes 1, 2, 3, 4, 1, 2, 3, 4, ... (contiguous tips).
mux::ChannelTopology uneven(Eigen::Index n_tips) {
  std::vector<int> channel_of;
  int c = 0, size = 1, used = 0;
  for (Eigen::Index k = 0; k < n_tips; ++k) {
    channel_of.push_back(c);
    if (++used == size) {
      ++c;
      used = 0;
      size = size % 4 + 1;
    }
  }
  return mux::ChannelTopology::from_assignment(channel_of);
}

// A slow raster-like sweep, a function of the sample and the tip only.
class Sweep final : public engine::LateralTrajectory {
 public:
  void positions(std::int64_t sample, Eigen::Index begin, Eigen::Index end, Eigen::ArrayXd& x_nm,
                 Eigen::ArrayXd& y_nm) noexcept override {
    const double t = static_cast<double>(sample) * 1e-5;
    for (Eigen::Index k = begin; k < end; ++k) {
      x_nm[k] = 0.05 * static_cast<double>(k) + 2.0 * t;
      y_nm[k] = 0.3 * std::sin(40.0 * t + static_cast<double>(k));
    }
  }
};

struct Outcome {
  engine::TraceRecorder rec;
  std::vector<std::int64_t> event_sample;
  std::vector<int> mode, status;
  std::vector<double> progress;
  std::int64_t samples = 0;
};

// Scenario 0: piezotubes, approach, soft withdraw and hold. Scenario 1: MEMS actuators with
// lateral calibration errors and drift, approach and switch-over until idle, a run cancelled
// from its progress callback, then long enough for every oscillator to re-seed (2^16 samples).
Outcome run_case(bool sample_by_sample, int threads, int chunk_tips, int max_block,
                 int scenario = 0) {
  tips::SimulatedTipBankConfig cfg;
  cfg.n_tips = 40;
  cfg.seed = 77;
  cfg.topology = uneven(cfg.n_tips);
  cfg.initial_gap_nm = 4.0;
  cfg.crosstalk.self_capacitance_F = 2e-15;  // a tip's own drive: allowed in time blocks
  if (scenario == 1) {
    cfg.actuator = sim::ZActuatorParams::mems();
    for (Eigen::Index k = 0; k < cfg.n_tips; ++k) {
      tips::LateralError e;
      e.scale = 1e-3 * static_cast<double>(k % 3);
      e.rotation_rad = 0.01;
      e.offset_x_nm = 0.1 * static_cast<double>(k);
      e.drift_x_nm_per_s = 0.05;
      e.drift_y_nm_per_s = -0.03 * static_cast<double>(k % 2);
      cfg.lateral_error.push_back(e);
    }
  }
  auto surface = std::make_shared<sim::CorrugatedSurface>(sim::CorrugatedSurface::Params{});
  auto bank = std::make_shared<tips::SimulatedTipBank>(cfg, surface);
  engine::EngineConfig ec;
  ec.threads = threads;
  ec.min_tips_per_thread = ec.min_tips_per_thread_sample_by_sample = 8;
  ec.chunk_tips = chunk_tips;
  ec.max_block_samples = max_block;
  // A MEMS tip takes the paper's depth at the tip (0.8 mV would move it 1.4 pm, too little for a
  // shared channel's tone detection).
  if (scenario == 1) ec.modulation_amplitude_nm = engine::kPaperModulation_nm;
  engine::ArrayEngine eng(bank, ec);
  // Four tones per channel, the fourth above the piezotube's 4 kHz resonance (at 4250 Hz the
  // default 0.8 mV would move a tip 0.25 nm, past the 0.2 nm allowed).
  const double tones_hz[] = {2000.0, 2750.0, 3500.0, 4750.0};
  for (Eigen::Index k = 0; k < cfg.n_tips; ++k) eng.set_modulation(k, tones_hz[k % 4]);
  EXPECT_EQ(eng.effective_threads(sample_by_sample, 73), threads);
  for (Eigen::Index k = 0; k < cfg.n_tips; ++k) eng.begin_approach(k, 0.5e-9, -2.5);

  Outcome out{engine::TraceRecorder(cfg.n_tips, 0), {}, {}, {}, {}, 0};
  Sweep sweep;
  engine::RunControl ctl;
  ctl.observer = &out.rec;
  ctl.trajectory = &sweep;
  ctl.decimation = 73;  // blocks end at odd places
  ctl.sample_by_sample = sample_by_sample;
  ctl.progress = [&](double f) { out.progress.push_back(f); };
  if (scenario == 0) {
    out.samples += eng.run(30011, ctl).samples;
    eng.withdraw(5);  // soft withdraw on a shared channel, then more running
    eng.hold(17);
    out.samples += eng.run(9001, ctl).samples;
  } else {
    ctl.until_idle = true;
    out.samples += eng.run(200000, ctl).samples;
    for (Eigen::Index k = 0; k < cfg.n_tips; ++k)
      if (eng.loops().mode(k) == loop::ZMode::constant_current) eng.begin_switch_over(k);
    out.samples += eng.run(200000, ctl).samples;
    ctl.until_idle = false;
    std::atomic<bool> cancel{false};
    ctl.cancel = &cancel;
    ctl.progress = [&](double f) {
      out.progress.push_back(f);
      if (f > 0.4) cancel = true;
    };
    const engine::RunResult r = eng.run(20000, ctl);
    EXPECT_TRUE(r.cancelled);
    out.samples += r.samples;
    ctl.cancel = nullptr;
    ctl.progress = nullptr;
    out.samples += eng.run(70000, ctl).samples;
  }
  for (Eigen::Index k = 0; k < cfg.n_tips; ++k) {
    out.event_sample.push_back(eng.loops().event_sample(k));
    out.mode.push_back(static_cast<int>(eng.loops().mode(k)));
    out.status.push_back(static_cast<int>(eng.loops().status(k)));
  }
  return out;
}

std::size_t differences(const Outcome& a, const Outcome& b) {
  std::size_t d = 0;
  auto cmp = [&](const std::vector<double>& x, const std::vector<double>& y) {
    if (x.size() != y.size()) {
      d += std::max(x.size(), y.size());
      return;
    }
    for (std::size_t i = 0; i < x.size(); ++i) d += !(x[i] == y[i] || (std::isnan(x[i]) && std::isnan(y[i])));
  };
  cmp(a.rec.topography_nm, b.rec.topography_nm);
  cmp(a.rec.current_A, b.rec.current_A);
  cmp(a.rec.didz_raw_A, b.rec.didz_raw_A);
  cmp(a.rec.u_V, b.rec.u_V);
  cmp(a.rec.error, b.rec.error);
  cmp(a.rec.gap_nm, b.rec.gap_nm);
  cmp(a.rec.height_nm, b.rec.height_nm);
  cmp(a.rec.didz_A_per_m, b.rec.didz_A_per_m);
  cmp(a.rec.barrier_eV, b.rec.barrier_eV);
  d += a.rec.mode != b.rec.mode;
  d += a.rec.status != b.rec.status;
  d += a.event_sample != b.event_sample;
  d += a.mode != b.mode;
  d += a.status != b.status;
  d += a.samples != b.samples;
  return d;
}

}  // namespace

TEST(TimeBlocks, SameBitsAsSampleBySampleForAnyChunkBlockAndThreadCount) {
  const Outcome ref = run_case(true, 1, 256, 1000);
  // The run did something: tips found the surface (detection events at their own samples).
  int engaged = 0;
  std::set<std::int64_t> event_samples;
  for (std::size_t k = 0; k < ref.mode.size(); ++k) {
    engaged += ref.mode[k] == static_cast<int>(loop::ZMode::constant_current) ||
               ref.mode[k] == static_cast<int>(loop::ZMode::constant_didz);
    event_samples.insert(ref.event_sample[k]);
  }
  EXPECT_GE(engaged, 30);
  EXPECT_GE(event_samples.size(), 10u);
  EXPECT_EQ(ref.samples, 30011 + 9001);
  ASSERT_GT(ref.rec.n_blocks(), 500u);

  struct Case {
    int threads, chunk, block;
  };
  for (const Case c : {Case{1, 256, 1000}, Case{1, 7, 1000}, Case{1, 3, 13}, Case{2, 256, 1000},
                       Case{2, 5, 29}}) {
    const Outcome got = run_case(false, c.threads, c.chunk, c.block);
    EXPECT_EQ(differences(ref, got), 0u)
        << "threads " << c.threads << ", chunk_tips " << c.chunk << ", max_block " << c.block;
    EXPECT_EQ(got.progress, ref.progress) << "progress is reported at the same points";
  }
  // Sample by sample on two threads too.
  EXPECT_EQ(differences(ref, run_case(true, 2, 256, 1000)), 0u);
}

TEST(TimeBlocks, SameBitsWithMemsDriftSwitchOverIdleCancelAndResync) {
  const Outcome ref = run_case(true, 1, 256, 1000, 1);
  int didz = 0;
  for (int m : ref.mode) didz += m == static_cast<int>(loop::ZMode::constant_didz);
  std::printf("scenario 1: %lld samples, %d tips in di/dz\n", static_cast<long long>(ref.samples), didz);
  EXPECT_GE(didz, 30) << "tips switched over to di/dz";
  EXPECT_GT(ref.samples, 70000 + 65536 / 4) << "long enough for a re-seed";
  for (const auto& [threads, chunk, block] : {std::tuple{1, 6, 1000}, std::tuple{2, 4, 41}}) {
    const Outcome got = run_case(false, threads, chunk, block, 1);
    EXPECT_EQ(differences(ref, got), 0u)
        << "threads " << threads << ", chunk_tips " << chunk << ", max_block " << block;
    EXPECT_EQ(got.progress, ref.progress);
  }
}

TEST(TimeBlocks, ProgressIsMonotoneAndEndsAtOne) {
  const Outcome o = run_case(false, 1, 16, 1000);
  // Two runs, each reported ~20 times in increasing order, each ending at exactly 1.
  std::vector<std::vector<double>> runs(1);
  for (double f : o.progress) {
    runs.back().push_back(f);
    if (f == 1.0) runs.emplace_back();
  }
  ASSERT_EQ(runs.size(), 3u);
  EXPECT_TRUE(runs[2].empty());
  for (int r = 0; r < 2; ++r) {
    EXPECT_GE(runs[r].size(), 20u);
    EXPECT_LE(runs[r].size(), 22u);
    for (std::size_t i = 1; i < runs[r].size(); ++i) EXPECT_GT(runs[r][i], runs[r][i - 1]);
  }
}

TEST(TimeBlocks, NeighbourCrosstalkStepsSampleBySample) {
  tips::SimulatedTipBankConfig cfg;
  cfg.n_tips = 256;
  cfg.topology = mux::ChannelTopology::shared(256, 4);
  auto surface = std::make_shared<sim::CorrugatedSurface>(sim::CorrugatedSurface::Params{});
  {
    auto bank = std::make_shared<tips::SimulatedTipBank>(cfg, surface);
    EXPECT_TRUE(bank->supports_time_blocks());
    engine::EngineConfig ec;
    ec.threads = 2;
    engine::ArrayEngine eng(bank, ec);
    EXPECT_EQ(eng.effective_threads(), 2);       // 128 tips each >= min_tips_per_thread (64)
    EXPECT_EQ(eng.effective_threads(true), 1);   // < min_tips_per_thread_sample_by_sample
  }
  for (int which = 0; which < 2; ++which) {
    tips::SimulatedTipBankConfig c = cfg;
    if (which == 0)
      c.crosstalk.mechanical_coupling = 1e-3;
    else
      c.crosstalk.neighbour_capacitance_F = 1e-15;
    auto bank = std::make_shared<tips::SimulatedTipBank>(c, surface);
    EXPECT_FALSE(bank->supports_time_blocks()) << "neighbour coupling " << which;
    engine::EngineConfig ec;
    ec.threads = 2;
    engine::ArrayEngine eng(bank, ec);
    EXPECT_EQ(eng.effective_threads(), 1);
  }
}
