#pragma once
// Many independent biquad cascades ("lanes") stepped together, state as arrays over lanes:
// coefficient and state arrays are [section][lane], so one step of one section is a
// vectorisable loop over lanes. Lanes with fewer sections are padded with identity sections.
//
// Per sample (period T = 1 / fs of whoever designed the sections), per lane l, per section s,
// transposed direct form II:
//
//   y      = b0 x + s1
//   s1'    = b1 x - a1 y + s2
//   s2'    = b2 x - a2 y          x of section s+1 = y of section s
//
// in/out: one sample per lane, in the caller's units (the filters are linear). Sections past
// the last non-identity section of every lane are skipped. An identity section passes x
// through bit for bit, so a lane's output does not depend on what the other lanes hold.

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "multiplexer/biquad.hpp"

namespace stmarray::mux {

class BiquadCascadeBank {
 public:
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
  Eigen::Index lanes_ = 0;
  int max_sections_ = 0;
  int active_sections_ = 0;  // highest section index in use + 1 (skip trailing identities)
  std::vector<int> lane_used_;  // per lane: highest non-identity section + 1
  std::vector<std::uint8_t> uniform_;  // per section: all lanes share its coefficients
  void update_uniform(Eigen::Index lane);
  std::vector<Eigen::ArrayXd> b0_, b1_, b2_, a1_, a2_, s1_, s2_;
};

}  // namespace stmarray::mux
