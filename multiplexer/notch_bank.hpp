#pragma once
// Notch filters on the current channels: for every tone f on a channel, notches at
// f, 2f, ..., H f (H = harmonics, default 5 [paper]); a harmonic above Nyquist is notched at
// its alias |h f - m fs|. Lanes = channels; each lane is a cascade of design_notch sections.
//
//   H_c(z) = prod over tones f, h = 1..H of  [1 - (1 - g) BP(z; alias(h f), bandwidth_hz)],
//   g = 10^(-depth_db / 20)
//
// Sample period T = 1 / sample_rate_hz. in/out: one sample per channel (V). Used so that
// constant-current feedback sees the DC current without the modulation and its harmonics.
// DC gain is exactly 1 (each band-pass has a zero at DC). An alias landing exactly on DC or
// Nyquist is not notched (a notch there would remove the DC current itself); notches that
// coincide (e.g. 2 f1 = f2) are built once.

#include <Eigen/Core>
#include <complex>
#include <vector>

#include "multiplexer/biquad.hpp"
#include "multiplexer/biquad_cascade_bank.hpp"

namespace stmarray::mux {

struct NotchParams {
  int harmonics = 5;
  double bandwidth_hz = 100.0;  // -3 dB width of each notch's band-pass
  double depth_db = 60.0;       // attenuation at the centre; infinity for true zeros
  // harmonics 1..100, bandwidth_hz > 0 (and < fs/2, checked by NotchBank), depth_db > 0 or +inf.
  void validate() const;
};

class NotchBank {
 public:
  NotchBank() = default;
  NotchBank(Eigen::Index n_channels, double sample_rate_hz, int max_tones_per_channel,
            const NotchParams& params = {});
  Eigen::Index channels() const noexcept { return bank_.lanes(); }
  const NotchParams& params() const noexcept { return params_; }
  double sample_rate_hz() const noexcept { return fs_; }
  int max_tones_per_channel() const noexcept { return max_tones_; }
  // Throws if more tones than max_tones_per_channel or a tone outside (0, fs/2).
  // Zeroes that channel's filter state.
  void set_tones(Eigen::Index channel, const std::vector<double>& tones_hz);
  const std::vector<double>& tones(Eigen::Index channel) const;
  // Centre frequencies actually notched on a channel (aliases folded, duplicates removed).
  std::vector<double> notch_frequencies_hz(Eigen::Index channel) const;
  void reset() noexcept;
  void settle(Eigen::Index channel, double constant_input) noexcept;
  void step(Eigen::ArrayXd& inout) noexcept;
  void step(Eigen::ArrayXd& inout, Eigen::Index begin, Eigen::Index end) noexcept;  // channels [begin, end)
  std::complex<double> response(Eigen::Index channel, double frequency_hz) const;

 private:
  void check_channel(Eigen::Index channel, const char* who) const;

  double fs_ = 1.0;
  int max_tones_ = 0;
  NotchParams params_;
  std::vector<std::vector<double>> tones_;
  std::vector<std::vector<double>> centres_;
  std::vector<std::vector<Biquad>> sections_;
  BiquadCascadeBank bank_;
};

}  // namespace stmarray::mux
