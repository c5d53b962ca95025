// Filter designs: Butterworth and RC-cascade low-passes, AC-coupling high-pass, notch.
#include "multiplexer/biquad.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <iomanip>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <string>

namespace stmarray::mux {
namespace {

constexpr double kFs = 1e5;
constexpr double kPi = std::numbers::pi;

double mag(const std::vector<Biquad>& s, double f) { return std::abs(cascade_response(s, f, kFs)); }

// |H|^2 of the bilinear-mapped Butterworth: 1 / (1 + (tan(pi f/fs) / tan(pi fc/fs))^(2n)).
double butterworth_mag_ref(int n, double fc, double f) {
  const double r = std::tan(kPi * f / kFs) / std::tan(kPi * fc / kFs);
  return 1.0 / std::sqrt(1.0 + std::pow(r, 2.0 * n));
}

TEST(Biquad, ButterworthIsMinus3dBAtCutoffAndMatchesTheMaximallyFlatMagnitude) {
  double worst_cut = 0.0, worst_shape = 0.0;
  for (double fc : {300.0, 700.0, 10e3, 40e3}) {
    for (int n = 1; n <= 8; ++n) {
      const auto s = design_lowpass(LowpassKind::butterworth, n, fc, kFs);
      ASSERT_EQ(s.size(), static_cast<std::size_t>((n + 1) / 2));
      if (n % 2 == 1) {
        EXPECT_EQ(s.back().b2, 0.0);
        EXPECT_EQ(s.back().a2, 0.0);
      }
      const double cut_db = 20.0 * std::log10(mag(s, fc));
      worst_cut = std::max(worst_cut, std::abs(cut_db + 10.0 * std::log10(2.0)));
      EXPECT_NEAR(mag(s, fc), std::sqrt(0.5), 1e-12) << "n=" << n << " fc=" << fc;
      EXPECT_NEAR(mag(s, 0.0), 1.0, 1e-12);
      for (double f = 10.0; f < 0.5 * kFs; f *= 1.37) {
        const double ref = butterworth_mag_ref(n, fc, f);
        worst_shape = std::max(worst_shape, std::abs(mag(s, f) - ref));
        EXPECT_NEAR(mag(s, f), ref, 1e-10 + 1e-9 * ref) << "n=" << n << " fc=" << fc << " f=" << f;
      }
    }
  }
  std::printf("[measured] Butterworth: max ||H(fc)| dB + 3.0103| = %.3g dB; "
              "max |H - H_ref| = %.3g\n",
              worst_cut, worst_shape);
}

TEST(Biquad, LowpassMagnitudeIsMonotoneFromDcToNyquist) {
  for (LowpassKind kind : {LowpassKind::butterworth, LowpassKind::rc_cascade}) {
    for (int n = 1; n <= 8; ++n) {
      const auto s = design_lowpass(kind, n, 300.0, kFs);
      double prev = mag(s, 0.0);
      for (int i = 1; i < 4000; ++i) {
        const double f = 0.5 * kFs * i / 4000.0;
        const double m = mag(s, f);
        // Non-increasing to within rounding: near DC a 300 Hz order-8 design at 100 kHz has
        // denominators ~(1 - p)^2 ~ 4e-4, so double coefficients leave |H| wobbling ~1e-12.
        EXPECT_LE(m, prev + 1e-10) << std::setprecision(17) << m << " > " << prev
                                   << " kind=" << int(kind) << " n=" << n << " f=" << f;
        prev = m;
      }
    }
  }
}

TEST(Biquad, RcCascadeIsNIdenticalFirstOrderSectionsMinus3dBTogether) {
  for (double fc : {300.0, 500.0, 700.0, 20e3}) {
    for (int n = 1; n <= 8; ++n) {
      const auto s = design_lowpass(LowpassKind::rc_cascade, n, fc, kFs);
      ASSERT_EQ(s.size(), static_cast<std::size_t>(n));
      for (const Biquad& q : s) {
        EXPECT_EQ(q.b2, 0.0);
        EXPECT_EQ(q.a2, 0.0);
        EXPECT_EQ(q.b0, s[0].b0);
        EXPECT_EQ(q.a1, s[0].a1);
      }
      EXPECT_NEAR(mag(s, fc), std::sqrt(0.5), 1e-12) << "n=" << n << " fc=" << fc;
      EXPECT_NEAR(mag(s, 0.0), 1.0, 1e-12);
      // Each section is 3.01/n dB down at fc.
      EXPECT_NEAR(20.0 * std::log10(std::abs(s[0].response(fc, kFs))),
                  -10.0 * std::log10(2.0) / n, 1e-10);
    }
  }
  // An RC cascade rolls off later than a Butterworth of the same order: order 8 at 2 kHz offset.
  const double rc = mag(design_lowpass(LowpassKind::rc_cascade, 8, 300.0, kFs), 2000.0);
  const double bw = mag(design_lowpass(LowpassKind::butterworth, 8, 300.0, kFs), 2000.0);
  std::printf("[measured] order 8 at 2 kHz offset, fc 300 Hz: rc_cascade %.2f dB, "
              "butterworth %.2f dB\n",
              20 * std::log10(rc), 20 * std::log10(bw));
  EXPECT_GT(rc, bw);
}

TEST(Biquad, HighpassBlocksDcAndIsMinus3dBAtCutoff) {
  const Biquad q = design_highpass_first_order(20.0, kFs);
  EXPECT_NEAR(std::abs(q.response(0.0, kFs)), 0.0, 1e-15);
  EXPECT_NEAR(std::abs(q.response(20.0, kFs)), std::sqrt(0.5), 1e-12);
  EXPECT_NEAR(std::abs(q.response(0.5 * kFs, kFs)), 1.0, 1e-12);
  // Phase lead at 2 kHz: atan(tan(pi 20/fs) / tan(pi 2000/fs)) ~ 10 mrad.
  const double lead = std::arg(q.response(2000.0, kFs));
  EXPECT_NEAR(lead, std::atan(std::tan(kPi * 20 / kFs) / std::tan(kPi * 2000 / kFs)), 1e-12);
}

TEST(Biquad, NotchHasDepthAtCentreUnitDcAndTheRequestedBandwidth) {
  for (double depth : {20.0, 40.0, 60.0, std::numeric_limits<double>::infinity()}) {
    for (double f0 : {2000.0, 10e3, 45e3}) {
      const double bw = 100.0;
      const Biquad q = design_notch(f0, bw, depth, kFs);
      const double g = std::isinf(depth) ? 0.0 : std::pow(10.0, -depth / 20.0);
      EXPECT_NEAR(std::abs(q.response(f0, kFs)), g, 1e-12 + 1e-9 * g) << f0 << " " << depth;
      EXPECT_NEAR(std::abs(q.response(0.0, kFs)), 1.0, 1e-12);
      EXPECT_NEAR(std::abs(q.response(0.5 * kFs, kFs)), 1.0, 1e-12);
      if (std::isinf(depth)) {
        EXPECT_EQ(q.b0, q.b2);  // zeros exactly on the unit circle
        // -3 dB edges of the band-stop are the band-pass edges: find them by bisection.
        auto edge = [&](double lo, double hi) {
          const bool rising = std::abs(q.response(lo, kFs)) < std::abs(q.response(hi, kFs));
          for (int i = 0; i < 200; ++i) {
            const double mid = 0.5 * (lo + hi);
            const bool below = std::abs(q.response(mid, kFs)) < std::sqrt(0.5);
            ((below == rising) ? lo : hi) = mid;
          }
          return 0.5 * (lo + hi);
        };
        const double f1 = edge(f0 - 5 * bw, f0);
        const double f2 = edge(f0, f0 + 5 * bw);
        // The design makes the width exact in digital angular frequency.
        EXPECT_NEAR(f2 - f1, bw, 1e-6) << "f0=" << f0;
      }
    }
  }
}

TEST(Biquad, DesignsRejectInvalidArguments) {
  auto msg = [](auto&& fn) {
    try {
      fn();
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no throw");
  };
  EXPECT_NE(msg([] { design_lowpass(LowpassKind::butterworth, 0, 300, kFs); }).find("1..8"),
            std::string::npos);
  EXPECT_NE(msg([] { design_lowpass(LowpassKind::rc_cascade, 9, 300, kFs); }).find("1..8"),
            std::string::npos);
  EXPECT_NE(msg([] { design_lowpass(LowpassKind::butterworth, 4, 50e3, kFs); }).find("Nyquist"),
            std::string::npos);
  EXPECT_THROW(design_lowpass(LowpassKind::butterworth, 4, 60e3, kFs), std::invalid_argument);
  EXPECT_THROW(design_lowpass(LowpassKind::butterworth, 4, 0.0, kFs), std::invalid_argument);
  EXPECT_THROW(design_lowpass(LowpassKind::butterworth, 4, -1.0, kFs), std::invalid_argument);
  EXPECT_THROW(design_lowpass(LowpassKind::butterworth, 4, std::nan(""), kFs),
               std::invalid_argument);
  EXPECT_THROW(design_lowpass(LowpassKind::butterworth, 4, 300, 0.0), std::invalid_argument);
  EXPECT_THROW(design_highpass_first_order(0.0, kFs), std::invalid_argument);
  EXPECT_THROW(design_highpass_first_order(50e3, kFs), std::invalid_argument);
  EXPECT_THROW(design_notch(2000, 100, 0.0, kFs), std::invalid_argument);
  EXPECT_THROW(design_notch(2000, 100, -3.0, kFs), std::invalid_argument);
  EXPECT_THROW(design_notch(2000, 100, std::nan(""), kFs), std::invalid_argument);
  EXPECT_THROW(design_notch(2000, 0.0, 60, kFs), std::invalid_argument);
  EXPECT_THROW(design_notch(2000, 50e3, 60, kFs), std::invalid_argument);
  EXPECT_THROW(design_notch(50e3, 100, 60, kFs), std::invalid_argument);
  EXPECT_THROW(design_notch(0.0, 100, 60, kFs), std::invalid_argument);
}

}  // namespace
}  // namespace stmarray::mux
