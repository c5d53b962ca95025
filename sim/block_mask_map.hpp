#pragma once
// Sparse map SiteBlockKey -> 64-bit occupancy mask, for the H sites that lithography has
// depassivated. Open addressing with linear probing in one contiguous table, so the lookup the
// surface does per tip per sample is a hash, one or two cache lines and no allocation.
//
//   find(key)        mask (0 if the block has no entry)          noexcept, hot path
//   set_bit(key, b)  mask |= 1 << b; true if the bit was new     may grow the table (not hot)
//
// The table keeps its load factor <= 1/2; entries are never erased individually (clear() drops
// all), which matches lithography: H only ever leaves.

#include <cstddef>
#include <cstdint>
#include <vector>

#include "sim/si100_sites.hpp"

namespace stmarray::sim {

class BlockMaskMap {
 public:
  std::uint64_t find(const SiteBlockKey& key) const noexcept {
    if (count_ == 0) return 0;
    const std::size_t mask = slots_.size() - 1;
    for (std::size_t i = slot_hash(key) & mask;; i = (i + 1) & mask) {
      const Slot& s = slots_[i];
      if (s.bits == 0) return 0;  // an empty slot ends the probe: occupied masks are never 0
      if (s.key == key) return s.bits;
    }
  }

  bool set_bit(const SiteBlockKey& key, int bit) {
    if (2 * (count_ + 1) > slots_.size()) grow();
    const std::uint64_t b = std::uint64_t{1} << bit;
    const std::size_t mask = slots_.size() - 1;
    for (std::size_t i = slot_hash(key) & mask;; i = (i + 1) & mask) {
      Slot& s = slots_[i];
      if (s.bits == 0) {
        s.key = key;
        s.bits = b;
        ++count_;
        return true;
      }
      if (s.key == key) {
        const bool is_new = (s.bits & b) == 0;
        s.bits |= b;
        return is_new;
      }
    }
  }

  void clear() {
    slots_.assign(kInitialSlots, Slot{});
    count_ = 0;
  }
  std::size_t blocks() const noexcept { return count_; }

  // Visit every (key, mask) entry (order unspecified).
  template <class F>
  void for_each(F&& f) const {
    for (const Slot& s : slots_)
      if (s.bits != 0) f(s.key, s.bits);
  }

 private:
  struct Slot {
    SiteBlockKey key;
    std::uint64_t bits = 0;
  };
  static constexpr std::size_t kInitialSlots = 64;

  static std::size_t slot_hash(const SiteBlockKey& k) noexcept {
    return static_cast<std::size_t>(lattice_hash(0, 0xb10c, k.terrace, k.row_block, k.dimer_block));
  }

  void grow() {
    std::vector<Slot> old;
    old.swap(slots_);
    slots_.assign(old.empty() ? kInitialSlots : 2 * old.size(), Slot{});
    count_ = 0;
    for (const Slot& s : old)
      if (s.bits != 0)
        for (int b = 0; b < kSitesPerBlock; ++b)
          if ((s.bits >> b) & 1u) set_bit(s.key, b);
  }

  std::vector<Slot> slots_ = std::vector<Slot>(kInitialSlots);
  std::size_t count_ = 0;
};

}  // namespace stmarray::sim
