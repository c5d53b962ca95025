// Tunnelling junction: decay length, contact clamp, inverses, and the Bessel structure of the
// current under sinusoidal gap modulation (PHYSICS.md validation targets 1-3).
#include "sim/junction.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <limits>
#include <stdexcept>

#include "sim/units.hpp"

namespace stmarray::sim {
namespace {

constexpr double kSigma = 77.5e-6;
constexpr double kBias = -2.5;

TEST(Junction, TwoKappaIs10p25SqrtPhiPerNm) {
  EXPECT_NEAR(Junction::two_kappa_per_nm(2.0), 10.25 * std::sqrt(2.0), 1e-12);
  EXPECT_NEAR(Junction::two_kappa_per_nm(4.0), 20.5, 1e-12);
  EXPECT_EQ(Junction::two_kappa_per_nm(-1.0), 0.0);
  EXPECT_EQ(Junction::two_kappa_per_nm(std::nan("")), 0.0);
}

TEST(Junction, OneDecadePer0p159nmAt2eV) {
  // Measured from the current law itself: ratio of currents 0.1 nm apart.
  const double i1 = Junction::current_A(1.0, 2.0, kSigma, kBias);
  const double i2 = Junction::current_A(1.1, 2.0, kSigma, kBias);
  const double decade_nm = 0.1 * std::log(10.0) / std::log(i1 / i2);
  std::printf(
      "[measured] decade length at phi=2 eV: %.6f nm (0.159 nominal, ln10/(10.25 sqrt2) = %.6f)\n",
      decade_nm, std::log(10.0) / (10.25 * std::sqrt(2.0)));
  EXPECT_NEAR(decade_nm / 0.159, 1.0, 0.005);
  EXPECT_NEAR(decade_nm, std::log(10.0) / (10.25 * std::sqrt(2.0)), 1e-12);
  // Negative sample bias gives negative current.
  EXPECT_LT(i1, 0.0);
}

TEST(Junction, ContactClampsAtSigmaVbAndNeverNaN) {
  const double contact = kSigma * kBias;
  for (double gap : {0.0, -0.3, -1e300, -std::numeric_limits<double>::infinity(), std::nan("")}) {
    const double i = Junction::current_A(gap, 2.0, kSigma, kBias);
    EXPECT_TRUE(std::isfinite(i)) << "gap " << gap;
    EXPECT_DOUBLE_EQ(i, contact) << "gap " << gap;
  }
  EXPECT_EQ(Junction::current_A(std::numeric_limits<double>::infinity(), 2.0, kSigma, kBias), 0.0);
  EXPECT_EQ(Junction::current_A(1e300, 2.0, kSigma, kBias), 0.0);
  // No barrier (or a broken one): no decay, but still finite.
  for (double phi : {0.0, -2.0, std::nan(""), std::numeric_limits<double>::infinity()}) {
    for (double gap : {0.0, 1.0, std::numeric_limits<double>::infinity()}) {
      const double i = Junction::current_A(gap, phi, kSigma, kBias);
      EXPECT_TRUE(std::isfinite(i)) << "phi " << phi << " gap " << gap;
    }
  }
  EXPECT_DOUBLE_EQ(Junction::current_A(5.0, 0.0, kSigma, kBias), contact);
}

TEST(Junction, BatchMatchesScalar) {
  const Eigen::Index n = 17;
  Eigen::ArrayXd gap = Eigen::ArrayXd::LinSpaced(n, -0.5, 2.0);
  Eigen::ArrayXd phi = Eigen::ArrayXd::LinSpaced(n, 0.5, 4.5);
  Eigen::ArrayXd sigma = Eigen::ArrayXd::Constant(n, kSigma);
  Eigen::ArrayXd bias = Eigen::ArrayXd::LinSpaced(n, -3.0, 3.0);
  gap[3] = std::nan("");
  Eigen::ArrayXd out(n);
  Junction::current_A(gap, phi, sigma, bias, out);
  for (Eigen::Index k = 0; k < n; ++k)
    EXPECT_EQ(out[k], Junction::current_A(gap[k], phi[k], sigma[k], bias[k])) << k;
}

TEST(Junction, GapForCurrentRoundTrip) {
  double worst = 0.0;
  for (double phi : {1.0, 2.0, 4.5})
    for (double bias : {-2.5, 0.1, 4.0})
      for (double gap : {0.0, 0.05, 0.5, 0.8, 1.5, 3.0}) {
        const double i = Junction::current_A(gap, phi, kSigma, bias);
        const double back = Junction::gap_for_current_nm(i, phi, kSigma, bias);
        worst = std::max(worst, std::abs(back - gap));
      }
  std::printf("[measured] gap_for_current round trip worst error: %.3g nm\n", worst);
  EXPECT_LT(worst, 1e-12);
  EXPECT_THROW(Junction::gap_for_current_nm(0.0, 2.0, kSigma, kBias), std::invalid_argument);
  EXPECT_THROW(Junction::gap_for_current_nm(1.0, 2.0, kSigma, kBias), std::invalid_argument);
  EXPECT_THROW(Junction::gap_for_current_nm(1e-9, 0.0, kSigma, kBias), std::invalid_argument);
  EXPECT_THROW(Junction::gap_for_current_nm(1e-9, 2.0, kSigma, 0.0), std::invalid_argument);
}

TEST(Junction, BarrierFromDidzRoundTrip) {
  // di/dz of the law (z toward the sample shrinks the gap): didz = 2 kappa i, per metre.
  double worst = 0.0;
  for (double phi : {0.5, 1.0, 2.0, 4.5}) {
    const double i = Junction::current_A(0.7, phi, kSigma, kBias);
    const double didz_A_per_m = Junction::two_kappa_per_nm(phi) * 1e9 * i;
    const double back = Junction::barrier_from_didz_eV(didz_A_per_m, i);
    worst = std::max(worst, std::abs(back / phi - 1.0));
  }
  // 0.952 is 1/1.025^2 = 0.95181 rounded: the round trip is exact to 2e-4.
  std::printf("[measured] barrier_from_didz round trip worst relative error: %.3g\n", worst);
  EXPECT_LT(worst, 3e-4);
  EXPECT_EQ(Junction::barrier_from_didz_eV(1.0, 0.0), 0.0);
  EXPECT_EQ(Junction::barrier_from_didz_eV(std::nan(""), 1e-9), 0.0);
}

// Fourier coefficients of i(t) for delta(t) = delta0 + a sin(theta), from N samples per period
// (the trapezoid rule is spectrally exact for periodic integrands).
struct Harmonics {
  double dc, sin1, cos1, cos2;
};
Harmonics analyse(double delta0, double a, double phi) {
  const int n = 4096;
  Harmonics h{0, 0, 0, 0};
  for (int k = 0; k < n; ++k) {
    const double th = kTwoPi * k / n;
    const double i = Junction::current_A(delta0 + a * std::sin(th), phi, kSigma, kBias);
    h.dc += i / n;
    h.sin1 += 2.0 * i * std::sin(th) / n;
    h.cos1 += 2.0 * i * std::cos(th) / n;
    h.cos2 += 2.0 * i * std::cos(2 * th) / n;
  }
  return h;
}

TEST(Junction, GapModulationGivesBesselHarmonics) {
  const double phi = 2.0, delta0 = 0.8;
  const double x = 0.726;  // 2 kappa a, the paper's operating point
  const double a = x / Junction::two_kappa_per_nm(phi);
  const double i0 = Junction::current_A(delta0, phi, kSigma, kBias);
  const Harmonics h = analyse(delta0, a, phi);
  const double dc_rise = h.dc / i0;
  const double first = std::hypot(h.sin1, h.cos1) / std::abs(i0);
  const double second = std::abs(h.cos2 / i0);
  std::printf(
      "[measured] a = %.5f nm, x = 0.726: DC rise %.9f (I0 %.9f), 1st harmonic %.9f i0 "
      "(2 I1 %.9f; x = %.3f), 2nd %.9f (2 I2 %.9f)\n",
      a, dc_rise, std::cyl_bessel_i(0.0, x), first, 2 * std::cyl_bessel_i(1.0, x), x, second,
      2 * std::cyl_bessel_i(2.0, x));
  EXPECT_NEAR(dc_rise / std::cyl_bessel_i(0.0, x), 1.0, 0.01);
  EXPECT_NEAR(first / (2.0 * std::cyl_bessel_i(1.0, x)), 1.0, 0.01);
  EXPECT_NEAR(second / (2.0 * std::cyl_bessel_i(2.0, x)), 1.0, 0.01);
  // Phase: i = i0 [I0 - 2 I1 sin - 2 I2 cos 2wt ...]; the first harmonic is not x i0.
  EXPECT_LT(h.sin1 / i0, 0.0);
  EXPECT_LT(h.cos2 / i0, 0.0);
  EXPECT_GT(std::abs(first - x), 0.01);
}

TEST(Junction, BarrierRecoveredFromModulationAt0p01nm) {
  const double a = 0.01, delta0 = 0.8;
  double worst = 0.0;
  for (double phi : {1.0, 2.0, 4.5}) {
    const Harmonics h = analyse(delta0, a, phi);
    // What a lock-in reports: the first-harmonic amplitude over the modulation amplitude, and
    // the DC current (which includes the I0(x) rise).
    const double didz_A_per_m = std::hypot(h.sin1, h.cos1) / (a * 1e-9);
    const double est = Junction::barrier_from_didz_eV(didz_A_per_m, h.dc);
    std::printf("[measured] phi %.2f eV from di/dz at a = 0.01 nm: %.5f eV (%.3f %%)\n", phi, est,
                100 * (est / phi - 1));
    worst = std::max(worst, std::abs(est / phi - 1.0));
  }
  EXPECT_LT(worst, 0.03);
}

}  // namespace
}  // namespace stmarray::sim
