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

#include <cstdint>

namespace stmarray::sim {

std::uint64_t derive_seed(std::uint64_t base, std::uint64_t stream) noexcept;

class Rng {
 public:
  explicit Rng(std::uint64_t seed = 0) noexcept;
  void seed(std::uint64_t seed) noexcept;
  std::uint64_t next_u64() noexcept;
  double uniform() noexcept;  // [0, 1)
  double normal() noexcept;   // N(0, 1)

 private:
  std::uint64_t s_[4];
};

}  // namespace stmarray::sim
