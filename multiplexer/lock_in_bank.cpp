#include "multiplexer/lock_in_bank.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>

namespace stmarray::mux {
namespace {

void check_band(const char* name, double f_hz, double fs, bool allow_zero) {
  const bool ok = std::isfinite(f_hz) && ((allow_zero && f_hz == 0.0) || f_hz > 0.0) &&
                  f_hz < 0.5 * fs;
  if (!ok) {
    std::ostringstream m;
    m << "LockInParams: " << name << " = " << f_hz << " Hz is invalid; it must lie in "
      << (allow_zero ? "{0} or " : "") << "(0, " << 0.5 * fs
      << ") Hz (below Nyquist for sample_rate_hz = " << fs << ")";
    throw std::invalid_argument(m.str());
  }
}

}  // namespace

void LockInParams::validate(double sample_rate_hz) const {
  if (!(std::isfinite(sample_rate_hz) && sample_rate_hz > 0.0)) {
    std::ostringstream m;
    m << "LockInParams: sample_rate_hz = " << sample_rate_hz << " must be finite and > 0";
    throw std::invalid_argument(m.str());
  }
  check_band("frequency_hz", frequency_hz, sample_rate_hz, false);
  check_band("lpf_cutoff_hz", lpf_cutoff_hz, sample_rate_hz, false);
  check_band("hpf_cutoff_hz", hpf_cutoff_hz, sample_rate_hz, true);
  // The mixer puts the tone's second harmonic at 2f on the output, the LPF's to remove; with its
  // cutoff at f or above it passes (a 5 kHz LPF on a 2 kHz tone read ripple 1.7x the mean and a
  // barrier of 174 eV). An AC-coupling HPF at the tone or above takes the tone out with the DC.
  if (!(lpf_cutoff_hz < 0.5 * frequency_hz)) {
    std::ostringstream m;
    m << "LockInParams: lpf_cutoff_hz = " << lpf_cutoff_hz << " Hz must be below " << 0.5 * frequency_hz
      << " Hz, half the " << frequency_hz << " Hz tone: the LPF removes the mixer's ripple at twice the tone, "
      << 2.0 * frequency_hz << " Hz";
    throw std::invalid_argument(m.str());
  }
  if (!(hpf_cutoff_hz < 0.5 * frequency_hz)) {
    std::ostringstream m;
    m << "LockInParams: hpf_cutoff_hz = " << hpf_cutoff_hz << " Hz must be below " << 0.5 * frequency_hz
      << " Hz, half the " << frequency_hz << " Hz tone: the AC-coupling HPF removes the DC and must pass the tone";
    throw std::invalid_argument(m.str());
  }
  if (lpf_order < 1 || lpf_order > 8) {
    std::ostringstream m;
    m << "LockInParams: lpf_order = " << lpf_order << " is invalid; valid orders are 1..8";
    throw std::invalid_argument(m.str());
  }
  if (lpf_kind != LowpassKind::butterworth && lpf_kind != LowpassKind::rc_cascade) {
    throw std::invalid_argument(
        "LockInParams: lpf_kind is invalid; valid kinds are butterworth and rc_cascade");
  }
  {
    // The cutoff rule alone let a first-order LPF at 990 Hz read a 2 kHz tone's ripple (a
    // barrier of 122 eV): the LPF itself must take the ripple down by kMinRippleRejectionDb.
    constexpr double kMinRippleRejectionDb = 20.0;
    const double g = std::abs(cascade_response(
        design_lowpass(lpf_kind, lpf_order, lpf_cutoff_hz, sample_rate_hz), 2.0 * frequency_hz,
        sample_rate_hz));
    const double db = g > 0.0 ? -20.0 * std::log10(g) : 400.0;
    if (!(db >= kMinRippleRejectionDb)) {
      std::ostringstream m;
      m << "LockInParams: an order-" << lpf_order << " LPF at " << lpf_cutoff_hz
        << " Hz rejects the mixer's ripple at twice the tone (" << 2.0 * frequency_hz << " Hz) by "
        << db << " dB, less than the " << kMinRippleRejectionDb
        << " dB needed: lower lpf_cutoff_hz or raise lpf_order";
      throw std::invalid_argument(m.str());
    }
  }
}

LockInBank::LockInBank(Eigen::Index n_tips, double sample_rate_hz, const LockInParams& initial)
    : n_(n_tips), fs_(sample_rate_hz) {
  if (n_tips < 0) {
    std::ostringstream m;
    m << "LockInBank: n_tips = " << n_tips << " is invalid; it must be >= 0";
    throw std::invalid_argument(m.str());
  }
  initial.validate(sample_rate_hz);
  params_.assign(static_cast<std::size_t>(n_tips), initial);
  lpf_sections_.assign(static_cast<std::size_t>(n_tips), {});
  hpf_ = BiquadCascadeBank(n_tips, 1);
  lpf_x_ = BiquadCascadeBank(n_tips, kMaxLpfSections);
  lpf_y_ = BiquadCascadeBank(n_tips, kMaxLpfSections);
  for (auto* a : {&ac_, &mx_, &my_, &x_, &y_, &corr_im_}) a->setZero(n_tips);
  corr_re_.setOnes(n_tips);
  for (Eigen::Index k = 0; k < n_tips; ++k) configure(k, initial);
}

void LockInBank::check_tip(Eigen::Index tip, const char* who) const {
  if (tip < 0 || tip >= n_) {
    std::ostringstream m;
    m << "LockInBank::" << who << ": tip " << tip << " is out of range [0, " << n_ << ")";
    throw std::invalid_argument(m.str());
  }
}

void LockInBank::configure(Eigen::Index tip, const LockInParams& params) {
  check_tip(tip, "configure");
  params.validate(fs_);
  const auto k = static_cast<std::size_t>(tip);
  std::vector<Biquad> lpf =
      design_lowpass(params.lpf_kind, params.lpf_order, params.lpf_cutoff_hz, fs_);
  std::vector<Biquad> hpf;
  std::complex<double> h_hp = 1.0;
  if (params.hpf_cutoff_hz > 0.0) {
    hpf.push_back(design_highpass_first_order(params.hpf_cutoff_hz, fs_));
    h_hp = hpf[0].response(params.frequency_hz, fs_);
  }
  hpf_.set_lane(tip, hpf);
  lpf_x_.set_lane(tip, lpf);
  lpf_y_.set_lane(tip, lpf);
  const std::complex<double> corr = 1.0 / h_hp;
  corr_re_(tip) = corr.real();
  corr_im_(tip) = corr.imag();
  x_(tip) = y_(tip) = 0.0;
  params_[k] = params;
  lpf_sections_[k] = std::move(lpf);
}

const LockInParams& LockInBank::params(Eigen::Index tip) const {
  check_tip(tip, "params");
  return params_[static_cast<std::size_t>(tip)];
}

const std::vector<Biquad>& LockInBank::lpf_sections(Eigen::Index tip) const {
  check_tip(tip, "lpf_sections");
  return lpf_sections_[static_cast<std::size_t>(tip)];
}

void LockInBank::reset() noexcept {
  hpf_.reset();
  lpf_x_.reset();
  lpf_y_.reset();
  x_.setZero();
  y_.setZero();
}

void LockInBank::step(const Eigen::ArrayXd& input, const Eigen::ArrayXd& ref_sin,
                      const Eigen::ArrayXd& ref_cos) noexcept {
  step(input, ref_sin, ref_cos, 0, n_);
}

void LockInBank::step(const Eigen::ArrayXd& input, const Eigen::ArrayXd& ref_sin,
                      const Eigen::ArrayXd& ref_cos, Eigen::Index b, Eigen::Index e) noexcept {
  const Eigen::Index m = e - b;
  ac_.segment(b, m) = input.segment(b, m);
  hpf_.step(ac_, b, e);
  mx_.segment(b, m) = ac_.segment(b, m) * ref_sin.segment(b, m);
  my_.segment(b, m) = ac_.segment(b, m) * ref_cos.segment(b, m);
  lpf_x_.step(mx_, b, e);
  lpf_y_.step(my_, b, e);
  // (X + jY) / H_hp(f_ref): undo the AC coupling's gain and phase at the reference.
  x_.segment(b, m) = mx_.segment(b, m) * corr_re_.segment(b, m) - my_.segment(b, m) * corr_im_.segment(b, m);
  y_.segment(b, m) = my_.segment(b, m) * corr_re_.segment(b, m) + mx_.segment(b, m) * corr_im_.segment(b, m);
}

void LockInBank::amplitude(Eigen::ArrayXd& out) const noexcept {
  out = 2.0 * (x_.square() + y_.square()).sqrt();
}

void LockInBank::log_amplitude(Eigen::ArrayXd& out) const noexcept {
  out = (2.0 * (x_.square() + y_.square()).sqrt()).max(1e-300).log();
}

void LockInBank::phase_rad(Eigen::ArrayXd& out) const noexcept {
  out.resize(n_);
  for (Eigen::Index k = 0; k < n_; ++k) out(k) = std::atan2(y_(k), x_(k));
}

std::vector<double> LockInBank::step_response(Eigen::Index tip, double rel_tol) const {
  check_tip(tip, "step_response");
  if (!(rel_tol > 0.0 && rel_tol < 1.0)) {
    std::ostringstream m;
    m << "LockInBank::step_response: rel_tol = " << rel_tol << " is invalid; it must lie in (0, 1)";
    throw std::invalid_argument(m.str());
  }
  const auto& sections = lpf_sections_[static_cast<std::size_t>(tip)];
  // The slowest pole sets how long the tail can be; simulate well past it. Repeated poles
  // (rc_cascade) lengthen the tail polynomially, covered by the generous multiple.
  double r_max = 0.0;
  for (const Biquad& q : sections) {
    const std::complex<double> disc = std::sqrt(std::complex<double>(q.a1 * q.a1 - 4.0 * q.a2));
    r_max = std::max({r_max, std::abs(0.5 * (-q.a1 + disc)), std::abs(0.5 * (-q.a1 - disc))});
  }
  const double tau_samples = r_max > 0.0 ? -1.0 / std::log(r_max) : 1.0;
  const double want = tau_samples * (std::log(1.0 / rel_tol) + 60.0) + 64.0;
  const auto n_max = static_cast<long long>(std::min(want, 2e8));

  std::vector<double> s1(sections.size(), 0.0), s2(sections.size(), 0.0), h;
  std::size_t settled = 0;  // samples up to and including the last one outside rel_tol
  for (long long n = 0; n < n_max; ++n) {
    double x = 1.0;
    for (std::size_t i = 0; i < sections.size(); ++i) {
      const Biquad& q = sections[i];
      const double y = q.b0 * x + s1[i];
      s1[i] = q.b1 * x - q.a1 * y + s2[i];
      s2[i] = q.b2 * x - q.a2 * y;
      x = y;
    }
    h.push_back(x);
    if (std::abs(x - 1.0) > rel_tol) settled = h.size();
  }
  h.resize(settled);
  return h;
}

double LockInBank::settle_time_s(Eigen::Index tip, double rel_tol) const {
  check_tip(tip, "settle_time_s");
  if (!(rel_tol > 0.0 && rel_tol < 1.0)) {
    std::ostringstream m;
    m << "LockInBank::settle_time_s: rel_tol = " << rel_tol << " is invalid; it must lie in (0, 1)";
    throw std::invalid_argument(m.str());
  }
  // Output sample n is the response after n + 1 input samples of the step.
  return static_cast<double>(step_response(tip, rel_tol).size()) / fs_;
}

std::complex<double> LockInBank::lpf_response(Eigen::Index tip, double frequency_hz) const {
  check_tip(tip, "lpf_response");
  return cascade_response(lpf_sections_[static_cast<std::size_t>(tip)], frequency_hz, fs_);
}

}  // namespace stmarray::mux
