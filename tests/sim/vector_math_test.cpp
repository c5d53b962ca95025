// sim::vexp / sim::vlog: accuracy against the C library, edge cases, and that a value computed
// inside a vectorised loop is bit-identical to the same value computed on its own.
#include <gtest/gtest.h>

#include <bit>
#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <vector>

#include "sim/vector_math.hpp"

namespace {

using stmarray::sim::vexp;
using stmarray::sim::vlog;

std::int64_t ulp_distance(double a, double b) {
  const auto ia = std::bit_cast<std::int64_t>(a), ib = std::bit_cast<std::int64_t>(b);
  return ia > ib ? ia - ib : ib - ia;
}

// Out of line and opaque to the vectoriser: one value at a time.
[[gnu::noinline]] double exp_one(double x) { return vexp(x); }
[[gnu::noinline]] double log_one(double x) { return vlog(x); }

TEST(VectorMath, ExpWithinTwoUlpOverItsRange) {
  std::mt19937_64 g(11);
  std::uniform_real_distribution<double> wide(-708.0, 709.0), narrow(-1.0, 1.0);
  std::int64_t worst = 0;
  for (int i = 0; i < 400000; ++i) {
    const double x = (i % 2) ? wide(g) : narrow(g);
    worst = std::max(worst, ulp_distance(vexp(x), std::exp(x)));
  }
  EXPECT_LE(worst, 2);
  EXPECT_EQ(vexp(0.0), 1.0);
  EXPECT_EQ(vexp(-0.0), 1.0);
}

TEST(VectorMath, ExpEdgeCases) {
  EXPECT_EQ(vexp(-708.5), 0.0);  // below the range: no subnormals
  EXPECT_EQ(vexp(-1e300), 0.0);
  EXPECT_EQ(vexp(-std::numeric_limits<double>::infinity()), 0.0);
  EXPECT_TRUE(std::isinf(vexp(709.5)));
  EXPECT_TRUE(std::isinf(vexp(std::numeric_limits<double>::infinity())));
  EXPECT_TRUE(std::isnan(vexp(std::numeric_limits<double>::quiet_NaN())));
  EXPECT_LE(ulp_distance(vexp(-708.0), std::exp(-708.0)), 2);
  EXPECT_LE(ulp_distance(vexp(709.0), std::exp(709.0)), 2);
}

TEST(VectorMath, LogWithinTwoUlpForPositiveNormals) {
  std::mt19937_64 g(12);
  std::uniform_real_distribution<double> mant(0.5, 2.0), expo(-700.0, 700.0);
  std::int64_t worst = 0;
  for (int i = 0; i < 400000; ++i) {
    const double x = (i % 2) ? mant(g) : std::exp(expo(g));
    worst = std::max(worst, ulp_distance(vlog(x), std::log(x)));
  }
  EXPECT_LE(worst, 2);
  EXPECT_EQ(vlog(1.0), 0.0);
  const double tiny = std::numeric_limits<double>::min(), huge = std::numeric_limits<double>::max();
  EXPECT_LE(ulp_distance(vlog(tiny), std::log(tiny)), 2);
  EXPECT_LE(ulp_distance(vlog(huge), std::log(huge)), 2);
  // Exact powers of two and the split point sqrt(1/2) on both sides.
  for (int e = -1000; e <= 1000; e += 37) {
    const double x = std::ldexp(1.0, e);
    EXPECT_LE(ulp_distance(vlog(x), std::log(x)), 2) << "2^" << e;
  }
  const double s = std::sqrt(0.5);
  for (double x : {std::nextafter(s, 0.0), s, std::nextafter(s, 1.0)})
    EXPECT_LE(ulp_distance(vlog(x), std::log(x)), 2);
}

TEST(VectorMath, PacketAndScalarGiveTheSameBits) {
  // 1003 values: vectorised loop bodies plus a scalar remainder, compared with one-at-a-time.
  std::mt19937_64 g(13);
  std::uniform_real_distribution<double> d(-700.0, 700.0);
  std::vector<double> x(1003), e(1003), l(1003);
  for (auto& v : x) v = d(g);
  for (std::size_t i = 0; i < x.size(); ++i) e[i] = vexp(x[i]);
  for (std::size_t i = 0; i < x.size(); ++i) l[i] = vlog(std::abs(x[i]) + 1e-3);
  for (std::size_t i = 0; i < x.size(); ++i) {
    ASSERT_EQ(std::bit_cast<std::uint64_t>(e[i]), std::bit_cast<std::uint64_t>(exp_one(x[i]))) << i;
    ASSERT_EQ(std::bit_cast<std::uint64_t>(l[i]),
              std::bit_cast<std::uint64_t>(log_one(std::abs(x[i]) + 1e-3)))
        << i;
  }
}

}  // namespace
