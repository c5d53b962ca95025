#pragma once
// A single lock-in with its own reference oscillator, for offline use (Python's
// stmarray.LockIn): process() runs a block of samples and returns X, Y, amplitude, phase.
// Implemented on LockInBank / OscillatorBank of size 1, so it is the same arithmetic the
// engine runs.
//
// Sample i of the input (period T = 1 / sample_rate_hz, units V or any) is mixed with the
// reference at phase 2 pi f i T, so a block a sin(2 pi f i T + theta) reads X -> a/2 cos(theta),
// Y -> a/2 sin(theta), amplitude -> a, phase_rad -> theta once the LPF has settled. Successive
// process() calls continue the same time base; reset() returns to i = 0 with zero filter state.

#include <Eigen/Core>

#include "multiplexer/lock_in_bank.hpp"
#include "multiplexer/oscillator_bank.hpp"

namespace stmarray::mux {

struct LockInOutput {
  Eigen::ArrayXd x, y, amplitude, phase_rad;
};

class LockIn {
 public:
  LockIn(double sample_rate_hz, const LockInParams& params);
  void reset() noexcept;
  LockInOutput process(const Eigen::ArrayXd& input);
  const LockInParams& params() const { return bank_.params(0); }
  double sample_rate_hz() const noexcept { return fs_; }

 private:
  double fs_;
  OscillatorBank osc_;
  LockInBank bank_;
};

}  // namespace stmarray::mux
