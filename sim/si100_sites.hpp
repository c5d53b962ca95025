#pragma once
// Index scheme of the hydrogen sites of Si(100)-2x1:H.
//
//   SiteId (terrace n, row r, dimer j, side k)  ->  position on terrace n
//     local coordinates: s along the dimer rows, t across them
//       s = j * 0.384 nm,   t = r * 0.768 nm + (k - 1/2) * 0.23 nm     (k = 0 or 1)
//     terrace parity: even n -> rows along x (x = s, y = t); odd n -> rows along y (x = t, y = s)
//
// Two H sites per dimer, one on each Si atom of the dimer, across the row. A site exists only
// where its position actually lies on terrace n (see Si100Surface::site_exists).
//
// Sites are grouped in blocks of 4 rows x 8 dimers x 2 sides = 64 sites (3.07 nm x 3.07 nm), so
// that the occupancy of a block is one 64-bit mask: bit = (r mod 4) * 16 + (j mod 8) * 2 + k.
// A dangling bond's reach (0.53 nm) then overlaps ~2 blocks per sample rather than ~3 of a
// smaller block.

#include <cstddef>
#include <cstdint>

#include "sim/lattice_hash.hpp"

namespace stmarray::sim {

struct SiteId {
  std::int64_t terrace = 0;
  std::int64_t row = 0;
  std::int64_t dimer = 0;
  int side = 0;  // 0: the atom at t - 0.115 nm, 1: at t + 0.115 nm
  friend bool operator==(const SiteId&, const SiteId&) = default;
};

struct SiteIdHash {
  std::size_t operator()(const SiteId& id) const noexcept {
    return static_cast<std::size_t>(
        lattice_hash(static_cast<std::uint64_t>(id.side), 0x51e, id.terrace, id.row, id.dimer));
  }
};

inline constexpr int kBlockRows = 4;
inline constexpr int kBlockDimers = 8;
inline constexpr int kSitesPerBlock = 2 * kBlockRows * kBlockDimers;  // 64

struct SiteBlockKey {
  std::int64_t terrace = 0;
  std::int64_t row_block = 0;
  std::int64_t dimer_block = 0;
  friend bool operator==(const SiteBlockKey&, const SiteBlockKey&) = default;
};

// Floor division for negative indices (C++ '/' truncates toward zero).
constexpr std::int64_t floor_div(std::int64_t a, std::int64_t b) noexcept {
  const std::int64_t q = a / b;
  return (a % b != 0 && ((a < 0) != (b < 0))) ? q - 1 : q;
}

constexpr SiteBlockKey block_of(const SiteId& id) noexcept {
  return {id.terrace, floor_div(id.row, kBlockRows), floor_div(id.dimer, kBlockDimers)};
}

constexpr int bit_of(const SiteId& id) noexcept {
  const auto r = static_cast<int>(id.row - floor_div(id.row, kBlockRows) * kBlockRows);
  const auto j = static_cast<int>(id.dimer - floor_div(id.dimer, kBlockDimers) * kBlockDimers);
  return r * (2 * kBlockDimers) + j * 2 + id.side;
}

constexpr SiteId site_of(const SiteBlockKey& key, int bit) noexcept {
  return {key.terrace, key.row_block * kBlockRows + bit / (2 * kBlockDimers),
          key.dimer_block * kBlockDimers + (bit / 2) % kBlockDimers, bit & 1};
}

}  // namespace stmarray::sim
