// The frozen naive reference engine (tests/benchmarks/naive/naive_engine.hpp) is a faithful
// baseline for bench_engine: on identical configuration and seeds it agrees with ArrayEngine over
// SimulatedTipBank. Bitwise equality is not expected (std::sin vs phasor, different operation
// order), so the checks are on means over 50 ms windows, per tip, to 1 %.

#include "tests/benchmarks/naive/naive_engine.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <memory>
#include <vector>

#include "core/engine/array_engine.hpp"
#include "sim/surface.hpp"
#include "sim/units.hpp"
#include "sim/z_actuator_bank.hpp"
#include "tests/benchmarks/naive/paired_engines.hpp"

namespace stmarray::engine::naive {
namespace {

// Window means of the block quantities, per tip, for both engines.
struct Means {
  std::vector<double> didz_A, current_A, u_V, gap_nm, junction_A;
  std::int64_t blocks = 0;
  explicit Means(Eigen::Index n)
      : didz_A(n, 0.0), current_A(n, 0.0), u_V(n, 0.0), gap_nm(n, 0.0), junction_A(n, 0.0) {}
  void finish() {
    for (auto* v : {&didz_A, &current_A, &u_V, &gap_nm, &junction_A})
      for (double& x : *v) x /= static_cast<double>(blocks);
  }
};

class OptimisedMeans final : public Observer {
 public:
  OptimisedMeans(const tips::SimulatedTipBank& bank, Means& m) : bank_(bank), m_(m) {}
  void on_block(const ArrayEngine& e, std::int64_t) override {
    for (Eigen::Index k = 0; k < e.n_tips(); ++k) {
      m_.didz_A[k] += e.block_didz_raw_A()[k];
      m_.current_A[k] += e.block_current_A()[k];
      m_.u_V[k] += e.block_u_V()[k];
      m_.gap_nm[k] += bank_.gap_nm()[k];
      m_.junction_A[k] += bank_.current_A()[k];
    }
    ++m_.blocks;
  }

 private:
  const tips::SimulatedTipBank& bank_;
  Means& m_;
};

struct Window {
  Means optimised, naive;
  explicit Window(Eigen::Index n) : optimised(n), naive(n) {}
};

Window measure(PairedEngines& p, double seconds) {
  const Eigen::Index n = p.optimised->n_tips();
  Window w(n);
  const auto samples =
      static_cast<std::int64_t>(std::llround(seconds * p.optimised->sample_rate_hz()));
  OptimisedMeans obs(*p.bank, w.optimised);
  RunControl ctl;
  ctl.decimation = 100;
  ctl.observer = &obs;
  p.optimised->run(samples, ctl);
  p.naive->run(samples, 100, [&](const NaiveArrayEngine& e) {
    for (Eigen::Index k = 0; k < n; ++k) {
      w.naive.didz_A[k] += e.block_didz_raw_A(k);
      w.naive.current_A[k] += e.block_current_A(k);
      w.naive.u_V[k] += e.block_u_V(k);
      w.naive.gap_nm[k] += e.gap_nm(k);
      w.naive.junction_A[k] += e.junction_current_A(k);
    }
    ++w.naive.blocks;
  });
  w.optimised.finish();
  w.naive.finish();
  return w;
}

double rel(double a, double b) { return std::abs(a - b) / std::abs(b); }

// Checks every tip of a window to 1 % and returns the worst relative differences found.
void expect_agreement(const Window& w, const char* what, double* worst_didz,
                      double* worst_current) {
  double wd = 0, wc = 0, wj = 0, wg = 0;
  for (std::size_t k = 0; k < w.optimised.didz_A.size(); ++k) {
    const double d = rel(w.naive.didz_A[k], w.optimised.didz_A[k]);
    const double c = rel(w.naive.current_A[k], w.optimised.current_A[k]);
    const double j = rel(w.naive.junction_A[k], w.optimised.junction_A[k]);
    const double g = std::abs(w.naive.gap_nm[k] - w.optimised.gap_nm[k]);
    EXPECT_LT(d, 0.01) << what << " tip " << k << ": lock-in amplitude naive " << w.naive.didz_A[k]
                       << " A vs optimised " << w.optimised.didz_A[k] << " A";
    EXPECT_LT(c, 0.01) << what << " tip " << k << ": current naive " << w.naive.current_A[k]
                       << " A vs optimised " << w.optimised.current_A[k] << " A";
    EXPECT_LT(j, 0.01) << what << " tip " << k << ": junction current";
    EXPECT_LT(g, 1e-3) << what << " tip " << k << ": gap (nm)";
    wd = std::max(wd, d);
    wc = std::max(wc, c);
    wj = std::max(wj, j);
    wg = std::max(wg, g);
  }
  std::printf(
      "%s: worst relative difference naive vs optimised: lock-in amplitude %.2e, "
      "current %.2e, junction current %.2e; worst gap difference %.2e nm "
      "(amplitude tip 0 %.5f nA, current tip 0 %.5f nA)\n",
      what, wd, wc, wj, wg, w.optimised.didz_A[0] * 1e9, w.optimised.current_A[0] * 1e9);
  if (worst_didz) *worst_didz = wd;
  if (worst_current) *worst_current = wc;
}

std::shared_ptr<sim::CorrugatedSurface> varied_surface() {
  // Tips 0.1 nm apart see different heights, barriers and conductances.
  sim::CorrugatedSurface::Params sp;
  sp.barrier_rel = 0.05;
  sp.conductance_rel = -0.1;
  return std::make_shared<sim::CorrugatedSurface>(sp);
}

PairedSetup setup(Eigen::Index n, Eigen::Index per_channel) {
  PairedSetup s;
  s.n_tips = n;
  s.tips_per_channel = per_channel;
  s.pitch_nm = 0.1;
  s.seed = 77;
  return s;
}

TEST(NaiveEngine, PiezoDiscretisationMatchesTheBankActuator) {
  const sim::ZActuatorParams p = sim::ZActuatorParams::piezotube();
  const double fs = 1e5;
  const PiezoZoh z = discretise_piezo(p, fs, true);
  sim::ZActuatorBank bank(1, fs);
  bank.configure(0, p);
  double worst = 0;
  for (double f : {10.0, 500.0, 2000.0, 4000.0, 12000.0, 40000.0}) {
    // H(z) = e1^T (zI - Phi)^-1 Gamma k s_z, nm per HV volt.
    const std::complex<double> zc = std::polar(1.0, kTwoPi * f / fs);
    const std::complex<double> det = (zc - z.p00) * (zc - z.p11) - z.p01 * z.p10;
    const std::complex<double> h =
        ((zc - z.p11) * z.g0 + z.p01 * z.g1) / det * z.force_per_V * kNmPerM;
    const std::complex<double> ref = bank.response_nm_per_V(0, f, 0.0);
    worst = std::max(worst, std::abs(h - ref) / std::abs(ref));
  }
  EXPECT_LT(worst, 1e-9);
  // Stationary covariance of x = Phi x + L w: P = sum Phi^j L L^T Phi^jT, by doubling.
  Eigen::Matrix2d phi, l;
  phi << z.p00, z.p01, z.p10, z.p11;
  l << z.l00, 0.0, z.l10, z.l11;
  Eigen::Matrix2d P = l * l.transpose(), A = phi;
  for (int i = 0; i < 40; ++i) {
    P += A * P * A.transpose();
    A = A * A;
  }
  const double var_nm2 = P(0, 0) * kNmPerM * kNmPerM;
  const double expected_nm2 = bank.thermal_variance_nm2(0);  // k_B T / k
  std::printf("piezo ZOH: worst response error %.2e; thermal variance %.6e nm^2 (k_B T/k %.6e)\n",
              worst, var_nm2, expected_nm2);
  EXPECT_NEAR(var_nm2, expected_nm2, 1e-6 * expected_nm2);
}

TEST(NaiveEngine, OpenLoopAgreesWithTheOptimisedEngineOnDedicatedChannels) {
  PairedEngines p = make_paired(setup(4, 1), varied_surface());
  engage_open_loop(p);
  p.optimised->run_seconds(0.02);
  p.naive->run(2000);
  const Window w = measure(p, 0.05);
  expect_agreement(w, "open loop, dedicated, 4 tips", nullptr, nullptr);
  // Open loop means the gap stayed put: u at full retraction (the bank leaves 0.1 V of DAC
  // headroom for the modulation) in both.
  for (Eigen::Index k = 0; k < 4; ++k) {
    EXPECT_NEAR(w.naive.u_V[k], -9.9, 1e-6);
    EXPECT_NEAR(w.optimised.u_V[k], -9.9, 1e-6);
  }
  EXPECT_EQ(optimised_tracking(p), 4);
  EXPECT_EQ(naive_tracking(p), 4);
}

TEST(NaiveEngine, OpenLoopAgreesWithTheOptimisedEngineOnSharedChannels) {
  PairedEngines p = make_paired(setup(8, 4), varied_surface());
  engage_open_loop(p);
  p.optimised->run_seconds(0.02);
  p.naive->run(2000);
  const Window w = measure(p, 0.05);
  expect_agreement(w, "open loop, shared 4 per channel, 8 tips", nullptr, nullptr);
  EXPECT_EQ(optimised_tracking(p), 8);
  EXPECT_EQ(naive_tracking(p), 8);
}

TEST(NaiveEngine, ClosedDidzLoopsAgreeWithTheOptimisedEngine) {
  for (Eigen::Index per_channel : {1, 4}) {
    PairedEngines p = make_paired(setup(8, per_channel), varied_surface());
    engage_open_loop(p);
    p.optimised->run_seconds(0.02);
    p.naive->run(2000);
    close_loops(p);
    p.optimised->run_seconds(0.05);
    p.naive->run(5000);
    const Window w = measure(p, 0.05);
    expect_agreement(w,
                     per_channel == 1 ? "closed di/dz loops, dedicated, 8 tips"
                                      : "closed di/dz loops, shared 4 per channel, 8 tips",
                     nullptr, nullptr);
    std::printf("  tip 0: gap %.4f nm, u %.6f V, tip modulation %.4f nm\n", w.optimised.gap_nm[0],
                w.optimised.u_V[0], p.optimised->tip_modulation_nm(0));
    for (Eigen::Index k = 0; k < 8; ++k) {
      // The loops moved the tips (the set-point is not the open-loop amplitude) by the same
      // amount: u agrees to a DAC LSB scale, and both hold the predicted set-point.
      EXPECT_GT(w.optimised.u_V[k] + 10.0, 1e-3) << "tip " << k;
      EXPECT_NEAR(w.naive.u_V[k], w.optimised.u_V[k], 2e-5) << "tip " << k;
      EXPECT_NEAR(w.naive.didz_A[k], p.didz_setpoint_A[k], 0.01 * p.didz_setpoint_A[k]);
    }
    EXPECT_EQ(optimised_tracking(p), 8);
    EXPECT_EQ(naive_tracking(p), 8);
  }
}

// bench_engine's 2-thread runs compute the same thing: 64 tips on 16 shared channels, the
// optimised engine on two threads (two shards of whole channels).
TEST(NaiveEngine, TwoThreadOptimisedRunAgreesWithTheNaiveEngine) {
  PairedSetup s = setup(64, 4);
  s.engine.min_tips_per_thread = 16;  // two shards even at this small size
  PairedEngines p = make_paired(s, varied_surface());
  p.optimised->set_threads(2);
  ASSERT_EQ(p.optimised->effective_threads(), 2);
  engage_open_loop(p);
  p.optimised->run_seconds(0.02);
  p.naive->run(2000);
  close_loops(p);
  p.optimised->run_seconds(0.03);
  p.naive->run(3000);
  const Window w = measure(p, 0.03);
  expect_agreement(w, "closed di/dz loops, shared, 64 tips, optimised on 2 threads", nullptr,
                   nullptr);
  EXPECT_EQ(optimised_tracking(p), 64);
  EXPECT_EQ(naive_tracking(p), 64);
}

TEST(NaiveEngine, RefusesWhatTheFrozenReferenceDoesNotModel) {
  const auto surface = varied_surface();
  tips::SimulatedTipBankConfig c;
  c.n_tips = 2;
  c.actuator = sim::ZActuatorParams::mems();
  EXPECT_THROW(NaiveArrayEngine(c, surface), std::invalid_argument);
  c.actuator = sim::ZActuatorParams::piezotube();
  c.preamp.order = 2;
  EXPECT_THROW(NaiveArrayEngine(c, surface), std::invalid_argument);
  c.preamp.order = 1;
  c.crosstalk.mechanical_coupling = 1e-3;
  EXPECT_THROW(NaiveArrayEngine(c, surface), std::invalid_argument);
  c.crosstalk.mechanical_coupling = 0.0;
  EXPECT_THROW(NaiveArrayEngine(c, nullptr), std::invalid_argument);
  NaiveArrayEngine ok(c, surface);
  EXPECT_THROW(ok.set_modulation(0, 6e4), std::invalid_argument);
  EXPECT_THROW(ok.set_modulation(5, 2e3), std::out_of_range);
  EXPECT_THROW(ok.set_didz_setpoint_A(0, -1.0), std::invalid_argument);
}

}  // namespace
}  // namespace stmarray::engine::naive
