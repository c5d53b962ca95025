// Tests for core/stitch/interpolation: Keys cubic weights and sampling.
#include "core/stitch/interpolation.hpp"

#include <gtest/gtest.h>

namespace stmarray::stitch {
namespace {

TEST(Interpolation, CubicWeightsPartitionUnityAndReproduceQuadratics) {
  for (double f = 0; f < 1; f += 0.0625) {
    const CubicWeights w = cubic_weights(f);
    EXPECT_NEAR(w.w[0] + w.w[1] + w.w[2] + w.w[3], 1.0, 1e-6);
    EXPECT_NEAR(w.dw[0] + w.dw[1] + w.dw[2] + w.dw[3], 0.0, 1e-6);
    // linear: Σ w_n·(n−1) = f ; derivative of x is 1
    EXPECT_NEAR(-w.w[0] + w.w[2] + 2 * w.w[3], f, 1e-6);
    EXPECT_NEAR(-w.dw[0] + w.dw[2] + 2 * w.dw[3], 1.0, 1e-5);
    // quadratic: Σ w_n·(n−1)² = f²
    EXPECT_NEAR(w.w[0] + w.w[2] + 4 * w.w[3], f * f, 1e-6);
  }
}

TEST(Interpolation, SamplesQuadraticSurfaceExactly) {
  io::Image im(12, 14);
  for (int r = 0; r < 12; ++r)
    for (int c = 0; c < 14; ++c)
      im(r, c) = static_cast<float>(0.5 * c * c - 0.25 * r * c + 2 * r + 1);
  for (double x : {1.0, 3.3, 7.77, 10.5})
    for (double y : {1.0, 2.25, 8.9}) {
      ASSERT_TRUE(inside_cubic(im, x, y));
      EXPECT_NEAR(sample_cubic(im, x, y), 0.5 * x * x - 0.25 * y * x + 2 * y + 1, 2e-4);
    }
  // bilinear at the border ring is exact on bilinear functions
  EXPECT_NEAR(sample(im, 0.5, 0.0), 0.5 * (im(0, 0) + im(0, 1)), 1e-6);
  EXPECT_FALSE(inside_cubic(im, 0.5, 5));
  EXPECT_FALSE(inside_linear(im, 13.5, 5));
}

}  // namespace
}  // namespace stmarray::stitch
