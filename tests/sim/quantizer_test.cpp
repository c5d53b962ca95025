#include "sim/quantizer.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <limits>
#include <stdexcept>

#include "sim/random.hpp"

namespace stmarray::sim {
namespace {

TEST(Quantizer, LsbOf20BitsOn10V) {
  Quantizer q;
  q.validate();
  std::printf("[measured] 20-bit +-10 V LSB: %.10g V\n", q.lsb_V());
  EXPECT_DOUBLE_EQ(q.lsb_V(), 20.0 / 1048576.0);
  EXPECT_NEAR(q.lsb_V(), 19.073e-6, 1e-9);
}

TEST(Quantizer, RoundsToNearestCode) {
  Quantizer q;
  const double lsb = q.lsb_V();
  for (long k : {-524288L, -1000L, -1L, 0L, 1L, 12345L, 524286L}) {
    EXPECT_DOUBLE_EQ(q.quantize(k * lsb), k * lsb);
    EXPECT_DOUBLE_EQ(q.quantize((k + 0.49) * lsb), k * lsb) << k;
    EXPECT_DOUBLE_EQ(q.quantize((k + 0.51) * lsb), (k + 1) * lsb) << k;
  }
  // Error bounded by lsb/2 and uniform: variance lsb^2/12.
  Rng r(1);
  const int n = 200000;
  double worst = 0, var = 0;
  for (int k = 0; k < n; ++k) {
    const double v = (2 * r.uniform() - 1) * 9.0;
    const double e = q.quantize(v) - v;
    worst = std::max(worst, std::abs(e));
    var += e * e / n;
  }
  std::printf("[measured] quantisation error variance / (lsb^2/12) = %.4f, worst |e|/lsb = %.4f\n",
              var / (lsb * lsb / 12), worst / lsb);
  EXPECT_LE(worst, 0.5 * lsb * (1 + 1e-9));
  EXPECT_NEAR(var / (lsb * lsb / 12), 1.0, 0.02);
}

TEST(Quantizer, ClipsAtRailsAndMapsNaNToZero) {
  Quantizer q;
  const double top = 10.0 - q.lsb_V();
  EXPECT_DOUBLE_EQ(q.quantize(10.0), top);
  EXPECT_DOUBLE_EQ(q.quantize(12.0), top);
  EXPECT_DOUBLE_EQ(q.quantize(1e300), top);
  EXPECT_DOUBLE_EQ(q.quantize(std::numeric_limits<double>::infinity()), top);
  EXPECT_DOUBLE_EQ(q.quantize(-10.0), -10.0);
  EXPECT_DOUBLE_EQ(q.quantize(-1e300), -10.0);
  EXPECT_DOUBLE_EQ(q.quantize(-std::numeric_limits<double>::infinity()), -10.0);
  EXPECT_EQ(q.quantize(std::nan("")), 0.0);
  EXPECT_TRUE(q.saturates(10.0));
  EXPECT_TRUE(q.saturates(top));
  EXPECT_TRUE(q.saturates(-10.0));
  EXPECT_TRUE(q.saturates(-11.0));
  EXPECT_FALSE(q.saturates(9.9999));
  EXPECT_FALSE(q.saturates(-9.9999));
  EXPECT_FALSE(q.saturates(std::nan("")));
  Quantizer small{4, 1.0};  // 16 codes of 0.125 V: -1 .. 0.875
  EXPECT_DOUBLE_EQ(small.lsb_V(), 0.125);
  EXPECT_DOUBLE_EQ(small.quantize(0.9), 0.875);
  EXPECT_DOUBLE_EQ(small.quantize(0.3), 0.25);
}

TEST(Quantizer, ValidateRejectsBadConfig) {
  EXPECT_THROW((Quantizer{0, 10.0}.validate()), std::invalid_argument);
  EXPECT_THROW((Quantizer{53, 10.0}.validate()), std::invalid_argument);
  EXPECT_THROW((Quantizer{20, 0.0}.validate()), std::invalid_argument);
  EXPECT_THROW((Quantizer{20, std::nan("")}.validate()), std::invalid_argument);
  EXPECT_NO_THROW((Quantizer{16, 5.0}.validate()));
}

}  // namespace
}  // namespace stmarray::sim
