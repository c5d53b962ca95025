#pragma once
// Many independent biquad cascades ("lanes") stepped together.
//
// Per sample (period T = 1 / fs of whoever designed the sections), per lane l, per section s,
// transposed direct form II:
//
//   y      = b0 x + s1
//   s1'    = b1 x - a1 y + s2
//   s2'    = b2 x - a2 y          x of section s+1 = y of section s
//
// in/out: one sample per lane, in the caller's units (the filters are linear). Lanes with fewer
// sections are padded with identity sections; sections past the last non-identity section of
// every lane are skipped. An identity section passes x through bit for bit, so a lane's output
// does not depend on what the other lanes hold.
//
// Layout: lanes are grouped in blocks of kBlock; a block's states (and, for sections whose
// coefficients differ between lanes, its coefficients) for all its sections are contiguous, so
// one block runs its whole cascade with x in registers, vectorised across the block's lanes.
// A caller stepping lanes [begin, end) touches one contiguous run of each state array; two
// threads stepping disjoint ranges share at most the one block their ranges split. Sections
// whose coefficients are equal on every lane (one LPF design for all tips, one tone set on every
// channel) use broadcast coefficients.

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "multiplexer/biquad.hpp"

namespace stmarray::mux {

class BiquadCascadeBank {
 public:
  static constexpr Eigen::Index kBlock = 8;  // lanes per block (one AVX-512 register of doubles)

  BiquadCascadeBank() = default;
  // Every lane starts as max_sections identity sections with zero state.
  BiquadCascadeBank(Eigen::Index lanes, int max_sections);
  Eigen::Index lanes() const noexcept { return lanes_; }
  int max_sections() const noexcept { return max_sections_; }
  // Replaces a lane's sections and zeroes that lane's state (other lanes are untouched).
  // Throws std::invalid_argument if sections.size() > max_sections or lane is out of range.
  void set_lane(Eigen::Index lane, const std::vector<Biquad>& sections);
  // The lane's sections up to the last active section (identity padding included in between).
  std::vector<Biquad> lane_sections(Eigen::Index lane) const;
  int active_sections() const noexcept { return active_sections_; }
  void reset() noexcept;  // all states zero
  // Put a lane into the steady state for a constant input (no start-up transient).
  // An out-of-range lane is ignored.
  void settle_lane(Eigen::Index lane, double constant_input) noexcept;
  // In place, all lanes; inout.size() must equal lanes(). Never allocates.
  void step(Eigen::ArrayXd& inout) noexcept;  // in place, all lanes
  void step(Eigen::ArrayXd& inout, Eigen::Index begin, Eigen::Index end) noexcept;  // lanes [begin, end)

 private:
  enum Coef { kB0 = 0, kB1, kB2, kA1, kA2, kCoefs };
  Eigen::Index state_index(Eigen::Index lane, int s) const noexcept {
    return ((lane / kBlock) * max_sections_ + s) * kBlock + lane % kBlock;
  }
  Eigen::Index coef_index(Eigen::Index lane, int s, int c) const noexcept {
    return (((lane / kBlock) * max_sections_ + s) * kCoefs + c) * kBlock + lane % kBlock;
  }
  Biquad section(Eigen::Index lane, int s) const noexcept;
  void update_uniform(Eigen::Index lane);
  template <int G>
  void step_blocks(double* io, Eigen::Index first_block) noexcept;
  void step_lanes(double* io, Eigen::Index begin, Eigen::Index end) noexcept;

  Eigen::Index lanes_ = 0;
  int max_sections_ = 0;
  int active_sections_ = 0;     // highest section index in use + 1 (skip trailing identities)
  std::vector<int> lane_used_;  // per lane: highest non-identity section + 1
  std::vector<Eigen::Index> used_histogram_;  // lanes per lane_used_ value 0..max_sections
  std::vector<std::uint8_t> uniform_;  // per section: all lanes share its coefficients
  std::vector<std::uint8_t> differs_;  // [lane][section]: its coefficients differ from lane 0's
  std::vector<Eigen::Index> differ_count_;  // per section: lanes that differ from lane 0
  Eigen::ArrayXd uniform_coef_;        // [section][coef], valid where uniform_
  Eigen::ArrayXd coef_;                // [block][section][coef][lane in block]
  Eigen::ArrayXd s1_, s2_;             // [block][section][lane in block]
};

}  // namespace stmarray::mux
