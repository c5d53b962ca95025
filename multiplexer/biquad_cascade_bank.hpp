#pragma once
// Many independent biquad cascades ("lanes") stepped together, state as arrays over lanes:
// coefficient and state arrays are [section][lane], so one step of one section is a
// vectorisable loop over lanes. Lanes with fewer sections are padded with identity sections.
//
// in/out: one sample per lane. Transposed direct form II per section.

#include <Eigen/Core>
#include <vector>

#include "multiplexer/biquad.hpp"

namespace stmarray::mux {

class BiquadCascadeBank {
 public:
  BiquadCascadeBank() = default;
  BiquadCascadeBank(Eigen::Index lanes, int max_sections);
  Eigen::Index lanes() const noexcept { return lanes_; }
  int max_sections() const noexcept { return max_sections_; }
  // Throws std::invalid_argument if sections.size() > max_sections.
  void set_lane(Eigen::Index lane, const std::vector<Biquad>& sections);
  void reset() noexcept;  // all states zero
  // Put a lane into the steady state for a constant input (no start-up transient).
  void settle_lane(Eigen::Index lane, double constant_input) noexcept;
  void step(Eigen::ArrayXd& inout) noexcept;  // in place, all lanes

 private:
  Eigen::Index lanes_ = 0;
  int max_sections_ = 0;
  int active_sections_ = 0;  // highest section index in use + 1 (skip trailing identities)
  std::vector<Eigen::ArrayXd> b0_, b1_, b2_, a1_, a2_, s1_, s2_;
};

}  // namespace stmarray::mux
