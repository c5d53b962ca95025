#include "multiplexer/oscillator_bank.hpp"

#include <cmath>
#include <numbers>
#include <sstream>
#include <stdexcept>

namespace stmarray::mux {
namespace {

constexpr long double kTwoPiL = 2.0L * std::numbers::pi_v<long double>;
constexpr long double kTwoTo64 = 18446744073709551616.0L;

// Phase in turns, wrapped to [-0.5, 0.5), of phase0 + inc * n.
long double phase_turns(std::uint64_t inc_q64, std::uint64_t count, double phase0_rad) {
  const std::uint64_t acc = inc_q64 * count;  // wraps mod 2^64: whole turns drop out exactly
  long double t = static_cast<long double>(acc) / kTwoTo64 +
                  static_cast<long double>(phase0_rad) / kTwoPiL;
  t -= std::floor(t + 0.5L);
  return t;
}

}  // namespace

OscillatorBank::OscillatorBank(Eigen::Index n, double sample_rate_hz) : n_(n), fs_(sample_rate_hz) {
  if (n < 0) {
    std::ostringstream m;
    m << "OscillatorBank: n = " << n << " is invalid; it must be >= 0";
    throw std::invalid_argument(m.str());
  }
  if (!(std::isfinite(sample_rate_hz) && sample_rate_hz > 0.0)) {
    std::ostringstream m;
    m << "OscillatorBank: sample_rate_hz = " << sample_rate_hz
      << " is invalid; it must be finite and > 0";
    throw std::invalid_argument(m.str());
  }
  c_ = Eigen::ArrayXd::Ones(n);
  s_ = Eigen::ArrayXd::Zero(n);
  rc_ = Eigen::ArrayXd::Ones(n);
  rs_ = Eigen::ArrayXd::Zero(n);
  const auto un = static_cast<std::size_t>(n);
  f_hz_.assign(un, 0.0);
  phase0_.assign(un, 0.0);
  count_.assign(un, 0);
  next_resync_.assign(un, resync_interval_);
  inc_q64_.assign(un, 0);
}

void OscillatorBank::check_index(Eigen::Index k, const char* who) const {
  if (k < 0 || k >= n_) {
    std::ostringstream m;
    m << "OscillatorBank::" << who << ": oscillator index " << k << " is out of range [0, " << n_
      << ")";
    throw std::invalid_argument(m.str());
  }
}

void OscillatorBank::set_frequency(Eigen::Index k, double frequency_hz, double phase0_rad) {
  check_index(k, "set_frequency");
  if (!(std::isfinite(frequency_hz) && frequency_hz >= 0.0 && frequency_hz < 0.5 * fs_)) {
    std::ostringstream m;
    m << "OscillatorBank::set_frequency: frequency_hz = " << frequency_hz
      << " is invalid; it must lie in [0, " << 0.5 * fs_ << ") Hz (below Nyquist of "
      << fs_ << " Hz)";
    throw std::invalid_argument(m.str());
  }
  if (!std::isfinite(phase0_rad)) {
    std::ostringstream m;
    m << "OscillatorBank::set_frequency: phase0_rad = " << phase0_rad << " must be finite";
    throw std::invalid_argument(m.str());
  }
  const auto uk = static_cast<std::size_t>(k);
  f_hz_[uk] = frequency_hz;
  phase0_[uk] = phase0_rad;
  // f / fs < 1/2, so the tuning word is < 2^63 and fits a signed 64-bit round.
  const long double word =
      std::round(static_cast<long double>(frequency_hz) / fs_ * kTwoTo64);
  inc_q64_[uk] = static_cast<std::uint64_t>(word);
  const long double w = kTwoPiL * static_cast<long double>(inc_q64_[uk]) / kTwoTo64;
  rc_(k) = static_cast<double>(std::cos(w));
  rs_(k) = static_cast<double>(std::sin(w));
  count_[uk] = 0;
  next_resync_[uk] = resync_interval_;
  resync(k);
}

double OscillatorBank::frequency_hz(Eigen::Index k) const {
  check_index(k, "frequency_hz");
  return f_hz_[static_cast<std::size_t>(k)];
}

double OscillatorBank::phase0_rad(Eigen::Index k) const {
  check_index(k, "phase0_rad");
  return phase0_[static_cast<std::size_t>(k)];
}

void OscillatorBank::set_resync_interval(std::uint32_t samples) {
  if (samples == 0) {
    throw std::invalid_argument(
        "OscillatorBank::set_resync_interval: samples = 0 is invalid; it must be >= 1");
  }
  resync_interval_ = samples;
  for (std::size_t k = 0; k < next_resync_.size(); ++k) next_resync_[k] = count_[k] + samples;
}

void OscillatorBank::resync(Eigen::Index k) noexcept {
  const auto uk = static_cast<std::size_t>(k);
  const long double phi = kTwoPiL * phase_turns(inc_q64_[uk], count_[uk], phase0_[uk]);
  c_(k) = static_cast<double>(std::cos(phi));
  s_(k) = static_cast<double>(std::sin(phi));
}

void OscillatorBank::reset() noexcept {
  for (Eigen::Index k = 0; k < n_; ++k) {
    count_[static_cast<std::size_t>(k)] = 0;
    next_resync_[static_cast<std::size_t>(k)] = resync_interval_;
    resync(k);
  }
}

void OscillatorBank::step() noexcept { step(0, n_); }

void OscillatorBank::step(Eigen::Index begin, Eigen::Index end) noexcept {
  double* __restrict c = c_.data();
  double* __restrict s = s_.data();
  const double* __restrict rc = rc_.data();
  const double* __restrict rs = rs_.data();
  for (Eigen::Index k = begin; k < end; ++k) {
    const double cn = c[k] * rc[k] - s[k] * rs[k];
    const double sn = s[k] * rc[k] + c[k] * rs[k];
    const double g = 0.5 * (3.0 - cn * cn - sn * sn);
    c[k] = cn * g;
    s[k] = sn * g;
  }
  std::uint64_t* __restrict count = count_.data();
  const std::uint64_t* __restrict next = next_resync_.data();
  // Count and test in SIMD lanes; re-seed (rare: once per resync_interval) on the scalar path.
  std::uint64_t due = 0;
  for (Eigen::Index k = begin; k < end; ++k) {
    ++count[k];
    due |= count[k] == next[k] ? 1u : 0u;
  }
  if (due == 0) return;
  for (Eigen::Index k = begin; k < end; ++k) {
    if (count_[static_cast<std::size_t>(k)] != next_resync_[static_cast<std::size_t>(k)]) continue;
    next_resync_[static_cast<std::size_t>(k)] += resync_interval_;
    resync(k);
  }
}

double OscillatorBank::exact_phase_rad(Eigen::Index k) const {
  check_index(k, "exact_phase_rad");
  const auto uk = static_cast<std::size_t>(k);
  return static_cast<double>(kTwoPiL * phase_turns(inc_q64_[uk], count_[uk], phase0_[uk]));
}

}  // namespace stmarray::mux
