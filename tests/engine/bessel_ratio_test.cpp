#include "core/engine/bessel_ratio.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace stmarray::engine {
namespace {

TEST(BesselRatio, SmallModulationLimitAndMonotonicity) {
  EXPECT_NEAR(bessel_ratio(1e-4), 1e-4, 1e-12);           // y ~ x - x^3/8
  EXPECT_NEAR(bessel_ratio(0.1), 0.1 - 0.1 * 0.1 * 0.1 / 8, 1e-6);
  double prev = 0.0;
  for (double x = 0.05; x < 20.0; x += 0.05) {
    const double y = bessel_ratio(x);
    EXPECT_GT(y, prev);
    EXPECT_LT(y, 2.0);
    prev = y;
  }
}

TEST(BesselRatio, InversionRoundTripsOverTheUsefulRange) {
  // From 1 pm of modulation at phi = 1 eV to several nm of tip travel.
  double worst = 0.0;
  for (double x : {1e-3, 0.01, 0.145, 0.726, 1.5, 3.0, 8.0, 15.0})
    worst = std::max(worst, std::abs(invert_bessel_ratio(bessel_ratio(x)) - x) / x);
  EXPECT_LT(worst, 1e-10);
  EXPECT_TRUE(std::isnan(invert_bessel_ratio(0.0)));
  EXPECT_TRUE(std::isnan(invert_bessel_ratio(2.0)));
  EXPECT_TRUE(std::isnan(invert_bessel_ratio(-0.3)));
  EXPECT_TRUE(std::isnan(invert_bessel_ratio(std::nan(""))));
}

}  // namespace
}  // namespace stmarray::engine
