// Validation (PHYSICS.md target 9, the image half): what the MEMS actuator's thermal motion
// leaves in a scanned image after pixel averaging matches the prediction from the discrete-time
// resonator spectrum times the pixel's boxcar response.
//
// The sampled thermal displacement of a resonator (k_eff, m, c at the operating point) has the
// autocovariance of the continuous process (the actuator adds the exact Van Loan covariance):
//
//   R(m) = s2 exp(-a|m|) (cos(b|m|) + (a/b) sin(b|m|)),  s2 = k_B T / k_eff,
//   a = zeta w_n T, b = w_n sqrt(1 - zeta^2) T,  w_n^2 = k_eff / m,  zeta = c / (2 sqrt(k_eff m))
//
// so the variance of an S-sample pixel mean is
//
//   var_px = (1/S^2) sum_{|m|<S} (S - |m|) R(m) = (1/2pi) int S_z(w) |B_S(w)|^2 dw,
//   S_z(w) = s2/2 [C G(p) + conj(C) G(conj p)],  G(q) = (1 - q^2) / |1 - q e^{-jw}|^2,
//   p = exp(-a + jb), C = 1 - j a/b,   |B_S(w)|^2 = (sin(S w/2) / (S sin(w/2)))^2.
//
// Tips held at a fixed gap (loop in hold, open loop) over a flat surface, only thermal noise on:
// the gap image (the bank's per-sample gap averaged per pixel) must match var_px. The current
// image also passes the preamp G_A and the notch bank N, and the junction is exponential: with
// X = 2 kappa z Gaussian, i/<i> has autocovariance exp((2 kappa)^2 R(m)) - 1, whose quadratic
// term (the squared envelope of the resonance, rectified) survives pixel averaging where the
// linear term does not; its prediction is the DFT of that autocovariance times |G_A N B_S|^2.

#include <gtest/gtest.h>

#include <cmath>
#include <complex>
#include <cstdio>
#include <string>
#include <unsupported/Eigen/FFT>

#include "core/scan/scan_runner.hpp"
#include "multiplexer/notch_bank.hpp"
#include "sim/junction.hpp"
#include "sim/units.hpp"
#include "sim/z_actuator_bank.hpp"
#include "tests/scan/scan_test_support.hpp"

namespace stmarray::scan {
namespace {

using testing::Rig;
using testing::RigOptions;

struct Resonator {
  double s2_nm2, a, b;
  double R(long m) const {
    const double am = std::abs(static_cast<double>(m));
    return s2_nm2 * std::exp(-a * am) * (std::cos(b * am) + (a / b) * std::sin(b * am));
  }
};

double boxcar2(double w, long S) {
  const double d = std::sin(0.5 * w);
  if (std::abs(d) < 1e-15) return 1.0;
  const double r = std::sin(0.5 * S * w) / (S * d);
  return r * r;
}

double pixel_variance_time(const Resonator& r, long S) {
  double v = 0;
  for (long m = -(S - 1); m <= S - 1; ++m) v += static_cast<double>(S - std::abs(m)) * r.R(m);
  return v / (static_cast<double>(S) * S);
}

// Variance of the pixel mean of a stationary sequence with autocovariance rho(m) (zero beyond
// |m| = N/2) after a filter of power response weight(w): (1/N) sum_k S_k weight(w_k), with S the
// DFT of rho over N = 2^20 lags (bins 6e-6 rad apart, << the resonance half-width 7e-3 rad).
template <typename Rho, typename Weight>
double filtered_variance(Rho rho, long S, Weight weight) {
  const int N = 1 << 20;
  std::vector<double> r(N, 0.0);
  for (int m = 0; m < N / 2; ++m) {
    r[m] = rho(m);
    if (m > 0) r[N - m] = r[m];
  }
  std::vector<std::complex<double>> spec;
  Eigen::FFT<double> fft;
  fft.fwd(spec, r);
  double v = 0;
  for (int k = 0; k <= N / 2; ++k) {
    const double w = kTwoPi * k / N;
    const double term = spec[k].real() * boxcar2(w, S) * weight(w);
    v += (k == 0 || k == N / 2) ? term : 2.0 * term;
  }
  return v / N;
}

double variance(const std::vector<double>& v) {
  double s = 0, s2 = 0;
  for (double x : v) {
    s += x;
    s2 += x * x;
  }
  const double m = s / v.size();
  return s2 / v.size() - m * m;
}

// lines: enough that the squared envelope (correlated over ~1.3 ms) has ~10^3 independent
// values per tip.
void run(long samples_per_pixel, int lines) {
  sim::CorrugatedSurface::Params flat;
  flat.amplitude_x_nm = flat.amplitude_y_nm = 0.0;
  RigOptions o;
  o.chip.rows = 2;  // 8 independent tips: the squared envelope is a slow, heavy-tailed statistic
  o.chip.cols = 4;
  o.chip.pitch_nm = 100.0;
  o.actuator = sim::ActuatorKind::mems;
  o.shot_noise = o.preamp_noise = false;  // thermal motion alone
  o.quantization = false;
  Rig r = testing::make_rig(std::make_shared<sim::CorrugatedSurface>(flat), o);
  testing::engage(r, {});
  engine::ArrayEngine& e = *r.engine;
  for (Eigen::Index k = 0; k < e.n_tips(); ++k) e.hold(k);  // open loop at the present gap

  ScanJobSpec job;
  job.pixels = 32;
  job.lines = lines;
  job.tile_nm = 2.0;
  job.speed_nm_per_s = e.sample_rate_hz() * job.pixel_nm() / samples_per_pixel;
  ScanRunOptions opt;
  opt.accept_hold = true;
  opt.sampled_truth = true;
  ScanRunner runner(e, *r.geometry);
  const ScanResult res = runner.run(job, opt);
  ASSERT_EQ(res.samples_per_pixel, samples_per_pixel);

  // The resonator at the hold operating point of each tip (MEMS: k_eff = k - ke there).
  const tips::SimulatedTipBankConfig& cfg = r.bank->config();
  sim::ZActuatorBank act(1, e.sample_rate_hz());
  act.configure(0, cfg.actuator);
  const double fs = e.sample_rate_hz(), T = 1.0 / fs;
  const double k = cfg.actuator.stiffness_N_per_m, w0 = kTwoPi * cfg.actuator.resonance_hz;
  const double mass = k / (w0 * w0), c = mass * w0 / cfg.actuator.quality_factor;

  double sum_ratio_gap = 0, sum_ratio_cur = 0, sum2_ratio_cur = 0;
  for (const ScanTile& t : res.tiles) {
    ASSERT_TRUE(t.valid());
    const double drive = cfg.hv_amplifier.gain * e.loops().u_V()[t.tip];
    const double k_eff = act.effective_stiffness_N_per_m(0, drive);
    const double wn = std::sqrt(k_eff / mass), zeta = c / (2.0 * std::sqrt(k_eff * mass));
    const Resonator res_model{act.thermal_variance_nm2(0, drive), zeta * wn * T,
                              wn * std::sqrt(1 - zeta * zeta) * T};
    const double var_time = pixel_variance_time(res_model, samples_per_pixel);
    const double var_freq = filtered_variance([&](long m) { return res_model.R(m); },
                                              samples_per_pixel, [](double) { return 1.0; });
    EXPECT_NEAR(var_freq, var_time, 1e-6 * var_time);  // the two forms of the prediction agree

    // Current image, relative to its mean: i / <i> = exp(X) / <exp(X)> with X = 2 kappa z Gaussian,
    // whose autocovariance is exp(C(m)) - 1, C = (2 kappa)^2 R: the exponential junction also
    // rectifies the resonance (C^2 / 2: the squared envelope), then preamp G_A, notch bank N.
    const int ch = r.bank->topology().channel_of_tip()[t.tip];
    const double g0 = std::abs(r.bank->current_response_V_per_A(ch, 0.0));
    mux::NotchBank notch(1, fs, 1, e.config().notch);
    notch.set_tones(0, {e.modulation_frequency_hz(t.tip)});
    const double two_kappa = sim::Junction::two_kappa_per_nm(flat.barrier_eV);
    auto chain = [&](double w) {
      const double f = w * fs / kTwoPi;
      return std::norm(r.bank->current_response_V_per_A(ch, f) / g0) *
             std::norm(notch.response(0, f));
    };
    const double k2 = two_kappa * two_kappa;
    const double var_cur_pred =
        filtered_variance([&](long m) { return std::expm1(k2 * res_model.R(m)); },
                          samples_per_pixel, chain) /
        k2;
    const double var_cur_linear =
        filtered_variance([&](long m) { return k2 * res_model.R(m); }, samples_per_pixel, chain) /
        k2;

    std::vector<double> gap, cur;
    for (const ScanTruth* tr : {&t.truth_forward, &t.truth_backward})
      for (Eigen::Index i = 0; i < tr->sampled_gap_nm.size(); ++i)
        gap.push_back(tr->sampled_gap_nm.data()[i]);
    double mean_cur = 0;
    for (const ScanChannels* chn : {&t.forward, &t.backward})
      for (Eigen::Index i = 0; i < chn->current_A.size(); ++i)
        cur.push_back(std::abs(chn->current_A.data()[i]));
    for (double x : cur) mean_cur += x / cur.size();
    for (double& x : cur) x = x / mean_cur / two_kappa;  // relative current as gap-equivalent nm
    const double var_gap = variance(gap), var_cur = variance(cur);
    std::printf(
        "S=%ld tip %d: total thermal rms %.3f pm; pixel-mean gap rms %.4f pm (predicted %.4f), "
        "current "
        "image gap-equivalent rms %.4f pm (predicted %.4f; linear junction alone %.4f)\n",
        samples_per_pixel, t.tip, std::sqrt(res_model.s2_nm2) * 1e3, std::sqrt(var_gap) * 1e3,
        std::sqrt(var_time) * 1e3, std::sqrt(var_cur) * 1e3, std::sqrt(var_cur_pred) * 1e3,
        std::sqrt(var_cur_linear) * 1e3);
    // The rectified envelope, not the linear term, dominates what the current image keeps.
    EXPECT_GT(var_cur, 3.0 * var_cur_linear);
    sum_ratio_gap += var_gap / var_time;
    sum_ratio_cur += var_cur / var_cur_pred;
    sum2_ratio_cur += (var_cur / var_cur_pred) * (var_cur / var_cur_pred);
  }
  const double n = static_cast<double>(res.tiles.size());
  char key_buf[32];
  std::snprintf(key_buf, sizeof key_buf, "S%ld", samples_per_pixel);
  const std::string key = key_buf;
  ::testing::Test::RecordProperty(key + "_gap_var_ratio", std::to_string(sum_ratio_gap / n));
  ::testing::Test::RecordProperty(key + "_current_var_ratio", std::to_string(sum_ratio_cur / n));
  std::printf("S=%ld: measured / predicted variance, gap image %.4f, current image %.4f\n",
              samples_per_pixel, sum_ratio_gap / n, sum_ratio_cur / n);
  EXPECT_NEAR(sum_ratio_gap / n, 1.0, 0.1);
  // The current image's variance is carried by the resonance's squared envelope, correlated
  // over ~Q / (pi f0) = 1.3 ms and heavy-tailed, so its variance estimate scatters by ~10 % per
  // tip even with ~10^3 independent values. Tolerance: 10 %, or 3 standard errors of the tips'
  // mean.
  const double mean_cur = sum_ratio_cur / n;
  const double se_cur =
      std::sqrt(std::max(0.0, sum2_ratio_cur / n - mean_cur * mean_cur) / (n - 1));
  std::printf("S=%ld: current image ratio %.4f +- %.4f (standard error over tips)\n",
              samples_per_pixel, mean_cur, se_cur);
  EXPECT_NEAR(mean_cur, 1.0, std::max(0.1, 3.0 * se_cur));
  EXPECT_LT(se_cur, 0.06);
}

TEST(ThermalImageNoise, ShortPixelsKeepTheResonanceLeakage) { run(8, 256); }

TEST(ThermalImageNoise, ImagePixelsAverageTheResonanceAway) { run(100, 64); }

}  // namespace
}  // namespace stmarray::scan
