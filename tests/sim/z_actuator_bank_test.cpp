// z actuators: exact ZOH step and frequency response, MEMS electrostatics and pull-in, thermal
// noise variance and spectrum (PHYSICS.md validation target 9).
#include "sim/z_actuator_bank.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <complex>
#include <cstdio>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "sim/units.hpp"
#include "tests/sim/sim_test_util.hpp"

namespace stmarray::sim {
namespace {

constexpr double kFs = 1e5;
constexpr double kInf = std::numeric_limits<double>::infinity();

// In-place radix-2 FFT (n a power of two).
void fft(std::vector<std::complex<double>>& a) {
  const std::size_t n = a.size();
  for (std::size_t i = 1, j = 0; i < n; ++i) {
    std::size_t bit = n >> 1;
    for (; j & bit; bit >>= 1) j ^= bit;
    j ^= bit;
    if (i < j) std::swap(a[i], a[j]);
  }
  for (std::size_t len = 2; len <= n; len <<= 1) {
    const std::complex<double> wl = std::polar(1.0, -kTwoPi / static_cast<double>(len));
    for (std::size_t i = 0; i < n; i += len) {
      std::complex<double> w = 1.0;
      for (std::size_t k = 0; k < len / 2; ++k, w *= wl) {
        const std::complex<double> u = a[i + k], v = a[i + k + len / 2] * w;
        a[i + k] = u + v;
        a[i + k + len / 2] = u - v;
      }
    }
  }
}

// Thermal run: n_tips identical actuators with independent seeds, at rest under drive 0; returns
// the pooled displacement variance about the static position (nm^2) after a burn-in, and keeps
// up to `keep` samples of every tip for spectra.
struct ThermalRun {
  double variance_nm2 = 0;
  std::vector<std::vector<double>> series;
};
ThermalRun thermal_run(const ZActuatorParams& p, double fs, int n_tips, int n_samples,
                       std::uint64_t seed, int keep = 0) {
  ZActuatorBank bank(n_tips, fs);
  for (int k = 0; k < n_tips; ++k) {
    bank.configure(k, p);
    bank.set_seed(k, derive_seed(seed, k));
  }
  const Eigen::ArrayXd drive = Eigen::ArrayXd::Zero(n_tips);
  bank.reset(drive);
  const Eigen::ArrayXd z0 = bank.displacement_nm();
  const double tau_s = 2 * p.quality_factor / (kTwoPi * p.resonance_hz);
  const int burn = static_cast<int>(30 * tau_s * fs) + 10;
  for (int n = 0; n < burn; ++n) bank.step(drive);
  ThermalRun r;
  r.series.assign(static_cast<std::size_t>(keep > 0 ? n_tips : 0), {});
  double acc = 0;
  for (int n = 0; n < n_samples; ++n) {
    bank.step(drive);
    acc += (bank.displacement_nm() - z0).square().sum();
    if (n < keep)
      for (int k = 0; k < n_tips; ++k) r.series[k].push_back(bank.displacement_nm()[k] - z0[k]);
  }
  r.variance_nm2 = acc / (static_cast<double>(n_samples) * n_tips);
  return r;
}

// Step response of m z'' + c z' + k z = F from rest, normalised to its static value.
double analytic_step(double w0, double Q, double t) {
  const double a = w0 / (2 * Q), wd = w0 * std::sqrt(1 - 1 / (4 * Q * Q));
  return 1.0 - std::exp(-a * t) * (std::cos(wd * t) + a / wd * std::sin(wd * t));
}

// MEMS mechanics (25 kHz, Q 100, k 100 N/m) driven by a linear force: "MEMS-linear".
ZActuatorParams mems_linear() {
  ZActuatorParams p = ZActuatorParams::piezotube();
  p.resonance_hz = 25e3;
  p.quality_factor = 100;
  p.stiffness_N_per_m = 100;
  p.sensitivity_nm_per_V = 1.5;
  return p;
}

ZActuatorParams overdamped() {
  ZActuatorParams p = mems_linear();
  p.resonance_hz = 4000;
  p.quality_factor = 0.3;
  return p;
}

ZActuatorParams unbiased_mems() {
  ZActuatorParams p = ZActuatorParams::mems();
  p.bias_V = 0.0;
  return p;
}

// Independent equilibrium: fixed-point iteration z = C V^2 / (k (g0 - z)^2) (a contraction on
// the stable branch).
double fixed_point_equilibrium_nm(const ZActuatorParams& p, double drive_V) {
  const double C = 0.5 * kVacuumPermittivity_F_per_m * p.electrode_area_m2;
  const double g = p.gap_nm * 1e-9, V = p.bias_V + drive_V;
  double z = 0;
  for (int it = 0; it < 10000; ++it) z = C * V * V / (p.stiffness_N_per_m * (g - z) * (g - z));
  return z * 1e9;
}

TEST(ZActuatorBank, DefaultsAndDocumentedMemsNumbers) {
  ZActuatorBank bank(2, kFs);
  EXPECT_EQ(bank.params(0).kind, ActuatorKind::piezotube);
  EXPECT_NEAR(bank.static_displacement_nm(0, 2.0), 7.0, 1e-12);
  bank.configure(1, ZActuatorParams::mems());
  const double z0 = bank.static_displacement_nm(1, 0.0);
  const double nm_per_V = bank.continuous_response_nm_per_V(1, 0.0, 0.0).real();
  const double k_eff = bank.effective_stiffness_N_per_m(1, 0.0);
  const double v_pi = bank.pull_in_drive_V(1);
  std::printf(
      "[measured] MEMS defaults: static z(0 V) = %.4f nm, %.4f nm/V, k_eff %.3f N/m, "
      "pull-in drive %.3f V, thermal rms %.3f pm\n",
      z0, nm_per_V, k_eff, v_pi, 1e3 * std::sqrt(bank.thermal_variance_nm2(1)));
  EXPECT_NEAR(z0, 99.256, 1e-3);
  EXPECT_NEAR(nm_per_V, 1.4777, 1e-4);
  EXPECT_NEAR(k_eff, 89.556, 1e-3);
  EXPECT_NEAR(v_pi, 122.698, 1e-3);
  // Small-signal gain equals the slope of the static curve.
  const double slope =
      (bank.static_displacement_nm(1, 1e-3) - bank.static_displacement_nm(1, -1e-3)) / 2e-3;
  EXPECT_NEAR(slope / nm_per_V, 1.0, 1e-6);
  EXPECT_EQ(bank.pull_in_drive_V(0), kInf);
}

TEST(ZActuatorBank, StepResponseMatchesContinuousAtSampleInstants) {
  struct Case {
    const char* name;
    ZActuatorParams p;
    int samples;
  };
  for (const Case& c : {Case{"piezotube", ZActuatorParams::piezotube(), 3000},
                        Case{"MEMS-linear", mems_linear(), 6000}}) {
    ZActuatorBank bank(1, kFs);
    bank.configure(0, c.p);
    bank.set_thermal_noise(false);
    bank.reset(Eigen::ArrayXd::Zero(1));
    const Eigen::ArrayXd drive = Eigen::ArrayXd::Constant(1, 1.0);
    const double zs = c.p.sensitivity_nm_per_V, w0 = kTwoPi * c.p.resonance_hz;
    double worst = 0;
    for (int n = 1; n <= c.samples; ++n) {
      bank.step(drive);
      const double analytic = zs * analytic_step(w0, c.p.quality_factor, n / kFs);
      worst = std::max(worst, std::abs(bank.displacement_nm()[0] - analytic) / zs);
    }
    std::printf("[measured] %s step vs continuous analytic: worst relative error %.3g\n", c.name,
                worst);
    EXPECT_LT(worst, 1e-9) << c.name;
  }
}

TEST(ZActuatorBank, MemsSmallStepMatchesLinearisedContinuous) {
  // The nonlinear MEMS, stepped by a small drive change, follows the continuous step response
  // of its linearisation (k_eff = k - dF/dz, unchanged damping): the electrostatic stiffness is
  // integrated exactly rather than lagged, so the resonance keeps its Q.
  const ZActuatorParams p = ZActuatorParams::mems();
  ZActuatorBank bank(1, kFs);
  bank.configure(0, p);
  bank.set_thermal_noise(false);
  bank.reset(Eigen::ArrayXd::Zero(1));
  const double z0 = bank.displacement_nm()[0];
  const double dv = 0.01;
  const double gain = bank.continuous_response_nm_per_V(0, 0.0, 0.0).real();
  const double k_eff = bank.effective_stiffness_N_per_m(0, 0.0);
  const double w0 = kTwoPi * p.resonance_hz, m = p.stiffness_N_per_m / (w0 * w0);
  const double c = m * w0 / p.quality_factor;
  const double w_eff = std::sqrt(k_eff / m), Q_eff = m * w_eff / c;
  double worst[2] = {0, 0};
  for (int c = 0; c < 2; ++c) {
    const double step = c == 0 ? dv : dv / 10;
    bank.reset(Eigen::ArrayXd::Zero(1));
    const Eigen::ArrayXd drive = Eigen::ArrayXd::Constant(1, step);
    for (int n = 1; n <= 6000; ++n) {
      bank.step(drive);
      const double analytic = gain * step * analytic_step(w_eff, Q_eff, n / kFs);
      worst[c] =
          std::max(worst[c], std::abs(bank.displacement_nm()[0] - z0 - analytic) / (gain * step));
    }
  }
  std::printf(
      "[measured] MEMS step vs linearised continuous (f_eff %.1f Hz, Q_eff %.2f): worst "
      "relative error %.3g for 10 mV, %.3g for 1 mV\n",
      w_eff / kTwoPi, Q_eff, worst[0], worst[1]);
  // The residual is the V^2 / gap^-2 nonlinearity, second order in the step: it scales with the
  // step size (an integrator error would not).
  EXPECT_LT(worst[0], 2e-3);
  EXPECT_LT(worst[1], 2e-4);
  EXPECT_NEAR(worst[0] / worst[1], 10.0, 2.0);
}

TEST(ZActuatorBank, FrequencyResponseResonanceAndDiscreteVsContinuous) {
  struct Case {
    const char* name;
    ZActuatorParams p;
    double fs;
  };
  const std::vector<Case> cases = {{"piezotube @100k", ZActuatorParams::piezotube(), 1e5},
                                   {"MEMS-linear @1M", mems_linear(), 1e6},
                                   {"MEMS-linear @100k", mems_linear(), 1e5},
                                   {"MEMS @1M", ZActuatorParams::mems(), 1e6},
                                   {"MEMS @100k", ZActuatorParams::mems(), 1e5}};
  for (const Case& cs : cases) {
    ZActuatorBank bank(1, cs.fs);
    bank.configure(0, cs.p);
    const double T = 1.0 / cs.fs;
    const double dc = std::abs(bank.response_nm_per_V(0, 0.0, 0.0));
    const double k_eff = bank.effective_stiffness_N_per_m(0, 0.0);
    const double q_eff = cs.p.quality_factor * std::sqrt(k_eff / cs.p.stiffness_N_per_m);
    const double f_eff = cs.p.resonance_hz * std::sqrt(k_eff / cs.p.stiffness_N_per_m);
    double peak_d = 0, peak_c = 0, f_peak = 0;
    for (double f = 0.8 * f_eff; f <= 1.2 * f_eff; f += f_eff * 1e-5) {
      const double hd = std::abs(bank.response_nm_per_V(0, f, 0.0)) / dc;
      const double hc = std::abs(bank.continuous_response_nm_per_V(0, f, 0.0)) / dc;
      if (hd > peak_d) peak_d = hd, f_peak = f;
      peak_c = std::max(peak_c, hc);
    }
    // Discrete vs continuous. The exact relation is the alias sum (to 1e-9; the MEMS to the
    // O(h^2) of its interpolated stiffness). Without the DAC's hold the continuous model is off
    // by sinc(pi f / fs) (10 % at fs/4) and a half-sample delay; with it (H_c * ZOH) what is
    // left is aliasing, which is small where the resonance dominates the band.
    const auto Hc = [&](double w) { return bank.continuous_response_nm_per_V(0, w / kTwoPi, 0.0); };
    double mag_fs20 = 0, zoh_fs4 = 0, zoh_fs10 = 0, worst_alias = 0;
    for (double f = cs.fs / 400; f <= cs.fs / 4 * (1 + 1e-12); f += cs.fs / 400) {
      const std::complex<double> Hd = bank.response_nm_per_V(0, f, 0.0);
      const std::complex<double> Hm = Hc(kTwoPi * f) * test::zoh(kTwoPi * f, T);
      const double e_zoh = std::abs(Hd - Hm) / std::abs(Hm);
      zoh_fs4 = std::max(zoh_fs4, e_zoh);
      if (f <= cs.fs / 10) zoh_fs10 = std::max(zoh_fs10, e_zoh);
      if (f <= cs.fs / 20)
        mag_fs20 = std::max(mag_fs20, std::abs(std::abs(Hd) / std::abs(Hc(kTwoPi * f)) - 1));
      const std::complex<double> exact = test::alias_sum(Hc, kTwoPi * f, T, 3000);
      worst_alias = std::max(worst_alias, std::abs(Hd - exact) / std::abs(exact));
    }
    const double hold_at_peak = std::abs(test::zoh(kTwoPi * f_peak, T));
    std::printf(
        "[measured] %-18s peak/DC: continuous %.3f, discrete %.3f = %.4f x Q_eff x |ZOH| "
        "(Q_eff %.3f, f %.1f Hz, f_eff %.1f Hz)\n"
        "[measured] %-18s discrete vs continuous: |Hd|/|Hc| (f <= fs/20) %.4f; vs Hc*ZOH "
        "(f <= fs/10) %.4f, (f <= fs/4) %.4f; vs alias sum %.2g\n",
        cs.name, peak_c, peak_d, peak_d / (q_eff * hold_at_peak), q_eff, f_peak, f_eff, cs.name,
        mag_fs20, zoh_fs10, zoh_fs4, worst_alias);
    EXPECT_NEAR(peak_c / q_eff, 1.0, 0.02) << cs.name;
    EXPECT_NEAR(peak_d / (q_eff * hold_at_peak), 1.0, 0.02) << cs.name;
    if (cs.fs >= 10 * f_eff) {
      EXPECT_NEAR(peak_d / q_eff, 1.0, 0.02) << cs.name;
    }
    EXPECT_LT(worst_alias, cs.p.kind == ActuatorKind::mems ? 1e-4 : 1e-9) << cs.name;
    EXPECT_LT(mag_fs20, 0.01) << cs.name;
    if (f_eff > cs.fs / 8) {
      EXPECT_LT(zoh_fs4, 0.01) << cs.name;  // resonance near fs/4 dominates the band
    } else {
      EXPECT_LT(zoh_fs10, 0.01) << cs.name;
    }
  }
}

TEST(ZActuatorBank, MemsStaticExtensionMatchesSolvedEquilibrium) {
  const ZActuatorParams p = ZActuatorParams::mems();
  ZActuatorBank bank(1, kFs);
  bank.configure(0, p);
  bank.set_thermal_noise(false);
  const double C = 0.5 * kVacuumPermittivity_F_per_m * p.electrode_area_m2, g = p.gap_nm * 1e-9;
  for (double drive : {-100.0, -20.0, 0.0, 50.0, 120.0}) {
    bool pull_in = true;
    const double z = bank.static_displacement_nm(0, drive, &pull_in);
    EXPECT_FALSE(pull_in) << drive;
    const double zm = z * 1e-9, V = p.bias_V + drive;
    const double F = C * V * V / ((g - zm) * (g - zm));
    EXPECT_NEAR(p.stiffness_N_per_m * zm / F, 1.0, 1e-12) << drive;
    EXPECT_NEAR(z / fixed_point_equilibrium_nm(p, drive), 1.0, 1e-9) << drive;
  }
  // Stepping holds the equilibrium exactly, and a new drive settles onto its equilibrium.
  bank.reset(Eigen::ArrayXd::Zero(1));
  const double z_static = bank.static_displacement_nm(0, 0.0);
  EXPECT_EQ(bank.displacement_nm()[0], z_static);
  for (int n = 0; n < 5000; ++n) bank.step(Eigen::ArrayXd::Zero(1));
  const double hold_err = std::abs(bank.displacement_nm()[0] - z_static);
  const Eigen::ArrayXd d50 = Eigen::ArrayXd::Constant(1, 50.0);
  for (int n = 0; n < 20000; ++n) bank.step(d50);
  const double z50 = bank.static_displacement_nm(0, 50.0);
  const double settle_err = std::abs(bank.displacement_nm()[0] / z50 - 1);
  std::printf(
      "[measured] MEMS equilibrium: z(0 V) %.6f nm held to %.2g nm over 5000 steps; z(50 V) "
      "%.6f nm reached to %.2g relative\n",
      z_static, hold_err, z50, settle_err);
  EXPECT_LT(hold_err, 1e-9);
  EXPECT_LT(settle_err, 1e-9);
  EXPECT_FALSE(bank.pulled_in(0));
  bool pull_in = false;
  // Just below the fold z approaches g0/3 as sqrt(dV): 0.66 nm short at 0.1 mV.
  EXPECT_NEAR(bank.static_displacement_nm(0, bank.pull_in_drive_V(0) - 1e-4, &pull_in), 2000.0 / 3,
              1.0);
  EXPECT_FALSE(pull_in);
  EXPECT_NEAR(bank.static_displacement_nm(0, bank.pull_in_drive_V(0) + 1e-3, &pull_in), 2000.0 / 3,
              1e-9);
  EXPECT_TRUE(pull_in);
}

TEST(ZActuatorBank, MemsPullInIsFlaggedHeldAtTheStopAndReleased) {
  ZActuatorBank bank(1, kFs);
  bank.configure(0, ZActuatorParams::mems());
  bank.set_thermal_noise(false);
  bank.reset(Eigen::ArrayXd::Zero(1));
  const double stop = 2000.0 / 3;
  Eigen::ArrayXd d(1);
  double drive_at_pull_in = -1, z_max = -kInf;
  for (int n = 0; n < 20000; ++n) {  // slow ramp 0 -> 200 V over 0.2 s
    d[0] = 200.0 * n / 20000;
    bank.step(d);
    z_max = std::max(z_max, bank.displacement_nm()[0]);
    ASSERT_TRUE(std::isfinite(bank.displacement_nm()[0]));
    if (drive_at_pull_in < 0 && bank.pulled_in(0)) drive_at_pull_in = d[0];
  }
  std::printf(
      "[measured] slow ramp pulls in at drive %.3f V (static pull-in %.3f V); max z %.4f nm "
      "(stop %.4f)\n",
      drive_at_pull_in, bank.pull_in_drive_V(0), z_max, stop);
  EXPECT_TRUE(bank.pulled_in(0));
  EXPECT_TRUE(bank.any_pulled_in());
  EXPECT_NEAR(drive_at_pull_in, bank.pull_in_drive_V(0), 1.0);
  EXPECT_LE(z_max, stop + 1e-9);
  d[0] = 200.0;
  for (int n = 0; n < 1000; ++n) {
    bank.step(d);
    ASSERT_NEAR(bank.displacement_nm()[0], stop, 1e-9);
    ASSERT_EQ(bank.velocity_nm_per_s()[0], 0.0);
  }
  // Below the pull-in drive the spring wins at the stop: released, but the flag stays.
  d[0] = 120.0;
  double z_min = kInf;
  for (int n = 0; n < 200; ++n) {
    bank.step(d);
    z_min = std::min(z_min, bank.displacement_nm()[0]);
  }
  EXPECT_LT(z_min, stop - 10.0);
  EXPECT_TRUE(bank.pulled_in(0));
  d[0] = 0.0;
  for (int n = 0; n < 50000; ++n) bank.step(d);
  EXPECT_NEAR(bank.displacement_nm()[0], bank.static_displacement_nm(0, 0.0), 1e-6);
  EXPECT_TRUE(bank.pulled_in(0));
  bank.clear_pull_in(0);
  EXPECT_FALSE(bank.pulled_in(0));
  // reset() beyond pull-in parks the tip at the stop, flagged; reset() below clears it.
  bank.reset(Eigen::ArrayXd::Constant(1, 150.0));
  EXPECT_TRUE(bank.pulled_in(0));
  EXPECT_NEAR(bank.displacement_nm()[0], stop, 1e-9);
  bank.reset(Eigen::ArrayXd::Zero(1));
  EXPECT_FALSE(bank.pulled_in(0));
}

TEST(ZActuatorBank, NeverNaNForHugeOrNonFiniteInput) {
  ZActuatorBank bank(4, kFs);
  bank.configure(0, ZActuatorParams::mems());
  bank.configure(2, ZActuatorParams::mems());
  for (int k = 0; k < 4; ++k) bank.set_seed(k, 100 + k);
  bank.reset(Eigen::ArrayXd::Zero(4));
  const double nan = std::nan("");
  const std::vector<double> drives = {1e300, -1e300, kInf, -kInf, nan, 1e6, -1e6, 0.0, 1e15};
  const std::vector<double> forces = {0.0, kInf, -kInf, nan, 1e300, -1e300};
  Eigen::ArrayXd d(4), f(4);
  int steps = 0;
  for (double dv : drives)
    for (double fv : forces)
      for (int n = 0; n < 50; ++n, ++steps) {
        d << dv, -dv, (n % 2 ? dv : 0.0), nan;
        f << fv, 0.0, -fv, fv;
        bank.step(d, f);
        for (int k = 0; k < 4; ++k) {
          ASSERT_TRUE(std::isfinite(bank.displacement_nm()[k])) << "tip " << k << " drive " << dv;
          ASSERT_TRUE(std::isfinite(bank.velocity_nm_per_s()[k])) << "tip " << k << " drive " << dv;
        }
        ASSERT_LE(bank.displacement_nm()[0], 2000.0 / 3 + 1e-9);
        ASSERT_LE(bank.displacement_nm()[2], 2000.0 / 3 + 1e-9);
      }
  EXPECT_TRUE(bank.pulled_in(0));
  EXPECT_TRUE(bank.pulled_in(2));
  EXPECT_FALSE(bank.pulled_in(1));  // piezotubes have no pull-in
  bool pull_in = false;
  EXPECT_TRUE(std::isfinite(bank.static_displacement_nm(0, kInf, &pull_in)));
  EXPECT_TRUE(pull_in);
  EXPECT_TRUE(std::isfinite(bank.static_displacement_nm(0, nan)));
  EXPECT_TRUE(std::isfinite(bank.static_displacement_nm(1, kInf)));
  EXPECT_THROW(bank.response_nm_per_V(0, 1e3, 500.0), std::invalid_argument);
  std::printf("[measured] %d steps of inf/NaN/1e300 drives and forces: all finite\n", steps);
}

TEST(ZActuatorBank, ThermalVarianceIsKTOverKAtAnySampleRate) {
  const double kT = kBoltzmann_J_per_K * 300.0;
  struct Case {
    const char* name;
    ZActuatorParams p;
    double fs;
    double expected_nm2;
  };
  const ZActuatorParams biased = ZActuatorParams::mems();
  ZActuatorBank probe(1, kFs);
  probe.configure(0, biased);
  const double k_eff = probe.effective_stiffness_N_per_m(0, 0.0);
  const std::vector<Case> cases = {
      {"MEMS unbiased @100k", unbiased_mems(), 1e5, kT / 100.0 * 1e18},
      {"MEMS unbiased @30k", unbiased_mems(), 3e4, kT / 100.0 * 1e18},
      {"MEMS V_dc 150 @100k", biased, 1e5, kT / k_eff * 1e18},
      {"MEMS V_dc 150 @1M", biased, 1e6, kT / k_eff * 1e18},
      {"piezotube @100k", ZActuatorParams::piezotube(), 1e5, kT / 1e5 * 1e18},
      {"overdamped Q 0.3 @100k", overdamped(), 1e5, kT / 100.0 * 1e18},
      // w0 T / Q = 84: the covariance comes from the stationary identity, not Van Loan.
      {"overdamped Q 0.3 @1k", overdamped(), 1e3, kT / 100.0 * 1e18}};
  EXPECT_NEAR(probe.thermal_variance_nm2(0) / cases[2].expected_nm2, 1.0, 1e-12);
  for (const Case& c : cases) {
    const int n = c.fs > 2e5 ? 400000 : 100000;
    const ThermalRun r = thermal_run(c.p, c.fs, 32, n, 2025);
    std::printf(
        "[measured] %-20s variance %.5g nm^2, expected %.5g (ratio %.4f; k_B T / 100 N/m = "
        "%.5g)\n",
        c.name, r.variance_nm2, c.expected_nm2, r.variance_nm2 / c.expected_nm2, kT / 100.0 * 1e18);
    EXPECT_NEAR(r.variance_nm2 / c.expected_nm2, 1.0, 0.05) << c.name;
  }
}

TEST(ZActuatorBank, ThermalSpectrumPeaksAtTheResonance) {
  const ZActuatorParams p = ZActuatorParams::mems();
  const int seg = 1024, n_seg = 64, n_tips = 8;
  const ThermalRun r = thermal_run(p, kFs, n_tips, seg * n_seg, 77, seg * n_seg);
  std::vector<double> psd(seg / 2 + 1, 0.0);
  std::vector<std::complex<double>> buf(seg);
  double wsum = 0;
  for (int k = 0; k < seg; ++k) {
    const double w = 0.5 - 0.5 * std::cos(kTwoPi * k / seg);
    wsum += w * w;
  }
  for (int t = 0; t < n_tips; ++t)
    for (int s = 0; s < n_seg; ++s) {
      for (int k = 0; k < seg; ++k)
        buf[k] = r.series[t][s * seg + k] * (0.5 - 0.5 * std::cos(kTwoPi * k / seg));
      fft(buf);
      for (int b = 0; b <= seg / 2; ++b)
        psd[b] += (b == 0 || b == seg / 2 ? 1.0 : 2.0) * std::norm(buf[b]) / (kFs * wsum) /
                  (n_tips * n_seg);
    }
  int peak = 1;
  for (int b = 1; b <= seg / 2; ++b)
    if (psd[b] > psd[peak]) peak = b;
  const double df = kFs / seg, f_peak = peak * df;
  ZActuatorBank bank(1, kFs);
  bank.configure(0, p);
  const double f_eff =
      p.resonance_hz * std::sqrt(bank.effective_stiffness_N_per_m(0, 0.0) / p.stiffness_N_per_m);
  double total = 0;
  for (int b = 0; b <= seg / 2; ++b) total += psd[b] * df;
  const double at_5k = psd[static_cast<int>(5000 / df)];
  std::printf(
      "[measured] thermal PSD peak at %.1f Hz (f_eff %.1f Hz, bin %.1f Hz), peak / PSD(5 kHz) "
      "= %.0f, integral %.4g nm^2 vs variance %.4g\n",
      f_peak, f_eff, df, psd[peak] / at_5k, total, r.variance_nm2);
  EXPECT_NEAR(f_peak, f_eff, 2 * df);
  EXPECT_GT(std::abs(f_peak - p.resonance_hz), 5 * df);  // electrostatic softening is visible
  EXPECT_GT(psd[peak] / at_5k, 100.0);
  EXPECT_NEAR(total / r.variance_nm2, 1.0, 0.05);
}

TEST(ZActuatorBank, OneStepNoiseCovarianceMatchesContinuousIntegral) {
  // From a deterministic state, one step adds w ~ N(0, Qd) with Qd = q int_0^T h h^T ds,
  // h = impulse response of (z, z') to force, q = 2 k_B T c. Checked against Simpson's rule.
  const ZActuatorParams p = unbiased_mems();
  const int n_tips = 4096, reps = 40;
  ZActuatorBank bank(n_tips, kFs);
  for (int k = 0; k < n_tips; ++k) {
    bank.configure(k, p);
    bank.set_seed(k, derive_seed(31, k));
  }
  const Eigen::ArrayXd zero = Eigen::ArrayXd::Zero(n_tips);
  double szz = 0, svv = 0, szv = 0;
  for (int r = 0; r < reps; ++r) {
    bank.reset(zero);
    bank.step(zero);
    szz += bank.displacement_nm().square().sum();
    svv += bank.velocity_nm_per_s().square().sum();
    szv += (bank.displacement_nm() * bank.velocity_nm_per_s()).sum();
  }
  const double N = static_cast<double>(n_tips) * reps;
  const double w0 = kTwoPi * p.resonance_hz, m = p.stiffness_N_per_m / (w0 * w0);
  const double c = m * w0 / p.quality_factor, q = 2 * kBoltzmann_J_per_K * p.temperature_K * c;
  const double a = w0 / (2 * p.quality_factor), wd = std::sqrt(w0 * w0 - a * a), T = 1 / kFs;
  const auto hz = [&](double s) { return std::exp(-a * s) * std::sin(wd * s) / (m * wd); };
  const auto hv = [&](double s) {
    return std::exp(-a * s) * (wd * std::cos(wd * s) - a * std::sin(wd * s)) / (m * wd);
  };
  const int M = 20000;
  double izz = 0, ivv = 0, izv = 0;
  for (int i = 0; i <= M; ++i) {
    const double s = T * i / M, wgt = (i == 0 || i == M) ? 1 : (i % 2 ? 4 : 2);
    izz += wgt * hz(s) * hz(s);
    ivv += wgt * hv(s) * hv(s);
    izv += wgt * hz(s) * hv(s);
  }
  const double h = T / M / 3 * q * 1e18;
  izz *= h, ivv *= h, izv *= h;
  const double rho_sim = szv / std::sqrt(szz * svv), rho = izv / std::sqrt(izz * ivv);
  std::printf(
      "[measured] one-step noise: var z %.5g vs %.5g nm^2, var v %.5g vs %.5g (nm/s)^2, "
      "corr %.4f vs %.4f\n",
      szz / N, izz, svv / N, ivv, rho_sim, rho);
  EXPECT_NEAR(szz / N / izz, 1.0, 0.02);
  EXPECT_NEAR(svv / N / ivv, 1.0, 0.02);
  EXPECT_NEAR(rho_sim, rho, 0.01);
}

TEST(ZActuatorBank, MemsSineResponseMatchesResponseFunction) {
  // The nonlinear MEMS driven by a small tone follows response_nm_per_V(), including at the
  // electrostatically softened resonance (sensitive to any lag in the stiffness term).
  ZActuatorBank bank(1, kFs);
  bank.configure(0, ZActuatorParams::mems());
  bank.set_thermal_noise(false);
  Eigen::ArrayXd d(1);
  const auto step = [&](double u) {
    d[0] = u;
    bank.step(d);
  };
  const auto out = [&] { return bank.displacement_nm()[0]; };
  const double z0 = bank.static_displacement_nm(0, 0.0);
  for (double f : {5000.0, 23600.0, 40000.0}) {
    bank.reset(Eigen::ArrayXd::Zero(1));
    const std::complex<double> H = bank.response_nm_per_V(0, f, 0.0);
    const std::complex<double> sim = test::measure_sine(step, out, f, kFs, 6000, 5000, 1e-3, z0);
    std::printf(
        "[measured] MEMS tone %.0f Hz: |H| %.4f nm/V, simulated %.4f, relative error %.2g\n", f,
        std::abs(H), std::abs(sim), std::abs(sim - H) / std::abs(H));
    EXPECT_LT(std::abs(sim - H) / std::abs(H), 1e-3) << f;
  }
}

TEST(ZActuatorBank, SeededNoiseDeterministicAndNoDrawsWhenOff) {
  for (const ZActuatorParams& p : {unbiased_mems(), ZActuatorParams::piezotube()}) {
    ZActuatorBank a(2, kFs), b(2, kFs), c(2, kFs);
    for (ZActuatorBank* x : {&a, &b, &c})
      for (int k = 0; k < 2; ++k) x->configure(k, p);
    a.set_seed(0, 9);
    b.set_seed(0, 9);
    c.set_seed(0, 10);
    const Eigen::ArrayXd zero = Eigen::ArrayXd::Zero(2);
    for (ZActuatorBank* x : {&a, &b, &c}) x->reset(zero);
    // a: noise off for 100 samples (state stays exactly at rest), then on.
    a.set_thermal_noise(false);
    for (int n = 0; n < 100; ++n) a.step(zero);
    EXPECT_EQ(a.displacement_nm()[0], 0.0);
    a.set_thermal_noise(true);
    for (int n = 0; n < 100; ++n) {
      a.step(zero);
      b.step(zero);
      c.step(zero);
    }
    // Identical to b, which had noise on from the start: nothing was drawn while off.
    EXPECT_EQ(a.displacement_nm()[0], b.displacement_nm()[0]);
    EXPECT_NE(a.displacement_nm()[0], c.displacement_nm()[0]);
    EXPECT_NE(a.displacement_nm()[0], a.displacement_nm()[1]);  // per-tip streams differ
    ZActuatorBank copy = a;  // value semantics: a copy continues identically
    for (int n = 0; n < 10; ++n) {
      a.step(zero);
      copy.step(zero);
    }
    EXPECT_EQ(a.displacement_nm()[1], copy.displacement_nm()[1]);
  }
  ZActuatorParams cold = unbiased_mems();
  cold.temperature_K = 0;
  ZActuatorBank bank(1, kFs);
  bank.configure(0, cold);
  bank.reset(Eigen::ArrayXd::Zero(1));
  for (int n = 0; n < 100; ++n) bank.step(Eigen::ArrayXd::Zero(1));
  EXPECT_EQ(bank.displacement_nm()[0], 0.0);
  EXPECT_EQ(bank.thermal_variance_nm2(0), 0.0);
}

// A bank of mixed tips (noisy and cold piezotubes, a MEMS) draws exactly what each tip draws
// alone with the same seed: the masked noise path skips the cold and MEMS tips' streams.
TEST(ZActuatorBank, MixedBankMatchesSingleTipBanksBitForBit) {
  ZActuatorParams cold = ZActuatorParams::piezotube();
  cold.temperature_K = 0;
  const std::vector<ZActuatorParams> kinds = {ZActuatorParams::piezotube(), unbiased_mems(), cold,
                                              ZActuatorParams::piezotube()};
  const auto n = static_cast<Eigen::Index>(kinds.size());
  ZActuatorBank bank(n, kFs);
  std::vector<ZActuatorBank> alone;
  for (Eigen::Index k = 0; k < n; ++k) {
    bank.configure(k, kinds[static_cast<std::size_t>(k)]);
    bank.set_seed(k, 100 + k);
    alone.emplace_back(1, kFs);
    alone.back().configure(0, kinds[static_cast<std::size_t>(k)]);
    alone.back().set_seed(0, 100 + k);
  }
  Eigen::ArrayXd drive = Eigen::ArrayXd::Zero(n), one = Eigen::ArrayXd::Zero(1);
  bank.reset(drive);
  for (auto& a : alone) a.reset(one);
  for (int s = 0; s < 2000; ++s) {
    for (Eigen::Index k = 0; k < n; ++k) drive[k] = 0.5 * std::sin(1e-2 * s * (k + 1));
    bank.step(drive);
    for (Eigen::Index k = 0; k < n; ++k) {
      one[0] = drive[k];
      alone[static_cast<std::size_t>(k)].step(one);
      ASSERT_EQ(bank.displacement_nm()[k], alone[static_cast<std::size_t>(k)].displacement_nm()[0])
          << "tip " << k << " sample " << s;
    }
  }
  EXPECT_NE(bank.displacement_nm()[0], bank.displacement_nm()[3]);  // noise is on and per tip
}

TEST(ZActuatorBank, Validation) {
  ZActuatorParams p = ZActuatorParams::mems();
  p.bias_V = 300.0;  // beyond the 272.7 V pull-in voltage
  EXPECT_THROW(p.validate(), std::invalid_argument);
  p = ZActuatorParams::mems();
  p.quality_factor = 0.0;
  EXPECT_THROW(p.validate(), std::invalid_argument);
  p = ZActuatorParams::piezotube();
  p.temperature_K = -1.0;
  EXPECT_THROW(p.validate(), std::invalid_argument);
  p = ZActuatorParams::mems();
  p.gap_nm = 0.0;
  EXPECT_THROW(p.validate(), std::invalid_argument);
  EXPECT_NO_THROW(ZActuatorParams::mems().validate());
  EXPECT_NO_THROW(ZActuatorParams::piezotube().validate());
  EXPECT_THROW(ZActuatorBank(1, 0.0), std::invalid_argument);
  ZActuatorBank bank(2, kFs);
  EXPECT_THROW(bank.configure(2, ZActuatorParams::mems()), std::out_of_range);
  EXPECT_THROW(bank.reset(Eigen::ArrayXd::Zero(3)), std::invalid_argument);
  EXPECT_THROW(bank.set_seed(-1, 0), std::out_of_range);
  try {
    ZActuatorParams bad = ZActuatorParams::mems();
    bad.bias_V = 300.0;
    bad.validate();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("pull-in"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace stmarray::sim
