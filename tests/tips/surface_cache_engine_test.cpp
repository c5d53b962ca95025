// The bank samples a Si100Surface through its per-tip feature cache; scanning tips on two
// threads in time blocks must see exactly what direct sampling gives them.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>
#include <vector>

#include "core/engine/array_engine.hpp"
#include "core/engine/trace_recorder.hpp"
#include "sim/si100_surface.hpp"
#include "tips/simulated_tip_bank.hpp"

using namespace stmarray;

namespace {

// Every tip sweeps 3 nm along x and back in 0.3 s (crossing several 1 nm cache windows), rows
// offset per tip.
class Sweep final : public engine::LateralTrajectory {
 public:
  void positions(std::int64_t sample, Eigen::Index begin, Eigen::Index end, Eigen::ArrayXd& x_nm,
                 Eigen::ArrayXd& y_nm) noexcept override {
    const double t = static_cast<double>(sample) * 1e-5;
    const double phase = std::fmod(t, 0.3) / 0.3;
    const double x = 3.0 * (phase < 0.5 ? 2.0 * phase : 2.0 - 2.0 * phase);
    for (Eigen::Index k = begin; k < end; ++k) {
      x_nm[k] = x;
      y_nm[k] = 0.11 * static_cast<double>(k);
    }
  }
};

struct Result {
  engine::TraceRecorder rec;
  sim::Si100SurfaceCache::Stats stats;
  bool cached = false;
};

Result run(bool cache) {
  tips::SimulatedTipBankConfig cfg;
  cfg.n_tips = 32;
  cfg.seed = 5;
  cfg.topology = mux::ChannelTopology::shared(32, 4);
  cfg.initial_gap_nm = 1.6;
  cfg.pitch_nm = 37.0;  // not the 40 nm terrace width: tips at different distances from step edges
  cfg.surface_cache = cache;
  auto surface = std::make_shared<sim::Si100Surface>(sim::Si100Surface::Params{});
  auto bank = std::make_shared<tips::SimulatedTipBank>(cfg, surface);
  engine::EngineConfig ec;
  ec.threads = 2;
  ec.min_tips_per_thread = 8;
  engine::ArrayEngine eng(bank, ec);
  EXPECT_EQ(eng.effective_threads(), 2);
  for (Eigen::Index k = 0; k < 32; ++k) eng.set_modulation(k, 2000.0 + 750.0 * static_cast<double>(k % 4));
  for (Eigen::Index k = 0; k < 32; ++k) eng.begin_approach(k, 0.5e-9, -2.5);
  Result r{engine::TraceRecorder(32, 0), {}, bank->surface_cache() != nullptr};
  Sweep sweep;
  engine::RunControl ctl;
  ctl.observer = &r.rec;
  ctl.trajectory = &sweep;
  eng.run(60000, ctl);
  if (bank->surface_cache()) r.stats = bank->surface_cache()->stats();
  return r;
}

}  // namespace

TEST(SurfaceCacheInBank, ScanningTipsSeeTheSameBitsAsDirectSampling) {
  const Result direct = run(false), cached = run(true);
  EXPECT_FALSE(direct.cached);
  ASSERT_TRUE(cached.cached);
  // The cache was used, and windows were rebuilt as tips moved on (windows near a step edge
  // are sampled directly).
  std::printf("cache: %llu cached, %llu direct samples, %llu rebuilds\n",
              static_cast<unsigned long long>(cached.stats.cached_samples),
              static_cast<unsigned long long>(cached.stats.direct_samples),
              static_cast<unsigned long long>(cached.stats.rebuilds));
  EXPECT_EQ(cached.stats.cached_samples + cached.stats.direct_samples, 32u * 60000u);
  EXPECT_GT(cached.stats.cached_samples, 32u * 60000u / 2);
  EXPECT_GT(cached.stats.rebuilds, 32u * 4u);
  ASSERT_EQ(direct.rec.n_blocks(), cached.rec.n_blocks());
  ASSERT_GT(direct.rec.n_blocks(), 0u);
  std::size_t differing = 0;
  for (std::size_t i = 0; i < direct.rec.topography_nm.size(); ++i) {
    differing += direct.rec.topography_nm[i] != cached.rec.topography_nm[i];
    differing += direct.rec.didz_raw_A[i] != cached.rec.didz_raw_A[i];
    differing += direct.rec.height_nm[i] != cached.rec.height_nm[i];
    differing += direct.rec.gap_nm[i] != cached.rec.gap_nm[i];
  }
  EXPECT_EQ(differing, 0u);
  EXPECT_EQ(direct.rec.mode, cached.rec.mode);
  // And the tips were on the surface: the heights vary along the sweep.
  double lo = 1e9, hi = -1e9;
  for (double h : direct.rec.height_nm) {
    lo = std::min(lo, h);
    hi = std::max(hi, h);
  }
  EXPECT_GT(hi - lo, 0.02);
}

TEST(SurfaceCacheInBank, OnlyForASi100Surface) {
  tips::SimulatedTipBankConfig cfg;
  cfg.n_tips = 4;
  auto flat = std::make_shared<sim::CorrugatedSurface>(sim::CorrugatedSurface::Params{});
  tips::SimulatedTipBank bank(cfg, flat);
  EXPECT_EQ(bank.surface_cache(), nullptr);
  bank.set_surface(std::make_shared<sim::Si100Surface>(sim::Si100Surface::Params{}));
  EXPECT_NE(bank.surface_cache(), nullptr);
  bank.set_surface(flat);
  EXPECT_EQ(bank.surface_cache(), nullptr);
}
