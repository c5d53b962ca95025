#include "sim/noise.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <complex>
#include <cstdio>
#include <vector>

#include "sim/random.hpp"
#include "sim/units.hpp"

namespace stmarray::sim {
namespace {

TEST(Noise, WhiteNoiseSigmaIsSqrtSFsOver2) {
  const double density = 4e-15;  // preamp input noise, A/rtHz
  const double s = white_noise_sigma(density * density, 1e5);
  std::printf("[measured] 4 fA/rtHz at 100 kHz: sigma = %.5g A\n", s);
  EXPECT_NEAR(s, 4e-15 * std::sqrt(5e4), 1e-27);
  EXPECT_NEAR(s, 8.944e-13, 1e-16);
  EXPECT_EQ(white_noise_sigma(-1.0, 1e5), 0.0);
  EXPECT_EQ(white_noise_sigma(1.0, -1e5), 0.0);
}

TEST(Noise, ShotNoiseSigmaIsSqrtEIFs) {
  const double i = 1e-9, fs = 1e5;
  const double s = shot_noise_sigma_A(i, fs);
  std::printf("[measured] shot noise of 1 nA at 100 kHz: sigma = %.5g A\n", s);
  EXPECT_NEAR(s, std::sqrt(kElementaryCharge_C * i * fs), 1e-25);
  EXPECT_NEAR(s, 4.0027e-12, 1e-16);
  EXPECT_EQ(shot_noise_sigma_A(-i, fs), s);  // negative bias: same noise
  EXPECT_EQ(shot_noise_sigma_A(0.0, fs), 0.0);
  EXPECT_DOUBLE_EQ(shot_noise_sigma_A(4 * i, fs), 2 * s);  // sqrt(i) law
}

TEST(Noise, SampledSequenceHasTheOneSidedPsd) {
  // White samples with sigma = sqrt(S fs / 2): the averaged periodogram, one-sided, gives S.
  const double i = 0.5e-9, fs = 1e5, S = 2 * kElementaryCharge_C * i;
  const double sigma = shot_noise_sigma_A(i, fs);
  Rng r(8);
  const int seg = 256, n_seg = 1024;
  double psd = 0;
  int count = 0;
  std::vector<double> x(seg);
  std::vector<std::complex<double>> twiddle(seg);
  for (int k = 0; k < seg; ++k) twiddle[k] = std::polar(1.0, -kTwoPi * k / seg);
  for (int s = 0; s < n_seg; ++s) {
    for (auto& v : x) v = sigma * r.normal();
    for (int bin = 3; bin < seg / 2; bin += 4) {
      std::complex<double> X = 0;
      for (int k = 0; k < seg; ++k) X += x[k] * twiddle[(bin * k) % seg];
      psd += 2.0 * std::norm(X) / (fs * seg);
      ++count;
    }
  }
  psd /= count;
  std::printf("[measured] periodogram PSD / (2 e i) = %.4f\n", psd / S);
  EXPECT_NEAR(psd / S, 1.0, 0.03);
}

}  // namespace
}  // namespace stmarray::sim
