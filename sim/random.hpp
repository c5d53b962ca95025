#pragma once
// Seeded random streams. Every random draw in stmarray comes from an Rng whose seed the caller
// controls; derive_seed() splits one user seed into independent per-tip / per-purpose streams
// so that a tip's noise does not depend on how many other tips exist or how they are grouped.
//
// Generator: xoshiro256++ (Blackman & Vigna), its 256-bit state filled from the seed by
// splitmix64. uniform() takes the top 53 bits. normal() is an exact 256-layer ziggurat
// (Marsaglia & Tsang 2000; one 64-bit draw for ~99 % of normals, exact rejection and tail
// methods for the rest), so its output depends only on the seed and costs a few ns.
//
// derive_seed(base, stream) mixes both words through splitmix64's finaliser; for a fixed base it
// is a bijection in stream (no two streams share a seed) and every input bit flips about half
// of the output bits, so neighbouring tip ids give unrelated generators.

#include <bit>
#include <cstdint>
#include <vector>

namespace stmarray::sim {

namespace detail {
// Ziggurat for the half-normal f(x) = exp(-x^2/2) with 256 layers of equal area v (Marsaglia &
// Tsang 2000). x[0] = v / f(r) is the virtual width of the base layer (rectangle plus tail),
// x[1] = r, x[256] = 0. Built once at static initialisation (random.cpp); no Rng may draw
// normals from another translation unit's static initialiser.
struct ZigguratTables {
  static constexpr int kLayers = 256;
  static constexpr double kR = 3.6541528853610088;  // right edge of the base layer
  double x[kLayers + 1];
  double f[kLayers + 1];
};
extern const ZigguratTables kZiggurat;
}  // namespace detail

std::uint64_t derive_seed(std::uint64_t base, std::uint64_t stream) noexcept;

class Rng {
 public:
  explicit Rng(std::uint64_t seed = 0) noexcept;
  void seed(std::uint64_t seed) noexcept;
  inline std::uint64_t next_u64() noexcept;
  double uniform() noexcept { return top53(next_u64()); }  // [0, 1)
  // N(0, 1). The common case (a draw inside its layer's core, ~98.8 %) is inline; the rest
  // (rejection test, tail) continues out of line from the same draw.
  double normal() noexcept {
    const std::uint64_t u = next_u64();
    const int i = static_cast<int>(u & 0xFF);  // layer: low 8 bits
    const double x = top53(u) * detail::kZiggurat.x[i];
    if (x < detail::kZiggurat.x[i + 1]) return with_sign(x, u);
    return normal_rejected(u);
  }

 private:
  static std::uint64_t rotl(std::uint64_t x, int k) noexcept { return (x << k) | (x >> (64 - k)); }
  // The top 53 bits fit a signed 64-bit integer, whose conversion to double is one instruction
  // (unsigned 64-bit conversion is several on x86-64).
  static double top53(std::uint64_t u) noexcept {
    return static_cast<double>(static_cast<std::int64_t>(u >> 11)) * 0x1.0p-53;
  }
  // Sign from bit 8 of the draw, branch-free (a random sign is a 50 % misprediction as a branch).
  static double with_sign(double v, std::uint64_t u) noexcept {
    return std::bit_cast<double>(std::bit_cast<std::uint64_t>(v) ^ ((u & 0x100) << 55));
  }
  double normal_rejected(std::uint64_t u) noexcept;
  struct Unseeded {};
  explicit Rng(Unseeded) noexcept : s_{} {}  // for RngBank, which sets the state itself
  friend class RngBank;
  std::uint64_t s_[4];
};

// Many independent streams with their states stored as arrays over streams (structure of
// arrays), so one normal draw for every stream of a range is a vectorised loop: the xoshiro
// step and the ziggurat's common case run in SIMD lanes, and the few draws that fall outside
// their layer's core (~1.2 %) finish on the scalar path. Stream k gives exactly the draws an Rng
// seeded the same way gives, bit for bit, in the same order.
class RngBank {
 public:
  RngBank() = default;
  explicit RngBank(std::int64_t streams);  // every stream seeded with 0 (call seed())
  std::int64_t size() const noexcept { return static_cast<std::int64_t>(s0_.size()); }
  void seed(std::int64_t stream, std::uint64_t seed) noexcept;  // as Rng::seed
  Rng stream(std::int64_t k) const noexcept;                    // a copy of stream k's state
  // out[k] = the next N(0, 1) draw of stream k, for k in [begin, end). With `active`, only
  // streams with active[k] != 0 draw (the others keep their state; out[k] is then 0).
  void normal(double* out, std::int64_t begin, std::int64_t end,
              const std::uint8_t* active = nullptr) noexcept;
  // One draw of one stream (scalar).
  double normal(std::int64_t k) noexcept;
  // out[k] = u1 - u2 for two uniforms in [0, 1) from the two 32-bit halves of stream k's next
  // 64-bit draw: triangular on (-1, 1) (TPDF dither). Vectorised; the same bits per stream
  // whatever the range.
  void triangular(double* out, std::int64_t begin, std::int64_t end) noexcept;

 private:
  std::vector<std::uint64_t> s0_, s1_, s2_, s3_;
  std::vector<std::uint64_t> u_;       // scratch: the draw, per stream
  std::vector<std::uint64_t> reject_;  // scratch: the draw fell outside its layer's core
  std::vector<std::uint8_t> group_reject_;  // scratch (AVX-512 path): those lanes, per group of 8
  // The rest of Rng::normal for stream k, whose draw u left its layer's core.
  double finish_rejected(std::int64_t k, std::uint64_t u) noexcept;
  void store(std::int64_t k, const Rng& r) noexcept;  // stream k's state := r's
};

inline std::uint64_t Rng::next_u64() noexcept {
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

}  // namespace stmarray::sim
