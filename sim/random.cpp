#include "sim/random.hpp"

#include <bit>
#include <cmath>

#if defined(__AVX512F__) && defined(__AVX512DQ__) && defined(__AVX512BW__) && defined(__AVX512VL__)
#include <immintrin.h>
#define STMARRAY_RNG_AVX512 1
#endif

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

// out[k] = hi / 2^32 - lo / 2^32 of draw uu[k] (exact in double: both halves are integers
// below 2^32).
[[gnu::noinline]] void triangular_of(const std::uint64_t* __restrict uu, double* __restrict out,
                                     std::int64_t begin, std::int64_t end) noexcept {
  for (std::int64_t k = begin; k < end; ++k) {
    const auto hi = static_cast<std::int64_t>(uu[k] >> 32);
    const auto lo = static_cast<std::int64_t>(uu[k] & 0xFFFFFFFFu);
    out[k] = static_cast<double>(hi - lo) * 0x1.0p-32;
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

#if defined(STMARRAY_RNG_AVX512)
// Passes 1 and 2 fused for 8 streams per AVX-512 register: the xoshiro256++ step, the draw,
// the ziggurat's common case and its core test without a round trip of the draw through memory;
// the draw is kept (uu) only for the rare lanes that leave their layer's core, flagged by one
// mask byte per group of 8 streams, at the group's first stream (disjoint ranges on other
// threads never share a byte). The integer operations and the two double multiplications
// (exact int64 -> double conversion, times 2^-53, times x[i]) are Rng::normal's, so every lane
// gives the same bits as the scalar path. Streams [begin, begin + 8 * groups).
template <bool kMasked>
[[gnu::noinline]] void fused_draw_avx512(std::uint64_t* __restrict s0, std::uint64_t* __restrict s1,
                                         std::uint64_t* __restrict s2, std::uint64_t* __restrict s3,
                                         std::uint64_t* __restrict uu, double* __restrict out,
                                         std::uint8_t* __restrict group_reject,
                                         const std::uint8_t* __restrict active, std::int64_t begin,
                                         std::int64_t groups) noexcept {
  const detail::ZigguratTables& z = detail::kZiggurat;
  const __m512i low8 = _mm512_set1_epi64(0xFF);
  const __m512i sign_bit = _mm512_set1_epi64(0x100);
  const __m512d two_m53 = _mm512_set1_pd(0x1.0p-53);
  for (std::int64_t g = 0; g < groups; ++g) {
    const std::int64_t k = begin + 8 * g;
    __mmask8 on = 0xFF;
    if constexpr (kMasked) {
      const __m128i a8 = _mm_loadl_epi64(reinterpret_cast<const __m128i*>(active + k));
      on = _mm_test_epi8_mask(a8, a8);
    }
    const __m512i a = _mm512_loadu_si512(s0 + k), b = _mm512_loadu_si512(s1 + k);
    const __m512i c = _mm512_loadu_si512(s2 + k), d = _mm512_loadu_si512(s3 + k);
    const __m512i u = _mm512_add_epi64(_mm512_rol_epi64(_mm512_add_epi64(a, d), 23), a);
    const __m512i c1 = _mm512_xor_si512(c, a);
    const __m512i d1 = _mm512_xor_si512(d, b);
    _mm512_mask_storeu_epi64(s0 + k, on, _mm512_xor_si512(a, d1));
    _mm512_mask_storeu_epi64(s1 + k, on, _mm512_xor_si512(b, c1));
    _mm512_mask_storeu_epi64(s2 + k, on, _mm512_xor_si512(c1, _mm512_slli_epi64(b, 17)));
    _mm512_mask_storeu_epi64(s3 + k, on, _mm512_rol_epi64(d1, 45));
    const __m512i i = _mm512_and_si512(u, low8);
    const __m512d xi = _mm512_i64gather_pd(i, z.x, 8);
    const __m512d xi1 = _mm512_i64gather_pd(i, z.x + 1, 8);
    const __m512d x =
        _mm512_mul_pd(_mm512_mul_pd(_mm512_cvtepi64_pd(_mm512_srli_epi64(u, 11)), two_m53), xi);
    const __m512i sign = _mm512_slli_epi64(_mm512_and_si512(u, sign_bit), 55);
    const __m512d v = _mm512_castsi512_pd(_mm512_xor_si512(_mm512_castpd_si512(x), sign));
    _mm512_storeu_pd(out + k, _mm512_maskz_mov_pd(on, v));
    const __mmask8 reject = static_cast<__mmask8>(~_mm512_cmp_pd_mask(x, xi1, _CMP_LT_OQ) & on);
    group_reject[k] = reject;
    if (reject) _mm512_mask_storeu_epi64(uu + k, reject, u);
  }
}
#endif

}  // namespace

RngBank::RngBank(std::int64_t streams) {
  const auto n = static_cast<std::size_t>(streams > 0 ? streams : 0);
  s0_.assign(n, 0);
  s1_.assign(n, 0);
  s2_.assign(n, 0);
  s3_.assign(n, 0);
  u_.assign(n, 0);
  reject_.assign(n, 0);
  group_reject_.assign(n, 0);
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

void RngBank::store(std::int64_t k, const Rng& r) noexcept {
  const auto i = static_cast<std::size_t>(k);
  s0_[i] = r.s_[0];
  s1_[i] = r.s_[1];
  s2_[i] = r.s_[2];
  s3_[i] = r.s_[3];
}

double RngBank::normal(std::int64_t k) noexcept {
  Rng r = stream(k);
  const double x = r.normal();
  store(k, r);
  return x;
}

void RngBank::triangular(double* out_, std::int64_t begin, std::int64_t end) noexcept {
  if (end <= begin) return;
  xoshiro_step<false>(s0_.data(), s1_.data(), s2_.data(), s3_.data(), u_.data(), nullptr, begin, end);
  triangular_of(u_.data(), out_, begin, end);
}

void RngBank::normal(double* out_, std::int64_t begin, std::int64_t end,
                     const std::uint8_t* active) noexcept {
  double* __restrict out = out_;
#if defined(STMARRAY_RNG_AVX512)
  {
    // Whole groups of 8 streams in AVX-512 registers; the rest below as before.
    const std::int64_t groups = end > begin ? (end - begin) / 8 : 0;
    if (groups > 0) {
      std::uint8_t* gr = group_reject_.data();
      if (active != nullptr)
        fused_draw_avx512<true>(s0_.data(), s1_.data(), s2_.data(), s3_.data(), u_.data(), out,
                                gr, active, begin, groups);
      else
        fused_draw_avx512<false>(s0_.data(), s1_.data(), s2_.data(), s3_.data(), u_.data(), out,
                                 gr, nullptr, begin, groups);
      for (std::int64_t g = 0; g < groups; ++g) {
        unsigned bits = gr[begin + 8 * g];
        while (bits != 0) {
          const std::int64_t k = begin + 8 * g + std::countr_zero(bits);
          bits &= bits - 1;
          out[k] = finish_rejected(k, u_[static_cast<std::size_t>(k)]);
        }
      }
      begin += 8 * groups;
      if (begin >= end) return;
    }
  }
#endif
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
    for (std::int64_t k = g; k < g_end; ++k)
      if (rej[k]) out[k] = finish_rejected(k, uu[k]);
  }
}

double RngBank::finish_rejected(std::int64_t k, std::uint64_t u) noexcept {
  Rng r = stream(k);
  const double x = r.normal_rejected(u);
  store(k, r);
  return x;
}

}  // namespace stmarray::sim
