#pragma once
// Notch filters on the current channels: for every tone f on a channel, notches at
// f, 2f, ..., H f (H = harmonics, default 5 [paper]); a harmonic above Nyquist is notched at
// its alias |h f - m fs|. Lanes = channels; each lane is a cascade of design_notch sections.
//
// in/out: one sample per channel (V). Used so that constant-current feedback sees the DC
// current without the modulation and its harmonics.

#include <Eigen/Core>
#include <vector>

#include "multiplexer/biquad_cascade_bank.hpp"

namespace stmarray::mux {

struct NotchParams {
  int harmonics = 5;
  double bandwidth_hz = 100.0;  // -3 dB width of each notch
  double depth_db = 60.0;       // attenuation at the centre; infinity for true zeros
  void validate() const;
};

class NotchBank {
 public:
  NotchBank() = default;
  NotchBank(Eigen::Index n_channels, double sample_rate_hz, int max_tones_per_channel,
            const NotchParams& params = {});
  Eigen::Index channels() const noexcept { return bank_.lanes(); }
  const NotchParams& params() const noexcept { return params_; }
  // Throws if more tones than max_tones_per_channel or a tone outside (0, fs/2).
  void set_tones(Eigen::Index channel, const std::vector<double>& tones_hz);
  const std::vector<double>& tones(Eigen::Index channel) const;
  void reset() noexcept;
  void settle(Eigen::Index channel, double constant_input) noexcept;
  void step(Eigen::ArrayXd& inout) noexcept;
  std::complex<double> response(Eigen::Index channel, double frequency_hz) const;

 private:
  double fs_ = 1.0;
  int max_tones_ = 0;
  NotchParams params_;
  std::vector<std::vector<double>> tones_;
  std::vector<std::vector<Biquad>> sections_;
  BiquadCascadeBank bank_;
};

}  // namespace stmarray::mux
