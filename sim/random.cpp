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

detail::ZigguratTables build_ziggurat() noexcept {
  using Z = detail::ZigguratTables;
  Z z{};
  const double fr = std::exp(-0.5 * Z::kR * Z::kR);
  // Area of one layer: rectangle r * f(r) plus the tail integral of f beyond r.
  const double v =
      Z::kR * fr + std::sqrt(0.5 * 3.14159265358979323846) * std::erfc(Z::kR / std::sqrt(2.0));
  z.x[0] = v / fr;
  z.x[1] = Z::kR;
  for (int i = 1; i < Z::kLayers - 1; ++i)
    z.x[i + 1] = std::sqrt(-2.0 * std::log(v / z.x[i] + std::exp(-0.5 * z.x[i] * z.x[i])));
  z.x[Z::kLayers] = 0.0;
  for (int i = 0; i <= Z::kLayers; ++i) z.f[i] = std::exp(-0.5 * z.x[i] * z.x[i]);
  return z;
}

}  // namespace

namespace detail {
const ZigguratTables kZiggurat = build_ziggurat();
}  // namespace detail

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

double Rng::normal_rejected(std::uint64_t u) noexcept {
  // Layer i's draw fell outside its core: the exact rejection test against f, or the exact tail
  // method for the base layer; a rejected draw starts over with a fresh one.
  const detail::ZigguratTables& z = detail::kZiggurat;
  for (;;) {
    const int i = static_cast<int>(u & 0xFF);
    const double x = top53(u) * z.x[i];
    if (x < z.x[i + 1]) return with_sign(x, u);
    if (i == 0) {
      // Tail beyond r (Marsaglia 1964): x = r + a with a ~ Exp(r), accepted with exp(-a^2/2).
      for (;;) {
        const double a = -std::log1p(-uniform()) / detail::ZigguratTables::kR;
        const double b = -std::log1p(-uniform());
        if (2.0 * b > a * a) return with_sign(detail::ZigguratTables::kR + a, u);
      }
    }
    const double y = z.f[i] + uniform() * (z.f[i + 1] - z.f[i]);
    if (y < std::exp(-0.5 * x * x)) return with_sign(x, u);
    u = next_u64();
  }
}

}  // namespace stmarray::sim
