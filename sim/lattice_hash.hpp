#pragma once
// Stateless hashing of integer lattice coordinates, so that a seeded feature (a dangling bond,
// a defect) exists at a cell if and only if a hash of (seed, purpose, cell index) says so. Any
// area anywhere is then reproducible without storing it.
//
//   h = mix64(mix64(mix64(mix64(seed ^ purpose) ^ a) ^ b) ^ c)
//   u = (h >> 11) * 2^-53            uniform in [0, 1), 53 random bits
//
// mix64 is the splitmix64 finaliser (a bijection of 64-bit words with full avalanche). Pure
// integer arithmetic: results are identical on every platform and compiler.

#include <cstdint>

namespace stmarray::sim {

constexpr std::uint64_t mix64(std::uint64_t z) noexcept {
  z += 0x9e3779b97f4a7c15ULL;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

constexpr std::uint64_t hash_combine(std::uint64_t h, std::int64_t v) noexcept {
  return mix64(h ^ static_cast<std::uint64_t>(v));
}

constexpr std::uint64_t lattice_hash(std::uint64_t seed, std::uint64_t purpose, std::int64_t a,
                                     std::int64_t b, std::int64_t c) noexcept {
  return hash_combine(hash_combine(hash_combine(mix64(seed ^ mix64(purpose)), a), b), c);
}

// Hot-path form with the (seed, purpose) part precomputed: one mix per lookup,
//   h = mix64(key + a*K1 + b*K2 + c*K3),  key = mix64(seed ^ mix64(purpose)),
// the splitmix64 construction (a strong finaliser over a Weyl sequence) extended to 3 indices
// with distinct odd multipliers.
class LatticeHasher {
 public:
  constexpr LatticeHasher() = default;
  constexpr LatticeHasher(std::uint64_t seed, std::uint64_t purpose) noexcept
      : key_(mix64(seed ^ mix64(purpose))) {}
  constexpr std::uint64_t operator()(std::int64_t a, std::int64_t b,
                                     std::int64_t c = 0) const noexcept {
    return mix64(key_ + static_cast<std::uint64_t>(a) * 0xd1b54a32d192ed03ULL +
                 static_cast<std::uint64_t>(b) * 0xabc98388fb8fac03ULL +
                 static_cast<std::uint64_t>(c) * 0x8cb92ba72f3d8dd7ULL);
  }

 private:
  std::uint64_t key_ = 0;
};

// Uniform double in [0, 1) from the top 53 bits of a hash.
constexpr double unit_from_hash(std::uint64_t h) noexcept {
  // Through int64 (exact: < 2^53) because unsigned -> double has no single x86-64 instruction.
  return static_cast<double>(static_cast<std::int64_t>(h >> 11)) * 0x1.0p-53;
}

}  // namespace stmarray::sim
