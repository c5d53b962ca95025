#include "sim/random.hpp"

#include <bit>
#include <cmath>

namespace stmarray::sim {

namespace {

constexpr std::uint64_t kGolden = 0x9E3779B97F4A7C15ULL;

// splitmix64 finaliser (Stafford variant 13): a bijection on 64-bit words with full avalanche.
inline std::uint64_t mix64(std::uint64_t z) noexcept {
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

inline std::uint64_t rotl(std::uint64_t x, int k) noexcept { return (x << k) | (x >> (64 - k)); }

// Ziggurat for the half-normal f(x) = exp(-x^2/2) with 256 layers of equal area v (Marsaglia &
// Tsang 2000). x_[0] = v / f(r) is the virtual width of the base layer (rectangle plus tail),
// x_[1] = r, x_[256] = 0. Layer i is accepted outright when x < x_[i+1]; otherwise the exact
// rejection test against f, or the exact tail method for the base layer, makes the draw exact.
struct Ziggurat {
  static constexpr int kLayers = 256;
  static constexpr double kR = 3.6541528853610088;  // right edge of the base layer
  double x[kLayers + 1];
  double f[kLayers + 1];

  Ziggurat() noexcept {
    const double fr = std::exp(-0.5 * kR * kR);
    // Area of one layer: rectangle r * f(r) plus the tail integral of f beyond r.
    const double v =
        kR * fr + std::sqrt(0.5 * 3.14159265358979323846) * std::erfc(kR / std::sqrt(2.0));
    x[0] = v / fr;
    x[1] = kR;
    for (int i = 1; i < kLayers - 1; ++i)
      x[i + 1] = std::sqrt(-2.0 * std::log(v / x[i] + std::exp(-0.5 * x[i] * x[i])));
    x[kLayers] = 0.0;
    for (int i = 0; i <= kLayers; ++i) f[i] = std::exp(-0.5 * x[i] * x[i]);
  }
};

const Ziggurat& ziggurat() noexcept {
  static const Ziggurat z;
  return z;
}

}  // namespace

std::uint64_t derive_seed(std::uint64_t base, std::uint64_t stream) noexcept {
  // Two independent bijective mixes combined and mixed again: for a fixed base, distinct streams
  // give distinct seeds (the map stream -> seed is a bijection), and every input bit affects every
  // output bit.
  const std::uint64_t a = mix64(base ^ 0x243F6A8885A308D3ULL);
  const std::uint64_t b = mix64(stream + 0x13198A2E03707344ULL);
  return mix64(a + b * kGolden);
}

Rng::Rng(std::uint64_t seed) noexcept { this->seed(seed); }

void Rng::seed(std::uint64_t seed) noexcept {
  std::uint64_t x = seed;
  for (auto& s : s_) {
    x += kGolden;
    s = mix64(x);
  }
  if ((s_[0] | s_[1] | s_[2] | s_[3]) == 0) s_[0] = 1;  // the all-zero state is a fixed point
}

std::uint64_t Rng::next_u64() noexcept {
  // xoshiro256++ (Blackman & Vigna 2019).
  const std::uint64_t result = rotl(s_[0] + s_[3], 23) + s_[0];
  const std::uint64_t t = s_[1] << 17;
  s_[2] ^= s_[0];
  s_[3] ^= s_[1];
  s_[1] ^= s_[2];
  s_[0] ^= s_[3];
  s_[2] ^= t;
  s_[3] = rotl(s_[3], 45);
  return result;
}

// The top 53 bits fit a signed 64-bit integer, whose conversion to double is one instruction
// (unsigned 64-bit conversion is several on x86-64).
inline double top53(std::uint64_t u) noexcept {
  return static_cast<double>(static_cast<std::int64_t>(u >> 11)) * 0x1.0p-53;
}

double Rng::uniform() noexcept { return top53(next_u64()); }

double Rng::normal() noexcept {
  const Ziggurat& z = ziggurat();
  for (;;) {
    const std::uint64_t u = next_u64();
    const int i = static_cast<int>(u & 0xFF);      // layer: low 8 bits
    const std::uint64_t sign = (u & 0x100) << 55;  // sign: bit 8 -> bit 63
    const double x = top53(u) * z.x[i];            // 53 high bits
    // Branch-free sign: a random sign is a 50 % misprediction as a branch.
    const auto with_sign = [sign](double v) {
      return std::bit_cast<double>(std::bit_cast<std::uint64_t>(v) ^ sign);
    };
    if (x < z.x[i + 1]) return with_sign(x);  // inside the layer's core: ~98.8 %
    if (i == 0) {
      // Tail beyond r (Marsaglia 1964): x = r + a with a ~ Exp(r), accepted with exp(-a^2/2).
      for (;;) {
        const double a = -std::log1p(-uniform()) / Ziggurat::kR;
        const double b = -std::log1p(-uniform());
        if (2.0 * b > a * a) return with_sign(Ziggurat::kR + a);
      }
    }
    const double y = z.f[i] + uniform() * (z.f[i + 1] - z.f[i]);
    if (y < std::exp(-0.5 * x * x)) return with_sign(x);
  }
}

}  // namespace stmarray::sim
