#include "multiplexer/notch_bank.hpp"

#include <cmath>
#include <sstream>
#include <stdexcept>

namespace stmarray::mux {

void NotchParams::validate() const {
  if (harmonics < 1 || harmonics > 100) {
    std::ostringstream m;
    m << "NotchParams: harmonics = " << harmonics << " is invalid; it must lie in 1..100";
    throw std::invalid_argument(m.str());
  }
  if (!(std::isfinite(bandwidth_hz) && bandwidth_hz > 0.0)) {
    std::ostringstream m;
    m << "NotchParams: bandwidth_hz = " << bandwidth_hz << " is invalid; it must be finite and > 0";
    throw std::invalid_argument(m.str());
  }
  if (std::isnan(depth_db) || depth_db <= 0.0) {
    std::ostringstream m;
    m << "NotchParams: depth_db = " << depth_db
      << " is invalid; it must be > 0 dB, or +infinity for true zeros";
    throw std::invalid_argument(m.str());
  }
}

NotchBank::NotchBank(Eigen::Index n_channels, double sample_rate_hz, int max_tones_per_channel,
                     const NotchParams& params)
    : fs_(sample_rate_hz), max_tones_(max_tones_per_channel), params_(params) {
  params.validate();
  if (n_channels < 0) {
    std::ostringstream m;
    m << "NotchBank: n_channels = " << n_channels << " is invalid; it must be >= 0";
    throw std::invalid_argument(m.str());
  }
  if (!(std::isfinite(sample_rate_hz) && sample_rate_hz > 0.0)) {
    std::ostringstream m;
    m << "NotchBank: sample_rate_hz = " << sample_rate_hz << " must be finite and > 0";
    throw std::invalid_argument(m.str());
  }
  if (max_tones_per_channel < 1) {
    std::ostringstream m;
    m << "NotchBank: max_tones_per_channel = " << max_tones_per_channel
      << " is invalid; it must be >= 1";
    throw std::invalid_argument(m.str());
  }
  if (params.bandwidth_hz >= 0.5 * sample_rate_hz) {
    std::ostringstream m;
    m << "NotchBank: bandwidth_hz = " << params.bandwidth_hz << " must be below Nyquist ("
      << 0.5 * sample_rate_hz << " Hz)";
    throw std::invalid_argument(m.str());
  }
  const auto n = static_cast<std::size_t>(n_channels);
  tones_.assign(n, {});
  centres_.assign(n, {});
  sections_.assign(n, {});
  bank_ = BiquadCascadeBank(n_channels, max_tones_per_channel * params.harmonics);
}

void NotchBank::check_channel(Eigen::Index channel, const char* who) const {
  if (channel < 0 || channel >= channels()) {
    std::ostringstream m;
    m << "NotchBank::" << who << ": channel " << channel << " is out of range [0, " << channels()
      << ")";
    throw std::invalid_argument(m.str());
  }
}

void NotchBank::set_tones(Eigen::Index channel, const std::vector<double>& tones_hz) {
  check_channel(channel, "set_tones");
  if (static_cast<int>(tones_hz.size()) > max_tones_) {
    std::ostringstream m;
    m << "NotchBank::set_tones: " << tones_hz.size() << " tones given for channel " << channel
      << " but this bank was built for at most max_tones_per_channel = " << max_tones_;
    throw std::invalid_argument(m.str());
  }
  for (double f : tones_hz) {
    if (!(std::isfinite(f) && f > 0.0 && f < 0.5 * fs_)) {
      std::ostringstream m;
      m << "NotchBank::set_tones: tone " << f << " Hz is invalid; tones must lie in (0, "
        << 0.5 * fs_ << ") Hz";
      throw std::invalid_argument(m.str());
    }
  }
  // Two notches closer than this are the same notch (harmonics of related tones coincide).
  const double same_hz = 1e-9 * fs_;
  std::vector<double> centres;
  std::vector<Biquad> sections;
  for (double f : tones_hz) {
    for (int h = 1; h <= params_.harmonics; ++h) {
      double g = std::fmod(h * f, fs_);
      if (g > 0.5 * fs_) g = fs_ - g;
      if (g < same_hz || g > 0.5 * fs_ - same_hz) continue;
      bool duplicate = false;
      for (double c : centres) duplicate = duplicate || std::abs(c - g) < same_hz;
      if (duplicate) continue;
      centres.push_back(g);
      sections.push_back(design_notch(g, params_.bandwidth_hz, params_.depth_db, fs_));
    }
  }
  bank_.set_lane(channel, sections);
  const auto c = static_cast<std::size_t>(channel);
  tones_[c] = tones_hz;
  centres_[c] = std::move(centres);
  sections_[c] = std::move(sections);
}

const std::vector<double>& NotchBank::tones(Eigen::Index channel) const {
  check_channel(channel, "tones");
  return tones_[static_cast<std::size_t>(channel)];
}

std::vector<double> NotchBank::notch_frequencies_hz(Eigen::Index channel) const {
  check_channel(channel, "notch_frequencies_hz");
  return centres_[static_cast<std::size_t>(channel)];
}

void NotchBank::reset() noexcept { bank_.reset(); }

void NotchBank::settle(Eigen::Index channel, double constant_input) noexcept {
  bank_.settle_lane(channel, constant_input);
}

void NotchBank::step(Eigen::ArrayXd& inout) noexcept { bank_.step(inout); }

void NotchBank::step(Eigen::ArrayXd& inout, Eigen::Index begin, Eigen::Index end) noexcept {
  bank_.step(inout, begin, end);
}

std::complex<double> NotchBank::response(Eigen::Index channel, double frequency_hz) const {
  check_channel(channel, "response");
  return cascade_response(sections_[static_cast<std::size_t>(channel)], frequency_hz, fs_);
}

}  // namespace stmarray::mux
