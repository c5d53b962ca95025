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

namespace {

// One xoshiro256++ step (Rng::next_u64) for streams [begin, end) stored as arrays, the draw
// into uu; with kMasked, streams whose active flag is 0 keep their state.
template <bool kMasked>
void xoshiro_step(std::uint64_t* __restrict s0, std::uint64_t* __restrict s1,
                  std::uint64_t* __restrict s2, std::uint64_t* __restrict s3,
                  std::uint64_t* __restrict uu, const std::uint8_t* __restrict active,
                  std::int64_t begin, std::int64_t end) noexcept {
  for (std::int64_t k = begin; k < end; ++k) {
    const std::uint64_t a = s0[k], b = s1[k], c = s2[k], d = s3[k];
    uu[k] = ((a + d) << 23 | (a + d) >> 41) + a;
    const std::uint64_t c1 = c ^ a;
    const std::uint64_t d1 = d ^ b;
    const std::uint64_t m =
        kMasked ? std::uint64_t{0} - static_cast<std::uint64_t>(active[k] != 0) : ~std::uint64_t{0};
    s0[k] = a ^ (d1 & m);
    s1[k] = b ^ (c1 & m);
    s2[k] = c ^ ((a ^ (b << 17)) & m);
    s3[k] = (d & ~m) | ((d1 << 45 | d1 >> 19) & m);
  }
}

// out[k] = the ziggurat's common-case normal for draw uu[k]; rej[k] = 1 where the draw fell
// outside its layer's core (Rng::normal's first test). Out of line: inlined into its caller
// the loop does not vectorise (GCC 12).
[[gnu::noinline]] void ziggurat_core(const std::uint64_t* __restrict uu, double* __restrict out,
                                    std::uint64_t* __restrict rej, std::int64_t begin,
                                    std::int64_t end) noexcept {
  const detail::ZigguratTables& z = detail::kZiggurat;
  for (std::int64_t k = begin; k < end; ++k) {
    const std::uint64_t u = uu[k];
    const auto i = static_cast<std::int64_t>(u & 0xFF);
    const double x = static_cast<double>(static_cast<std::int64_t>(u >> 11)) * 0x1.0p-53 * z.x[i];
    out[k] = std::bit_cast<double>(std::bit_cast<std::uint64_t>(x) ^ ((u & 0x100) << 55));
    rej[k] = x < z.x[i + 1] ? 0 : 1;
  }
}

}  // namespace

RngBank::RngBank(std::int64_t streams) {
  const auto n = static_cast<std::size_t>(streams > 0 ? streams : 0);
  s0_.assign(n, 0);
  s1_.assign(n, 0);
  s2_.assign(n, 0);
  s3_.assign(n, 0);
  u_.assign(n, 0);
  reject_.assign(n, 0);
  for (std::int64_t k = 0; k < streams; ++k) seed(k, 0);
}

void RngBank::seed(std::int64_t k, std::uint64_t seed) noexcept {
  const Rng r(seed);
  const auto i = static_cast<std::size_t>(k);
  s0_[i] = r.s_[0];
  s1_[i] = r.s_[1];
  s2_[i] = r.s_[2];
  s3_[i] = r.s_[3];
}

Rng RngBank::stream(std::int64_t k) const noexcept {
  const auto i = static_cast<std::size_t>(k);
  Rng r{Rng::Unseeded{}};
  r.s_[0] = s0_[i];
  r.s_[1] = s1_[i];
  r.s_[2] = s2_[i];
  r.s_[3] = s3_[i];
  return r;
}

double RngBank::normal(std::int64_t k) noexcept {
  Rng r = stream(k);
  const double x = r.normal();
  const auto i = static_cast<std::size_t>(k);
  s0_[i] = r.s_[0];
  s1_[i] = r.s_[1];
  s2_[i] = r.s_[2];
  s3_[i] = r.s_[3];
  return x;
}

void RngBank::normal(double* out_, std::int64_t begin, std::int64_t end,
                     const std::uint8_t* active) noexcept {
  double* __restrict out = out_;
  std::uint64_t* __restrict s0 = s0_.data();
  std::uint64_t* __restrict s1 = s1_.data();
  std::uint64_t* __restrict s2 = s2_.data();
  std::uint64_t* __restrict s3 = s3_.data();
  std::uint64_t* __restrict uu = u_.data();
  std::uint64_t* __restrict rej = reject_.data();
  // Pass 1, vectorised: one xoshiro256++ step per stream (as Rng::next_u64); inactive streams
  // compute and keep their old state.
  if (active != nullptr)
    xoshiro_step<true>(s0, s1, s2, s3, uu, active, begin, end);
  else
    xoshiro_step<false>(s0, s1, s2, s3, uu, nullptr, begin, end);
  // Pass 2, vectorised: the ziggurat's common case (as Rng::normal).
  ziggurat_core(uu, out, rej, begin, end);
  if (active != nullptr) {
    for (std::int64_t k = begin; k < end; ++k) {
      out[k] = active[k] ? out[k] : 0.0;
      rej[k] = active[k] ? rej[k] : 0;
    }
  }
  // Pass 3, scalar: the rest of Rng::normal for the draws that left their layer's core (~1.2 %),
  // found by testing 8 streams at a time (~9 % of groups hold one).
  for (std::int64_t g = begin; g < end; g += 8) {
    const std::int64_t g_end = g + 8 < end ? g + 8 : end;
    std::uint64_t any = 0;
    for (std::int64_t k = g; k < g_end; ++k) any |= rej[k];
    if (any == 0) continue;
    for (std::int64_t k = g; k < g_end; ++k) {
      if (!rej[k]) continue;
      Rng r = stream(k);
      out[k] = r.normal_rejected(uu[k]);
      s0[k] = r.s_[0];
      s1[k] = r.s_[1];
      s2[k] = r.s_[2];
      s3[k] = r.s_[3];
    }
  }
}

}  // namespace stmarray::sim
