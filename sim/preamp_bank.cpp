#include "sim/preamp_bank.hpp"

#include <cassert>
#include <cmath>
#include <stdexcept>
#include <string>
#include <unsupported/Eigen/MatrixFunctions>

#include "sim/noise.hpp"
#include "sim/units.hpp"

namespace stmarray::sim {

namespace {
constexpr std::uint64_t kDefaultSeedBase = 0x9EA3B0A7ULL;

// The exact ZOH of the preamp over channels [b, e), with the input noise sig * n added where
// sig > 0 (n null: no noise). Out of line over restrict pointers so it vectorises.
[[gnu::noinline]] void preamp_range(const double* __restrict in, const double* __restrict n,
                                    const double* __restrict sig, const double* __restrict p00,
                                    const double* __restrict p01, const double* __restrict p10,
                                    const double* __restrict p11, const double* __restrict g0,
                                    const double* __restrict g1, double* __restrict s0,
                                    double* __restrict s1, double* __restrict out, Eigen::Index b,
                                    Eigen::Index e) noexcept {
  if (n != nullptr) {
    for (Eigen::Index c = b; c < e; ++c) {
      const double x = in[c] == in[c] ? in[c] : 0.0;
      const double i = sig[c] > 0.0 ? x + sig[c] * n[c] : x;
      const double a = s0[c], bb = s1[c];
      s0[c] = p00[c] * a + p01[c] * bb + g0[c] * i;
      s1[c] = p10[c] * a + p11[c] * bb + g1[c] * i;
      out[c] = s0[c];
    }
  } else {
    for (Eigen::Index c = b; c < e; ++c) {
      const double i = in[c] == in[c] ? in[c] : 0.0;
      const double a = s0[c], bb = s1[c];
      s0[c] = p00[c] * a + p01[c] * bb + g0[c] * i;
      s1[c] = p10[c] * a + p11[c] * bb + g1[c] * i;
      out[c] = s0[c];
    }
  }
}
std::string num(double x) { return std::to_string(x); }
}  // namespace

void PreampParams::validate() const {
  if (!std::isfinite(gain_V_per_A) || gain_V_per_A == 0.0)
    throw std::invalid_argument(
        "PreampParams: gain_V_per_A must be finite and non-zero (1e9 = "
        "1 V/nA), got " +
        num(gain_V_per_A));
  if (!(cutoff_hz > 0.0) || !std::isfinite(cutoff_hz))
    throw std::invalid_argument("PreampParams: cutoff_hz must be finite and > 0, got " +
                                num(cutoff_hz));
  if (order != 1 && order != 2)
    throw std::invalid_argument("PreampParams: order must be 1 or 2, got " + std::to_string(order));
  if (order == 2 && (!(quality_factor > 0.0) || !std::isfinite(quality_factor)))
    throw std::invalid_argument(
        "PreampParams: quality_factor must be finite and > 0 for a "
        "second-order preamp (0.7071 = Butterworth), got " +
        num(quality_factor));
  if (!(input_noise_A_per_rtHz >= 0.0) || !std::isfinite(input_noise_A_per_rtHz))
    throw std::invalid_argument(
        "PreampParams: input_noise_A_per_rtHz must be finite and >= 0, "
        "got " +
        num(input_noise_A_per_rtHz));
}

PreampBank::PreampBank(Eigen::Index n_channels, double sample_rate_hz)
    : sample_rate_hz_(sample_rate_hz) {
  if (n_channels < 0)
    throw std::invalid_argument("PreampBank: n_channels must be >= 0, got " +
                                std::to_string(n_channels));
  if (!(sample_rate_hz > 0.0) || !std::isfinite(sample_rate_hz))
    throw std::invalid_argument("PreampBank: sample_rate_hz must be finite and > 0, got " +
                                num(sample_rate_hz));
  params_.assign(static_cast<std::size_t>(n_channels), PreampParams{});
  for (auto* a : {&out_V_, &s0_, &s1_, &p00_, &p01_, &p10_, &p11_, &g0_, &g1_, &noise_sigma_A_})
    a->setZero(n_channels);
  rng_ = RngBank(n_channels);
  noisy_.setZero(n_channels);
  draw_.setZero(n_channels);
  for (Eigen::Index c = 0; c < n_channels; ++c) {
    rng_.seed(c, derive_seed(kDefaultSeedBase, static_cast<std::uint64_t>(c)));
    configure(c, PreampParams{});
  }
}

Eigen::Index PreampBank::check(Eigen::Index channel, const char* where) const {
  if (channel < 0 || channel >= out_V_.size())
    throw std::out_of_range(std::string("PreampBank::") + where + ": channel " +
                            std::to_string(channel) + " out of range [0, " +
                            std::to_string(out_V_.size()) + ")");
  return channel;
}

void PreampBank::configure(Eigen::Index channel, const PreampParams& p) {
  const Eigen::Index c = check(channel, "configure");
  p.validate();
  params_[static_cast<std::size_t>(c)] = p;
  const double T = 1.0 / sample_rate_hz_, wp = kTwoPi * p.cutoff_hz;
  if (p.order == 1) {
    const double a = std::exp(-wp * T);
    p00_[c] = a;
    p01_[c] = p10_[c] = p11_[c] = 0.0;
    g0_[c] = -std::expm1(-wp * T) * p.gain_V_per_A;  // (1 - a) R
    g1_[c] = 0.0;
  } else {
    // State (y, y' / wp): y' = wp x1, x1' = -wp y - (wp/q) x1 + wp R i. ZOH by the matrix
    // exponential of the augmented [[A, B], [0, 0]] T, B for unit input (scaled back by wp R).
    Eigen::Matrix3d M = Eigen::Matrix3d::Zero();
    M(0, 1) = wp * T;
    M(1, 0) = -wp * T;
    M(1, 1) = -wp / p.quality_factor * T;
    M(1, 2) = T;
    const Eigen::Matrix3d E = M.exp();
    p00_[c] = E(0, 0);
    p01_[c] = E(0, 1);
    p10_[c] = E(1, 0);
    p11_[c] = E(1, 1);
    g0_[c] = E(0, 2) * wp * p.gain_V_per_A;
    g1_[c] = E(1, 2) * wp * p.gain_V_per_A;
  }
  noise_sigma_A_[c] =
      white_noise_sigma(p.input_noise_A_per_rtHz * p.input_noise_A_per_rtHz, sample_rate_hz_);
  noisy_[c] = noise_sigma_A_[c] > 0.0 ? 1 : 0;
  s0_[c] = s1_[c] = out_V_[c] = 0.0;
}

const PreampParams& PreampBank::params(Eigen::Index channel) const {
  return params_[static_cast<std::size_t>(check(channel, "params"))];
}

void PreampBank::set_seed(Eigen::Index channel, std::uint64_t seed) {
  rng_.seed(check(channel, "set_seed"), seed);
}

void PreampBank::set_noise(bool enabled) noexcept { noise_enabled_ = enabled; }

double PreampBank::input_noise_sigma_A(Eigen::Index channel) const {
  return noise_sigma_A_[check(channel, "input_noise_sigma_A")];
}

void PreampBank::reset(const Eigen::ArrayXd& current_A) {
  if (current_A.size() != out_V_.size())
    throw std::invalid_argument("PreampBank::reset: current_A has " +
                                std::to_string(current_A.size()) + " entries, the bank has " +
                                std::to_string(out_V_.size()) + " channels");
  for (Eigen::Index c = 0; c < out_V_.size(); ++c) {
    const double i = std::isfinite(current_A[c]) ? current_A[c] : 0.0;
    s0_[c] = params_[static_cast<std::size_t>(c)].gain_V_per_A * i;
    s1_[c] = 0.0;
  }
  out_V_ = s0_;
}

void PreampBank::step(const Eigen::ArrayXd& current_A) noexcept { step(current_A, 0, out_V_.size()); }

void PreampBank::step(const Eigen::ArrayXd& current_A, Eigen::Index begin, Eigen::Index end) noexcept {
  assert(current_A.size() == out_V_.size());
  const double* noise = nullptr;
  if (noise_enabled_) {
    // Channels without noise draw nothing (their draw is 0 and adds nothing).
    rng_.normal(draw_.data(), begin, end, noisy_.data());
    noise = draw_.data();
  }
  preamp_range(current_A.data(), noise, noise_sigma_A_.data(), p00_.data(), p01_.data(),
               p10_.data(), p11_.data(), g0_.data(), g1_.data(), s0_.data(), s1_.data(),
               out_V_.data(), begin, end);
}

std::complex<double> PreampBank::response_V_per_A(Eigen::Index channel, double frequency_hz) const {
  const Eigen::Index c = check(channel, "response_V_per_A");
  // Y(z) / I(z) = e1^T (zI - Phi)^{-1} Gamma at z = exp(j w T), including the one-sample delay.
  const std::complex<double> z = std::polar(1.0, kTwoPi * frequency_hz / sample_rate_hz_);
  const std::complex<double> det = (z - p00_[c]) * (z - p11_[c]) - p01_[c] * p10_[c];
  return ((z - p11_[c]) * g0_[c] + p01_[c] * g1_[c]) / det;
}

}  // namespace stmarray::sim
