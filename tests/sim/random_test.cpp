// Seeded random streams: determinism, N(0,1) moments and tails of the ziggurat, seed derivation.
#include "sim/random.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <bit>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <vector>

namespace stmarray::sim {
namespace {

TEST(Rng, DeterministicPerSeed) {
  Rng a(42), b(42), c(43);
  int same_c = 0;
  for (int k = 0; k < 1000; ++k) {
    const std::uint64_t x = a.next_u64();
    EXPECT_EQ(x, b.next_u64());
    same_c += x == c.next_u64();
  }
  EXPECT_EQ(same_c, 0);
  Rng d(7), e(7);
  std::vector<double> first;
  for (int k = 0; k < 1000; ++k) first.push_back(d.normal());
  for (int k = 0; k < 1000; ++k) EXPECT_EQ(first[k], e.normal());
  d.seed(7);  // re-seeding restarts the stream
  for (int k = 0; k < 1000; ++k) EXPECT_EQ(first[k], d.normal());
  Rng zero(0);  // seed 0 is a valid seed, not a stuck generator
  EXPECT_NE(zero.next_u64(), zero.next_u64());
}

TEST(Rng, UniformInUnitInterval) {
  Rng r(1);
  const int n = 1 << 20;
  double sum = 0, mn = 1, mx = 0;
  for (int k = 0; k < n; ++k) {
    const double u = r.uniform();
    sum += u;
    mn = std::min(mn, u);
    mx = std::max(mx, u);
  }
  EXPECT_GE(mn, 0.0);
  EXPECT_LT(mx, 1.0);
  EXPECT_NEAR(sum / n, 0.5, 5 * std::sqrt(1.0 / 12 / n));
}

TEST(Rng, NormalMomentsAndTails) {
  Rng r(2024);
  const int n = 1 << 22;
  double m1 = 0, m2 = 0, m3 = 0, m4 = 0;
  long beyond1 = 0, beyond2 = 0, beyond3 = 0, beyond_r = 0, beyond4 = 0;
  for (int k = 0; k < n; ++k) {
    const double x = r.normal();
    m1 += x;
    m2 += x * x;
    m3 += x * x * x;
    m4 += x * x * x * x;
    const double ax = std::abs(x);
    beyond1 += ax > 1.0;
    beyond2 += ax > 2.0;
    beyond3 += ax > 3.0;
    beyond_r += ax > 3.6541528853610088;  // the ziggurat's tail region
    beyond4 += ax > 4.0;
  }
  m1 /= n;
  m2 /= n;
  m3 /= n;
  m4 /= n;
  std::printf("[measured] N(0,1) over 2^22 draws: mean %.5f var %.5f skew %.5f kurtosis %.5f\n", m1,
              m2, m3, m4);
  EXPECT_NEAR(m1, 0.0, 5 * std::sqrt(1.0 / n));
  EXPECT_NEAR(m2, 1.0, 5 * std::sqrt(2.0 / n));
  EXPECT_NEAR(m3, 0.0, 5 * std::sqrt(15.0 / n));
  EXPECT_NEAR(m4, 3.0, 5 * std::sqrt(96.0 / n));
  const auto check_tail = [&](long count, double threshold) {
    const double p = std::erfc(threshold / std::sqrt(2.0));
    const double expect = p * n, sd = std::sqrt(n * p * (1 - p));
    std::printf("[measured] P(|x| > %.4f): %ld draws, expected %.1f +- %.1f\n", threshold, count,
                expect, sd);
    EXPECT_NEAR(static_cast<double>(count), expect, 5 * sd) << threshold;
  };
  check_tail(beyond1, 1.0);
  check_tail(beyond2, 2.0);
  check_tail(beyond3, 3.0);
  check_tail(beyond_r, 3.6541528853610088);
  check_tail(beyond4, 4.0);
}

TEST(Rng, NormalKolmogorovSmirnov) {
  Rng r(99);
  const int n = 1 << 17;
  std::vector<double> x(n);
  for (auto& v : x) v = r.normal();
  std::sort(x.begin(), x.end());
  double d = 0;
  for (int k = 0; k < n; ++k) {
    const double cdf = 0.5 * std::erfc(-x[k] / std::sqrt(2.0));
    d = std::max({d, cdf - static_cast<double>(k) / n, static_cast<double>(k + 1) / n - cdf});
  }
  std::printf("[measured] KS statistic sqrt(n) D = %.3f (1%% critical 1.63)\n", d * std::sqrt(n));
  EXPECT_LT(d * std::sqrt(n), 1.63);
}

TEST(Rng, NormalSpeed) {
  Rng r(5);
  const int n = 10'000'000;
  double acc = 0;
  const auto t0 = std::chrono::steady_clock::now();
  for (int k = 0; k < n; ++k) acc += r.normal();
  const double ns =
      std::chrono::duration<double, std::nano>(std::chrono::steady_clock::now() - t0).count() / n;
  std::printf("[measured] normal(): %.2f ns per draw (sum %.1f)\n", ns, acc);
  EXPECT_LT(ns, 200.0);  // loose: only catches a pathological slowdown on a shared machine
}

TEST(DeriveSeed, DistinctAcrossStreamsAndBases) {
  std::vector<std::uint64_t> seeds;
  for (std::uint64_t base = 0; base < 64; ++base)
    for (std::uint64_t stream = 0; stream < 4096; ++stream)
      seeds.push_back(derive_seed(base, stream));
  std::sort(seeds.begin(), seeds.end());
  EXPECT_EQ(std::adjacent_find(seeds.begin(), seeds.end()), seeds.end());
  EXPECT_NE(derive_seed(1, 2), derive_seed(2, 1));
  EXPECT_EQ(derive_seed(5, 9), derive_seed(5, 9));
}

TEST(DeriveSeed, Avalanche) {
  // Flipping any single input bit flips each output bit with probability ~1/2.
  Rng r(3);
  const int trials = 2000;
  double total = 0;
  std::vector<int> per_bit(64, 0);
  for (int t = 0; t < trials; ++t) {
    const std::uint64_t base = r.next_u64(), stream = r.next_u64() & 0xFFFF;  // small stream ids
    const int bit = static_cast<int>(r.next_u64() % 64);
    const bool flip_base = (t & 1) != 0;
    const std::uint64_t a = derive_seed(base, stream);
    const std::uint64_t b = flip_base ? derive_seed(base ^ (1ULL << bit), stream)
                                      : derive_seed(base, stream ^ (1ULL << bit));
    const std::uint64_t diff = a ^ b;
    total += std::popcount(diff);
    for (int k = 0; k < 64; ++k) per_bit[k] += (diff >> k) & 1;
  }
  const double mean = total / trials;
  std::printf("[measured] derive_seed avalanche: %.2f of 64 bits flip on a 1-bit input change\n",
              mean);
  EXPECT_NEAR(mean, 32.0, 0.5);
  for (int k = 0; k < 64; ++k)
    EXPECT_NEAR(per_bit[k] / static_cast<double>(trials), 0.5, 0.05) << "output bit " << k;
}

TEST(DeriveSeed, NeighbouringStreamsUncorrelated) {
  const int n = 1 << 18;
  for (std::uint64_t s = 0; s < 4; ++s) {
    Rng a(derive_seed(11, s)), b(derive_seed(11, s + 1));
    double sab = 0, lag = 0, prev = 0;
    for (int k = 0; k < n; ++k) {
      const double x = a.normal(), y = b.normal();
      sab += x * y;
      lag += x * prev;
      prev = x;
    }
    EXPECT_NEAR(sab / n, 0.0, 5 / std::sqrt(n)) << "streams " << s << ", " << s + 1;
    EXPECT_NEAR(lag / n, 0.0, 5 / std::sqrt(n)) << "lag-1 in stream " << s;
  }
}

}  // namespace
}  // namespace stmarray::sim

// RngBank stream k draws exactly what an Rng with the same seed draws, bit for bit, including
// the draws that leave their layer's core (rejection and tail paths), in vectorised ranges of
// any alignment, with and without an activity mask.
TEST(RngBank, StreamsMatchScalarRngBitForBit) {
  constexpr std::int64_t kStreams = 37;  // odd: vector bodies plus scalar remainders
  stmarray::sim::RngBank bank(kStreams);
  std::vector<stmarray::sim::Rng> ref;
  for (std::int64_t k = 0; k < kStreams; ++k) {
    const std::uint64_t seed = stmarray::sim::derive_seed(99, static_cast<std::uint64_t>(k));
    bank.seed(k, seed);
    ref.emplace_back(seed);
  }
  std::vector<double> out(kStreams);
  std::vector<std::uint8_t> active(kStreams);
  std::int64_t compared = 0, beyond_core = 0;
  for (int step = 0; step < 4000; ++step) {
    // Ranges of varying start and length; every third step masked.
    const std::int64_t b = step % 5, e = kStreams - (step % 3);
    const bool masked = step % 3 == 0;
    for (std::int64_t k = 0; k < kStreams; ++k) active[static_cast<std::size_t>(k)] = (k + step) % 4 != 0;
    bank.normal(out.data(), b, e, masked ? active.data() : nullptr);
    for (std::int64_t k = b; k < e; ++k) {
      const auto i = static_cast<std::size_t>(k);
      if (masked && !active[i]) {
        EXPECT_EQ(out[i], 0.0);
        continue;
      }
      const double want = ref[i].normal();
      ASSERT_EQ(std::bit_cast<std::uint64_t>(out[i]), std::bit_cast<std::uint64_t>(want))
          << "stream " << k << " step " << step;
      ++compared;
      beyond_core += std::abs(want) > 3.0 ? 1 : 0;
    }
  }
  EXPECT_GT(compared, 100000);
  EXPECT_GT(beyond_core, 50);  // the tails were exercised
  // Streams that were never drawn from (outside every range) still match.
  for (std::int64_t k = 0; k < kStreams; ++k) {
    const auto i = static_cast<std::size_t>(k);
    EXPECT_EQ(bank.normal(k), ref[i].normal()) << "stream " << k;
    stmarray::sim::Rng copy = bank.stream(k);
    EXPECT_EQ(copy.next_u64(), ref[i].next_u64());
  }
}

// TPDF dither: u1 - u2 from one draw's two halves, per stream as a scalar Rng would give it,
// triangular on (-1, 1): mean 0, variance 1/6, density 1 - |x|.
TEST(RngBank, TriangularIsTheDifferenceOfTheDrawsHalvesWithTriangularMoments) {
  constexpr std::int64_t kStreams = 21;
  stmarray::sim::RngBank bank(kStreams);
  std::vector<stmarray::sim::Rng> ref;
  for (std::int64_t k = 0; k < kStreams; ++k) {
    const std::uint64_t seed = stmarray::sim::derive_seed(7, static_cast<std::uint64_t>(k));
    bank.seed(k, seed);
    ref.emplace_back(seed);
  }
  std::vector<double> out(kStreams);
  double sum = 0.0, sum2 = 0.0, inner = 0.0;
  std::int64_t n = 0;
  for (int step = 0; step < 20000; ++step) {
    const std::int64_t b = step % 3, e = kStreams - (step % 2);
    bank.triangular(out.data(), b, e);
    for (std::int64_t k = b; k < e; ++k) {
      const auto i = static_cast<std::size_t>(k);
      const std::uint64_t u = ref[i].next_u64();
      const double want = (static_cast<double>(u >> 32) - static_cast<double>(u & 0xFFFFFFFFu)) * 0x1.0p-32;
      ASSERT_EQ(out[i], want) << "stream " << k << " step " << step;
      ASSERT_GT(out[i], -1.0);
      ASSERT_LT(out[i], 1.0);
      sum += out[i];
      sum2 += out[i] * out[i];
      inner += std::abs(out[i]) < 0.5 ? 1.0 : 0.0;
      ++n;
    }
  }
  EXPECT_NEAR(sum / n, 0.0, 0.005);
  EXPECT_NEAR(sum2 / n, 1.0 / 6.0, 0.002);
  EXPECT_NEAR(inner / n, 0.75, 0.004);  // P(|x| < 1/2) = 3/4 for the triangle (1/2 if uniform)
}
