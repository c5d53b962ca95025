#pragma once
// Shared set-up for the scan tests: a simulated chip (geometry -> bank -> engine), approach and
// switch-over of every tip, and small statistics helpers.

#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <numeric>
#include <vector>

#include "core/engine/array_engine.hpp"
#include "core/scan/chip_geometry.hpp"
#include "core/scan/scan_runner.hpp"
#include "sim/surface.hpp"
#include "tips/simulated_tip_bank.hpp"

namespace stmarray::scan::testing {

struct Rig {
  std::shared_ptr<const sim::Surface> surface;
  std::unique_ptr<ChipGeometry> geometry;
  std::shared_ptr<tips::SimulatedTipBank> bank;
  std::unique_ptr<engine::ArrayEngine> engine;
};

struct RigOptions {
  ChipGeometryParams chip;
  bool noise = true;  // all noise sources; each can then be switched off alone
  bool shot_noise = true, preamp_noise = true, thermal_noise = true;
  bool quantization = true;
  sim::ActuatorKind actuator = sim::ActuatorKind::piezotube;
  double initial_gap_nm = 20.0;  // start close: approach is not what these tests measure
  engine::EngineConfig engine;
  mux::ChannelTopology topology;  // empty = dedicated
  std::uint64_t seed = 5;
};

inline Rig make_rig(std::shared_ptr<const sim::Surface> surface, const RigOptions& o) {
  Rig r;
  r.surface = std::move(surface);
  r.geometry = std::make_unique<ChipGeometry>(o.chip);
  tips::SimulatedTipBankConfig cfg;
  cfg.n_tips = r.geometry->n_tips();
  cfg.topology = o.topology;
  cfg.seed = o.seed;
  cfg.initial_gap_nm = o.initial_gap_nm;
  cfg.shot_noise = o.noise && o.shot_noise;
  cfg.preamp_noise = o.noise && o.preamp_noise;
  cfg.thermal_noise = o.noise && o.thermal_noise;
  cfg.quantization = o.quantization;
  cfg.actuator = o.actuator == sim::ActuatorKind::mems ? sim::ZActuatorParams::mems()
                                                       : sim::ZActuatorParams::piezotube();
  r.geometry->apply_to(cfg);
  r.bank = std::make_shared<tips::SimulatedTipBank>(cfg, r.surface);
  r.engine = std::make_unique<engine::ArrayEngine>(r.bank, o.engine);
  return r;
}

// Approach every tip to constant current; then optionally switch the listed tips to di/dz.
inline void engage(Rig& r, const std::vector<int>& didz_tips, double setpoint_A = 0.5e-9,
                   const loop::SwitchOverParams& so = {}) {
  engine::ArrayEngine& e = *r.engine;
  for (Eigen::Index k = 0; k < e.n_tips(); ++k) e.begin_approach(k, setpoint_A, -2.5);
  engine::RunControl ctl;
  ctl.until_idle = true;
  ctl.decimation = 100;
  e.run_seconds(20.0, ctl);
  for (Eigen::Index k = 0; k < e.n_tips(); ++k) {
    const loop::ZMode m = e.loops().mode(k);
    ASSERT_TRUE(m == loop::ZMode::constant_current || m == loop::ZMode::constant_didz)
        << "tip " << k << ": " << loop::to_string(e.loops().status(k));
  }
  e.run_seconds(0.05);
  bool any = false;
  for (int k : didz_tips) {
    if (e.loops().mode(k) == loop::ZMode::constant_current) {
      e.begin_switch_over(k, so);
      any = true;
    }
  }
  if (any) e.run_seconds(5.0, ctl);
  for (int k : didz_tips) ASSERT_EQ(e.loops().mode(k), loop::ZMode::constant_didz) << "tip " << k;
  e.run_seconds(0.05);
}

template <typename A>
double mean_of(const A& a) {
  return a.template cast<double>().mean();
}

// RMS about the mean of the finite entries.
template <typename A>
double rms_about_mean(const A& a) {
  const Eigen::ArrayXXd d = a.template cast<double>();
  double s = 0, s2 = 0;
  long n = 0;
  for (Eigen::Index i = 0; i < d.size(); ++i) {
    const double v = d.data()[i];
    if (!std::isfinite(v)) continue;
    s += v;
    s2 += v * v;
    ++n;
  }
  if (n == 0) return std::nan("");
  const double m = s / n;
  return std::sqrt(std::max(0.0, s2 / n - m * m));
}

template <typename A, typename B>
double correlation(const A& a, const B& b) {
  const Eigen::ArrayXXd x = a.template cast<double>(), y = b.template cast<double>();
  const double mx = x.mean(), my = y.mean();
  const double sxy = ((x - mx) * (y - my)).sum();
  const double sxx = (x - mx).square().sum(), syy = (y - my).square().sum();
  return sxy / std::sqrt(sxx * syy);
}

}  // namespace stmarray::scan::testing
