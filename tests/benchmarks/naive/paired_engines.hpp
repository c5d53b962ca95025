#pragma once
// Two engines on identical configuration and seeds, brought into the same steady state: the
// optimised ArrayEngine over a SimulatedTipBank, and the frozen NaiveArrayEngine
// (naive_engine.hpp). Used by bench_engine (speed) and tests/engine/naive_engine_test.cpp
// (agreement).
//
// Steady state, identical in both engines (T = 1/fs, fs = 100 kHz):
//   - the tips start fully retracted at initial_gap_nm (default 1.0 nm), i.e. tunnelling just
//     below the set-point current (0.897 nm gives 0.5 nA at 2 eV, 77.5 uS, -2.5 V with the
//     modulation's Bessel rise), with no approach: the loops, which can only extend from full
//     retraction, close the last ~0.1 nm;
//   - tones: slot j of a channel at slot_frequencies_hz[j] (dedicated: all 2 kHz), at the
//     modulation amplitude ArrayEngine chose for the tip;
//   - engage_open_loop(): constant di/dz engaged on every tip at the raw lock-in amplitude
//     ArrayEngine predicts for setpoint_A, with a negligible integral gain (1e-9 V/s), so u
//     stays at full retraction while the modulation, lock-in, notch and PI all run;
//   - close_loops(): every tip switched (bumplessly) to ArrayEngine's designed di/dz gain.
// After both calls every per-sample stage is active on every tip.

#include <cmath>
#include <cstdint>
#include <memory>
#include <vector>

#include "core/engine/array_engine.hpp"
#include "multiplexer/channel_topology.hpp"
#include "sim/surface.hpp"
#include "tests/benchmarks/naive/naive_engine.hpp"
#include "tips/simulated_tip_bank.hpp"

namespace stmarray::engine::naive {

struct PairedSetup {
  Eigen::Index n_tips = 4;
  Eigen::Index tips_per_channel = 1;  // 1 = dedicated channels
  std::uint64_t seed = 20240611;
  double setpoint_A = 0.5e-9;  // DC current the di/dz set-point is predicted for [paper]
  double initial_gap_nm = 1.0;
  double pitch_nm = 0.0;  // tip spacing on the surface
  bool noise = true;      // shot, preamp and thermal noise, and 20-bit quantisation
  // Tones >= 700 Hz apart, so the default 300 Hz 8th-order lock-in LPF rejects a neighbour by
  // > 60 dB, and every 2nd harmonic (4000, 5500, 7000 Hz) >= 500 Hz from every tone; the fourth
  // sits above the 4 kHz piezo resonance because four such tones do not fit below it.
  std::vector<double> slot_frequencies_hz = {2000.0, 2750.0, 3500.0, 4750.0};
  EngineConfig engine;
};

struct PairedEngines {
  std::shared_ptr<tips::SimulatedTipBank> bank;
  std::unique_ptr<ArrayEngine> optimised;
  std::unique_ptr<NaiveArrayEngine> naive;
  std::vector<double> didz_setpoint_A;  // per tip, raw lock-in amplitude
  std::vector<loop::LoopGains> designed;
};

inline tips::SimulatedTipBankConfig paired_bank_config(const PairedSetup& s) {
  tips::SimulatedTipBankConfig c;
  c.n_tips = s.n_tips;
  c.topology = s.tips_per_channel > 1 ? mux::ChannelTopology::shared(s.n_tips, s.tips_per_channel)
                                      : mux::ChannelTopology::dedicated(s.n_tips);
  c.seed = s.seed;
  c.initial_gap_nm = s.initial_gap_nm;
  c.pitch_nm = s.pitch_nm;
  c.shot_noise = c.preamp_noise = c.thermal_noise = c.quantization = s.noise;
  return c;
}

inline PairedEngines make_paired(const PairedSetup& s,
                                 std::shared_ptr<const sim::Surface> surface) {
  if (s.slot_frequencies_hz.size() < static_cast<std::size_t>(s.tips_per_channel))
    throw std::invalid_argument("PairedSetup: need one slot frequency per tip on a channel");
  const tips::SimulatedTipBankConfig cfg = paired_bank_config(s);
  PairedEngines p;
  p.bank = std::make_shared<tips::SimulatedTipBank>(cfg, surface);
  p.optimised = std::make_unique<ArrayEngine>(p.bank, s.engine);
  p.naive = std::make_unique<NaiveArrayEngine>(cfg, surface, s.engine);
  const mux::ChannelTopology& topo = p.bank->topology();
  for (Eigen::Index c = 0; c < topo.n_channels(); ++c) {
    const std::vector<int>& on = topo.tips_on(c);
    for (std::size_t j = 0; j < on.size(); ++j) {
      // The amplitude on the z command is whatever ArrayEngine chose for this tip (its policy
      // may scale it per tone); the naive engine is given the same number.
      p.optimised->set_modulation(on[j], s.slot_frequencies_hz[j]);
      p.naive->set_modulation(on[j], s.slot_frequencies_hz[j],
                              p.optimised->modulation_amplitude_V(on[j]));
    }
  }
  for (Eigen::Index k = 0; k < s.n_tips; ++k) {
    p.didz_setpoint_A.push_back(p.optimised->predicted_didz_raw_A(k, s.setpoint_A));
    p.designed.push_back(p.optimised->designed_gains(k));
  }
  return p;
}

inline constexpr double kOpenLoopKi_V_per_s = 1e-9;

inline void engage_open_loop(PairedEngines& p) {
  for (Eigen::Index k = 0; k < p.optimised->n_tips(); ++k) {
    const double sp = p.didz_setpoint_A[static_cast<std::size_t>(k)];
    loop::LoopGains g = p.designed[static_cast<std::size_t>(k)];
    g.didz_ki_V_per_s = kOpenLoopKi_V_per_s;
    p.optimised->set_gains(k, g);
    p.optimised->loops().set_didz_setpoint_A(k, sp);
    p.optimised->loops().engage_didz(k, std::log(sp));
    p.naive->set_didz_gain(k, g.didz_ki_V_per_s, g.omega_c_rad_s);
    p.naive->set_didz_setpoint_A(k, sp);
    p.naive->engage_didz(k, std::log(sp));
  }
}

inline void close_loops(PairedEngines& p) {
  for (Eigen::Index k = 0; k < p.optimised->n_tips(); ++k) {
    const loop::LoopGains& g = p.designed[static_cast<std::size_t>(k)];
    p.optimised->set_gains(k, g);
    p.naive->set_didz_gain(k, g.didz_ki_V_per_s, g.omega_c_rad_s);
  }
}

// Tips of each engine still in constant di/dz (none withdrawn by a crash).
inline Eigen::Index optimised_tracking(const PairedEngines& p) {
  Eigen::Index n = 0;
  for (Eigen::Index k = 0; k < p.optimised->n_tips(); ++k)
    n += p.optimised->loops().mode(k) == loop::ZMode::constant_didz ? 1 : 0;
  return n;
}
inline Eigen::Index naive_tracking(const PairedEngines& p) {
  Eigen::Index n = 0;
  for (Eigen::Index k = 0; k < p.naive->n_tips(); ++k) n += p.naive->engaged(k) ? 1 : 0;
  return n;
}

}  // namespace stmarray::engine::naive
