#include "sim/hv_amplifier_bank.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

#include "sim/units.hpp"

namespace stmarray::sim {

void HvAmplifierParams::validate() const {
  if (!std::isfinite(gain))
    throw std::invalid_argument("HvAmplifierParams: gain must be finite, got " +
                                std::to_string(gain));
  if (!(pole_hz > 0.0) || !std::isfinite(pole_hz))
    throw std::invalid_argument("HvAmplifierParams: pole_hz must be finite and > 0 Hz, got " +
                                std::to_string(pole_hz));
}

HvAmplifierBank::HvAmplifierBank(Eigen::Index n_tips, double sample_rate_hz)
    : sample_rate_hz_(sample_rate_hz) {
  if (n_tips < 0)
    throw std::invalid_argument("HvAmplifierBank: n_tips must be >= 0, got " +
                                std::to_string(n_tips));
  if (!(sample_rate_hz > 0.0) || !std::isfinite(sample_rate_hz))
    throw std::invalid_argument("HvAmplifierBank: sample_rate_hz must be finite and > 0, got " +
                                std::to_string(sample_rate_hz));
  params_.assign(static_cast<std::size_t>(n_tips), HvAmplifierParams{});
  a_.resize(n_tips);
  b_.resize(n_tips);
  v_ = Eigen::ArrayXd::Zero(n_tips);
  for (Eigen::Index k = 0; k < n_tips; ++k) configure(k, HvAmplifierParams{});
}

void HvAmplifierBank::configure(Eigen::Index tip, const HvAmplifierParams& params) {
  if (tip < 0 || tip >= a_.size())
    throw std::out_of_range("HvAmplifierBank::configure: tip " + std::to_string(tip) +
                            " out of range [0, " + std::to_string(a_.size()) + ")");
  params.validate();
  params_[static_cast<std::size_t>(tip)] = params;
  const double a = std::exp(-kTwoPi * params.pole_hz / sample_rate_hz_);
  a_[tip] = a;
  b_[tip] = -std::expm1(-kTwoPi * params.pole_hz / sample_rate_hz_) * params.gain;  // (1 - a) G
}

const HvAmplifierParams& HvAmplifierBank::params(Eigen::Index tip) const {
  if (tip < 0 || tip >= a_.size())
    throw std::out_of_range("HvAmplifierBank::params: tip " + std::to_string(tip) +
                            " out of range");
  return params_[static_cast<std::size_t>(tip)];
}

void HvAmplifierBank::reset(const Eigen::ArrayXd& u_V) {
  if (u_V.size() != v_.size())
    throw std::invalid_argument("HvAmplifierBank::reset: u_V has " + std::to_string(u_V.size()) +
                                " entries, the bank has " + std::to_string(v_.size()) + " tips");
  for (Eigen::Index k = 0; k < v_.size(); ++k)
    v_[k] = params_[static_cast<std::size_t>(k)].gain * u_V[k];
}

void HvAmplifierBank::step(const Eigen::ArrayXd& u_V) noexcept { step(u_V, 0, v_.size()); }

void HvAmplifierBank::step(const Eigen::ArrayXd& u_V, Eigen::Index begin, Eigen::Index end) noexcept {
  const double* a = a_.data();
  const double* b = b_.data();
  const double* u = u_V.data();
  double* v = v_.data();
  for (Eigen::Index k = begin; k < end; ++k) v[k] = a[k] * v[k] + b[k] * u[k];
}

std::complex<double> HvAmplifierBank::response(Eigen::Index tip, double frequency_hz) const {
  if (tip < 0 || tip >= a_.size())
    throw std::out_of_range("HvAmplifierBank::response: tip " + std::to_string(tip) +
                            " out of range");
  // V(z)/U(z) = b / (z - a) at z = exp(j w T): includes the one-sample delay of step().
  const std::complex<double> z = std::polar(1.0, kTwoPi * frequency_hz / sample_rate_hz_);
  return b_[tip] / (z - a_[tip]);
}

}  // namespace stmarray::sim
