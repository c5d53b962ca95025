// sincos_turns: the polynomial sin/cos in turns used on the surface's hot path.

#include "sim/sincos_turns.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "sim/units.hpp"

namespace stmarray::sim {
namespace {

TEST(SincosTurns, MatchesLibmWithinTwoPartsPerBillion) {
  double err = 0.0;
  for (int i = -20000; i <= 20000; ++i) {
    const double t = i * 0.000731 + 0.1;
    const SinCos sc = sincos_turns(t);
    err = std::max(
        {err, std::abs(sc.sin - std::sin(kTwoPi * t)), std::abs(sc.cos - std::cos(kTwoPi * t))});
  }
  std::printf("sincos_turns: max |error| vs libm %.2g\n", err);
  EXPECT_LT(err, 2e-9);
}

TEST(SincosTurns, ExactAtQuarterTurnsAndPeriodicFarAway) {
  EXPECT_EQ(sincos_turns(0.0).sin, 0.0);
  EXPECT_EQ(sincos_turns(0.0).cos, 1.0);
  EXPECT_EQ(sincos_turns(0.25).sin, 1.0);
  EXPECT_EQ(sincos_turns(-0.5).cos, -1.0);
  // 2.6e5 periods out (1e5 nm / 0.384 nm): same value as near the origin to 1e-10.
  EXPECT_NEAR(sincos_turns(260416.0 + 0.1).cos, sincos_turns(0.1).cos, 1e-10);
}

}  // namespace
}  // namespace stmarray::sim
