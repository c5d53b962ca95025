#pragma once
// Phasor oscillators, one per tip: p[n+1] = p[n] * exp(j w T), with (c, s) = (cos, sin).
//
//   c' = c cos(wT) - s sin(wT);  s' = s cos(wT) + c sin(wT)
//   then renormalise: (c, s) *= (3 - c^2 - s^2) / 2   (first-order Newton step to |p| = 1)
//
// T = 1 / sample_rate_hz. Outputs: sin(), cos() (dimensionless, one per oscillator).
//
// No sin() per sample. Phase accuracy: the rotation constants are computed once in long double;
// every resync_interval samples (default 2^16) of its own counter an oscillator is re-seeded
// exactly from that counter (phase = phase0 + w T n evaluated with a wrapped integer n), so the
// phase error stays bounded forever instead of random-walking. The schedule is per oscillator,
// so stepping one range of oscillators several samples ahead of another changes nothing.
//
// How "exact" is made exact: the frequency is held as a 64-bit phase increment per sample in
// units of 2^-64 turn (a DDS tuning word, resolution fs / 2^64, ~5e-15 Hz at 100 kHz), so the
// phase after n samples is (inc * n) mod 2^64 in plain wrapping uint64 arithmetic: no precision
// is lost however long the oscillator runs, and the recurrence rotates by exactly that increment.
//
// At sample n (before step()), sin()[k] = sin(2 pi f_k n T + phase0_k).

#include <Eigen/Core>
#include <cstdint>
#include <vector>

namespace stmarray::mux {

class OscillatorBank {
 public:
  OscillatorBank() = default;
  // n oscillators at 0 Hz, phase 0 (sin = 0, cos = 1). Throws if n < 0 or fs is not > 0.
  OscillatorBank(Eigen::Index n, double sample_rate_hz);
  Eigen::Index size() const noexcept { return n_; }
  double sample_rate_hz() const noexcept { return fs_; }
  // Validates 0 <= f < fs/2; resets that oscillator's sample counter.
  void set_frequency(Eigen::Index k, double frequency_hz, double phase0_rad = 0.0);
  double frequency_hz(Eigen::Index k) const;
  double phase0_rad(Eigen::Index k) const;
  void reset() noexcept;  // every oscillator back to n = 0
  void step() noexcept;
  // Oscillators [begin, end) only (threads and time blocks own disjoint ranges).
  void step(Eigen::Index begin, Eigen::Index end) noexcept;
  const Eigen::ArrayXd& sin() const noexcept { return s_; }
  const Eigen::ArrayXd& cos() const noexcept { return c_; }
  // The exact phase that sin()/cos() should represent now (from the counter), wrapped to
  // [-pi, pi). For tests of drift.
  double exact_phase_rad(Eigen::Index k) const;
  // Samples since oscillator k was last set or reset.
  std::uint64_t sample_count(Eigen::Index k) const {
    return count_.at(static_cast<std::size_t>(k));
  }
  // Re-seed period in samples (>= 1); exposed so tests can show what the resync buys.
  void set_resync_interval(std::uint32_t samples);
  std::uint32_t resync_interval() const noexcept { return resync_interval_; }

 private:
  void check_index(Eigen::Index k, const char* who) const;
  void resync(Eigen::Index k) noexcept;

  Eigen::Index n_ = 0;
  double fs_ = 1.0;
  std::uint32_t resync_interval_ = 1u << 16;
  Eigen::ArrayXd c_, s_, rc_, rs_;  // phasor and per-sample rotation
  std::vector<double> f_hz_, phase0_;
  std::vector<std::uint64_t> count_;
  std::vector<std::uint64_t> next_resync_;  // count_ value at which oscillator k re-seeds
  std::vector<std::uint64_t> inc_q64_;  // phase increment per sample, 2^-64 turn
};

}  // namespace stmarray::mux
