// Lock-in bank: amplitude and phase of a pure tone, rejection of an off-reference tone as the
// LPF predicts, settle time, bank-versus-single-lane identity.
#include "multiplexer/lock_in_bank.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <numbers>
#include <vector>

#include "multiplexer/oscillator_bank.hpp"

namespace stmarray::mux {
namespace {

constexpr double kFs = 1e5;
constexpr double kPi = std::numbers::pi;

struct Case {
  LockInParams p;
  double amplitude, phase_rad;
};

// Runs one bank over all cases for n samples, input[k] = a sin(2 pi f n T + theta) + extra(k, n);
// calls probe(n) after each step.
template <class Extra, class Probe>
void run(LockInBank& bank, OscillatorBank& osc, const std::vector<Case>& cases, long n_samples,
         Extra extra, Probe probe) {
  const Eigen::Index n = static_cast<Eigen::Index>(cases.size());
  Eigen::ArrayXd in(n);
  for (long i = 0; i < n_samples; ++i) {
    for (Eigen::Index k = 0; k < n; ++k) {
      const Case& c = cases[static_cast<std::size_t>(k)];
      in(k) = c.amplitude * std::sin(2 * kPi * c.p.frequency_hz * i / kFs + c.phase_rad) +
              extra(k, i);
    }
    bank.step(in, osc.sin(), osc.cos());
    osc.step();
    probe(i);
  }
}

void configure(LockInBank& bank, OscillatorBank& osc, const std::vector<Case>& cases) {
  for (std::size_t k = 0; k < cases.size(); ++k) {
    bank.configure(static_cast<Eigen::Index>(k), cases[k].p);
    osc.set_frequency(static_cast<Eigen::Index>(k), cases[k].p.frequency_hz);
  }
}

double wrap(double a) { return std::remainder(a, 2 * kPi); }

TEST(LockInBank, PureToneAmplitudeWithinPointOnePercentAndPhaseWithinOneMilliradian) {
  std::vector<Case> cases;
  const double freqs[] = {2000.0, 5000.0, 11300.7};
  const double thetas[] = {0.0, 1.1, -2.9};
  for (double f : freqs) {
    for (int order : {4, 6, 8}) {
      for (LowpassKind kind : {LowpassKind::butterworth, LowpassKind::rc_cascade}) {
        for (double cutoff : {300.0, 700.0}) {
          LockInParams p;
          p.frequency_hz = f;
          p.lpf_order = order;
          p.lpf_kind = kind;
          p.lpf_cutoff_hz = cutoff;
          // Only designs whose 2f image sits below 0.05 %: lower ones are covered by the next test.
          const double image =
              std::abs(cascade_response(design_lowpass(kind, order, cutoff, kFs), 2 * f, kFs));
          if (image > 5e-4) continue;
          cases.push_back({p, 0.37, thetas[cases.size() % 3]});
        }
      }
    }
  }
  const auto n = static_cast<Eigen::Index>(cases.size());
  LockInBank bank(n, kFs);
  OscillatorBank osc(n, kFs);
  configure(bank, osc, cases);
  const long kSamples = 20000, kSettled = 15000;  // 0.2 s; settle times are < 25 ms here
  Eigen::ArrayXd amp(n), ph(n);
  Eigen::ArrayXd worst_amp = Eigen::ArrayXd::Zero(n), worst_ph = Eigen::ArrayXd::Zero(n);
  run(bank, osc, cases, kSamples, [](Eigen::Index, long) { return 0.0; }, [&](long i) {
    if (i < kSettled) return;
    bank.amplitude(amp);
    bank.phase_rad(ph);
    for (Eigen::Index k = 0; k < n; ++k) {
      const Case& c = cases[static_cast<std::size_t>(k)];
      worst_amp(k) = std::max(worst_amp(k), std::abs(amp(k) / c.amplitude - 1.0));
      worst_ph(k) = std::max(worst_ph(k), std::abs(wrap(ph(k) - c.phase_rad)));
    }
  });
  for (Eigen::Index k = 0; k < n; ++k) {
    const Case& c = cases[static_cast<std::size_t>(k)];
    const double image = std::abs(bank.lpf_response(k, 2 * c.p.frequency_hz));
    EXPECT_LT(worst_amp(k), 1e-3) << "case " << k;
    EXPECT_LT(worst_ph(k), 1e-3) << "case " << k;
    // The remaining ripple is the mixer's 2f image, as |H_lpf(2f)| predicts.
    EXPECT_LE(worst_amp(k), image * 1.01 + 1e-9) << "case " << k;
  }
  std::printf("[measured] %ld cases (f 2k/5k/11.3k, orders 4/6/8, bw+rc8, fc 300/700): "
              "max amplitude error %.3g (rel), max phase error %.3g rad\n",
              static_cast<long>(n), worst_amp.maxCoeff(), worst_ph.maxCoeff());
}

TEST(LockInBank, LowOrdersAverageToTheToneAndRippleByTheTwoFImage) {
  // Orders 1-2 leave a 2f ripple far above 0.1 %; its size is |H_lpf(2f)|, and the average of
  // X, Y over whole ripple periods is still exact.
  std::vector<Case> cases;
  for (double f : {2000.0, 5000.0}) {
    for (int order : {1, 2}) {
      for (LowpassKind kind : {LowpassKind::butterworth, LowpassKind::rc_cascade}) {
        LockInParams p;
        p.frequency_hz = f;
        p.lpf_order = order;
        p.lpf_kind = kind;
        cases.push_back({p, 1.5, 0.6});
      }
    }
  }
  const auto n = static_cast<Eigen::Index>(cases.size());
  LockInBank bank(n, kFs);
  OscillatorBank osc(n, kFs);
  configure(bank, osc, cases);
  const long kSamples = 30000, kSettled = 10000;  // average over 0.2 s = whole periods of 2f
  Eigen::ArrayXd amp(n), sx = Eigen::ArrayXd::Zero(n), sy = Eigen::ArrayXd::Zero(n);
  Eigen::ArrayXd ripple_sq = Eigen::ArrayXd::Zero(n);
  run(bank, osc, cases, kSamples, [](Eigen::Index, long) { return 0.0; }, [&](long i) {
    if (i < kSettled) return;
    bank.amplitude(amp);
    sx += bank.x();
    sy += bank.y();
    for (Eigen::Index k = 0; k < n; ++k) {
      ripple_sq(k) += std::pow(amp(k) / cases[k].amplitude - 1.0, 2);
    }
  });
  for (Eigen::Index k = 0; k < n; ++k) {
    const Case& c = cases[static_cast<std::size_t>(k)];
    const double mx = sx(k) / (kSamples - kSettled), my = sy(k) / (kSamples - kSettled);
    EXPECT_NEAR(mx, 0.5 * c.amplitude * std::cos(c.phase_rad), 1e-3 * 0.5 * c.amplitude);
    EXPECT_NEAR(my, 0.5 * c.amplitude * std::sin(c.phase_rad), 1e-3 * 0.5 * c.amplitude);
    const double image = std::abs(bank.lpf_response(k, 2 * c.p.frequency_hz));
    // A / a - 1 = -|H(2f)| cos(phi(t)) + O(|H|^2): its rms over whole periods is |H(2f)| / sqrt 2.
    const double ripple = std::sqrt(2.0 * ripple_sq(k) / (kSamples - kSettled));
    EXPECT_NEAR(ripple / image, 1.0, 0.02) << "case " << k;
    std::printf("[measured] f %.0f order %d %s: mean-X error %.2g rel, "
                "ripple %.4g vs |H(2f)| %.4g\n",
                c.p.frequency_hz, c.p.lpf_order,
                c.p.lpf_kind == LowpassKind::butterworth ? "butterworth" : "rc_cascade",
                std::abs(mx / (0.5 * c.amplitude * std::cos(c.phase_rad)) - 1.0), ripple, image);
  }
}

TEST(LockInBank, ToneTwoKilohertzAwayIsRejectedAsTheLpfPredicts) {
  // Reference 5 kHz, interferer 7 kHz of unit amplitude. Alone, it leaves a residual of
  // |H(2 kHz)| on A (plus a small sum-frequency term at 12 kHz); next to a unit tone it ripples A
  // by the same amount.
  const double f0 = 5000.0, fi = 7000.0;
  const int orders[] = {1, 2, 4, 8};
  std::vector<Case> cases;
  for (int with_tone = 0; with_tone < 2; ++with_tone) {
    for (int order : orders) {
      LockInParams p;
      p.frequency_hz = f0;
      p.lpf_order = order;
      p.lpf_cutoff_hz = 300.0;
      cases.push_back({p, with_tone ? 1.0 : 0.0, 0.4});
    }
  }
  const auto n = static_cast<Eigen::Index>(cases.size());
  LockInBank bank(n, kFs);
  OscillatorBank osc(n, kFs);
  configure(bank, osc, cases);
  const long kSamples = 60000, kSettled = 20000;
  Eigen::ArrayXd amp(n), sum_sq = Eigen::ArrayXd::Zero(n);
  Eigen::ArrayXd lo = Eigen::ArrayXd::Constant(n, 1e300), hi = Eigen::ArrayXd::Constant(n, -1e300);
  run(bank, osc, cases, kSamples,
      [&](Eigen::Index, long i) { return std::sin(2 * kPi * fi * i / kFs); }, [&](long i) {
        if (i < kSettled) return;
        bank.amplitude(amp);
        sum_sq += amp.square();
        lo = lo.min(amp);
        hi = hi.max(amp);
      });
  const double m = kSamples - kSettled;
  // The AC coupling passes 7 kHz and the correction divides by its response at 5 kHz.
  const Biquad hp = design_highpass_first_order(20.0, kFs);
  const double hp_ratio = std::abs(hp.response(fi, kFs) / hp.response(f0, kFs));
  for (std::size_t j = 0; j < std::size(orders); ++j) {
    const auto k = static_cast<Eigen::Index>(j);
    const auto kt = static_cast<Eigen::Index>(j + std::size(orders));
    const double h_d = std::abs(bank.lpf_response(k, fi - f0)) * hp_ratio;
    const double h_s = std::abs(bank.lpf_response(k, fi + f0)) * hp_ratio;
    const double h_img = std::abs(bank.lpf_response(k, 2 * f0));
    const double predicted_db = 20 * std::log10(h_d);
    // Alone: mean of A^2 = |H(d)|^2 + |H(s)|^2 exactly (the two residual phasors are orthogonal
    // over the window).
    const double rms = std::sqrt(sum_sq(k) / m);
    const double rms_pred = std::hypot(h_d, h_s);
    const double measured_db = 20 * std::log10(rms);
    // With the tone: half the peak-to-peak of A.
    const double ripple = 0.5 * (hi(kt) - lo(kt));
    const double ripple_db = 20 * std::log10(ripple);
    std::printf("[measured] order %d: predicted |H(2 kHz)| %.2f dB; residual alone %.2f dB "
                "(rms pred incl. 12 kHz term %.2f dB); ripple next to unit tone %.2f dB\n",
                orders[j], predicted_db, measured_db, 20 * std::log10(rms_pred), ripple_db);
    if (rms_pred > 1e-13) {
      EXPECT_NEAR(measured_db, 20 * std::log10(rms_pred), 0.05) << "order " << orders[j];
    } else {
      EXPECT_LT(rms, 1e-13) << "order " << orders[j];  // below the double-precision floor
    }
    // The ripple is at most the sum of the three residual phasors, at least |H(d)| minus the rest.
    EXPECT_LE(ripple, h_d + h_s + h_img + 1e-13) << "order " << orders[j];
    // (0.99: the sampled peak of a 2 kHz ripple at 100 kHz can fall 0.2 % short of the true one.)
    EXPECT_GE(ripple, 0.99 * (h_d - h_s - h_img) - 1e-13) << "order " << orders[j];
  }
}

TEST(LockInBank, SettleTimeMatchesTheSimulatedLpfStepAndScalesWithCutoff) {
  std::vector<LockInParams> ps;
  for (LowpassKind kind : {LowpassKind::butterworth, LowpassKind::rc_cascade}) {
    for (int order : {1, 4, 8}) {
      for (double fc : {300.0, 600.0}) {
        LockInParams p;
        p.frequency_hz = 10e3;  // a tone whose 2f ripple even a first-order 600 Hz LPF rejects
        p.lpf_kind = kind;
        p.lpf_order = order;
        p.lpf_cutoff_hz = fc;
        ps.push_back(p);
      }
    }
  }
  const auto n = static_cast<Eigen::Index>(ps.size());
  LockInBank bank(n, kFs);
  for (Eigen::Index k = 0; k < n; ++k) bank.configure(k, ps[k]);
  // Independent check: step the LPF sections in a cascade bank and find the last sample outside.
  for (Eigen::Index k = 0; k < n; ++k) {
    BiquadCascadeBank lpf(1, 8);
    lpf.set_lane(0, bank.lpf_sections(k));
    Eigen::ArrayXd x(1);
    long last = -1;
    for (long i = 0; i < 100000; ++i) {
      x(0) = 1.0;
      lpf.step(x);
      if (std::abs(x(0) - 1.0) > 1e-3) last = i;
    }
    EXPECT_DOUBLE_EQ(bank.settle_time_s(k, 1e-3), (last + 1) / kFs) << "case " << k;
  }
  for (Eigen::Index k = 0; k < n; k += 2) {
    const double t300 = bank.settle_time_s(k), t600 = bank.settle_time_s(k + 1);
    std::printf("[measured] settle (1e-3) %s order %d: %.2f ms at 300 Hz, %.2f ms at 600 Hz\n",
                ps[k].lpf_kind == LowpassKind::butterworth ? "butterworth" : "rc_cascade",
                ps[k].lpf_order, 1e3 * t300, 1e3 * t600);
    EXPECT_NEAR(t300 / t600, 2.0, 0.1);
  }
  // A tighter tolerance takes longer.
  EXPECT_GT(bank.settle_time_s(0, 1e-6), bank.settle_time_s(0, 1e-3));
}

TEST(LockInBank, AmplitudeOfAToneSettlesWhenSettleTimeSays) {
  std::vector<Case> cases;
  LockInParams p;  // defaults: 2 kHz, Butterworth 8 at 300 Hz
  cases.push_back({p, 1.0, 0.0});
  LockInBank bank(1, kFs);
  OscillatorBank osc(1, kFs);
  configure(bank, osc, cases);
  Eigen::ArrayXd amp(1);
  long last = -1;
  run(bank, osc, cases, 20000, [](Eigen::Index, long) { return 0.0; }, [&](long i) {
    bank.amplitude(amp);
    if (std::abs(amp(0) - 1.0) > 1e-3) last = i;
  });
  const double t_meas = (last + 1) / kFs, t_pred = bank.settle_time_s(0, 1e-3);
  std::printf("[measured] default lock-in: amplitude within 1e-3 after %.2f ms; "
              "settle_time_s %.2f ms\n",
              1e3 * t_meas, 1e3 * t_pred);
  EXPECT_NEAR(t_meas, t_pred, 1e-3);
}

TEST(LockInBank, ManyDifferentLanesEqualSingleLaneBanksBitForBit) {
  std::vector<Case> cases;
  for (int k = 0; k < 11; ++k) {
    LockInParams p;
    p.frequency_hz = 1500.0 + 731.3 * k;
    p.lpf_order = 1 + k % 8;
    p.lpf_kind = k % 3 == 0 ? LowpassKind::rc_cascade : LowpassKind::butterworth;
    p.lpf_cutoff_hz = 200.0 + 50.0 * k;
    p.hpf_cutoff_hz = k % 4 == 0 ? 0.0 : 10.0 * k;
    cases.push_back({p, 0.1 + 0.05 * k, 0.3 * k});
  }
  const auto n = static_cast<Eigen::Index>(cases.size());
  LockInBank bank(n, kFs);
  OscillatorBank osc(n, kFs);
  configure(bank, osc, cases);
  std::vector<LockInBank> singles;
  std::vector<OscillatorBank> oscs;
  for (const Case& c : cases) {
    singles.emplace_back(1, kFs, c.p);
    oscs.emplace_back(1, kFs);
    oscs.back().set_frequency(0, c.p.frequency_hz);
  }
  Eigen::ArrayXd one(1);
  long compared = 0;
  run(bank, osc, cases, 3000, [](Eigen::Index k, long i) { return 0.01 * std::cos(0.001 * i * k); },
      [&](long i) {
        for (Eigen::Index k = 0; k < n; ++k) {
          const Case& c = cases[static_cast<std::size_t>(k)];
          one(0) = c.amplitude * std::sin(2 * kPi * c.p.frequency_hz * i / kFs + c.phase_rad) +
                   0.01 * std::cos(0.001 * i * k);
          singles[k].step(one, oscs[k].sin(), oscs[k].cos());
          oscs[k].step();
          ASSERT_EQ(singles[k].x()(0), bank.x()(k));
          ASSERT_EQ(singles[k].y()(0), bank.y()(k));
          ++compared;
        }
      });
  std::printf("[measured] %ld lane-samples of X and Y identical bit for bit\n", compared);
}

TEST(LockInBank, LogAmplitudeFloorAndLpfResponse) {
  LockInBank bank(2, kFs);
  Eigen::ArrayXd out(2);
  bank.log_amplitude(out);
  EXPECT_NEAR(out(0), std::log(1e-300), 1e-9);
  EXPECT_NEAR(std::abs(bank.lpf_response(0, 300.0)), std::sqrt(0.5), 1e-12);
  EXPECT_NEAR(std::abs(bank.lpf_response(1, 0.0)), 1.0, 1e-12);
}

TEST(LockInBank, RejectsInvalidParameters) {
  LockInBank bank(2, kFs);
  auto bad = [&](auto mutate) {
    LockInParams p;
    mutate(p);
    EXPECT_THROW(bank.configure(0, p), std::invalid_argument);
  };
  bad([](LockInParams& p) { p.lpf_order = 0; });
  bad([](LockInParams& p) { p.lpf_order = 9; });
  bad([](LockInParams& p) { p.lpf_cutoff_hz = 50e3; });
  bad([](LockInParams& p) { p.lpf_cutoff_hz = 0.0; });
  bad([](LockInParams& p) { p.frequency_hz = 0.0; });
  bad([](LockInParams& p) { p.frequency_hz = 60e3; });
  bad([](LockInParams& p) { p.hpf_cutoff_hz = -1.0; });
  bad([](LockInParams& p) { p.hpf_cutoff_hz = std::nan(""); });
  EXPECT_THROW(bank.configure(2, LockInParams{}), std::invalid_argument);
  EXPECT_THROW(bank.params(-1), std::invalid_argument);
  EXPECT_THROW(bank.settle_time_s(0, 0.0), std::invalid_argument);
  EXPECT_THROW(LockInBank(1, 3000.0), std::invalid_argument);  // default 2 kHz above Nyquist
  LockInParams slow;
  slow.frequency_hz = 500.0;
  slow.lpf_cutoff_hz = 50.0;
  EXPECT_NO_THROW(LockInBank(1, 3000.0, slow));
  // A failed configure leaves the previous parameters in place.
  EXPECT_EQ(bank.params(0).lpf_order, 8);
}

}  // namespace
}  // namespace stmarray::mux
