#pragma once
// Seeded random streams. Every random draw in stmarray comes from an Rng whose seed the caller
// controls; derive_seed() splits one user seed into independent per-tip / per-purpose streams
// so that a tip's noise does not depend on how many other tips exist or how they are grouped.
//
// Generator: xoshiro256++ (seeded through splitmix64); normals by a fast exact method (e.g.
// Marsaglia polar or ziggurat) whose output depends only on the seed.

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
  double spare_ = 0.0;
  bool has_spare_ = false;
};

}  // namespace stmarray::sim
