#pragma once
// NaiveArrayEngine: the frozen reference engine that bench_engine measures ArrayEngine against.
//
// ============================== FROZEN BASELINE: NEVER OPTIMISE ==============================
// Written once, the obvious way, and kept as it is: its speed is the denominator of every
// ratio_vs_naive the benchmarks report, so making it faster (or slower) silently rescales every
// published ratio. Do not vectorise it, restructure it into arrays, replace std::sin/std::exp,
// or inline its blocks. Change it only to fix a physics or control bug that the optimised engine
// also had fixed, and say so in the commit message.
// ==============================================================================================
//
// Same physics and control as SimulatedTipBank + ArrayEngine (tips/simulated_tip_bank.hpp,
// core/engine/array_engine.hpp), implemented as a std::vector of per-tip objects, in double, one
// tip at a time, with a (mostly virtual) call per block per sample. Per sample n, T = 1/fs
// (default 10 us):
//
//   per tip k (phase from its own sample counter, n0_k = sample of its last set_modulation):
//     s, c    = std::sin, std::cos(2 pi f_k (n - n0_k) T)        oscillator (no phasor)
//     u_cmd   = u_k + [modulation on] z_mod s                      (V)
//     dac     = Q20(u_cmd) on +-10 V                               DAC (V)
//     x[n+1]  = Phi x[n] + Gamma k s_z v_hv[n] + L w[n]            piezo actuator, state (z m, z'
//     m/s):
//               exact ZOH of m z'' + c z' + k z = F, F = k s_z v_hv; thermal force noise with the
//               Van Loan covariance (L its Cholesky factor, w two N(0,1) per sample)
//     v_hv    = a v_hv + (1 - a) G_h dac,  a = exp(-2 pi f_h T)    HV amplifier (acts next sample)
//     h, phi, sigma = surface.sample(x0_k, y0_k)                   virtual call per tip
//     gap     = base_k - z_k - h;   i = sigma V_b std::exp(-10.25 sqrt(phi) gap)            (nm, A)
//     i_node  = i + sqrt(e |i| fs) N(0,1)                           shot noise (A)
//   per channel c (tips summed into channels exactly like the optimised bank):
//     I_c     = sum_{k on c} i_node,k + d sqrt(fs/2) N(0,1)         preamp input noise (A)
//     y_c     = a_p y_c + (1 - a_p) R I_c;  V_c = Q20(y_c)          first-order preamp, ADC (V)
//     Vn_c    = notch_c(V_c)    notches at h f for every tone on c, h = 1..5 (std::vector<Biquad>)
//   per tip k on channel c:
//     ac = HPF(V_c);  X' = LPF(ac s), Y' = LPF(ac c);  X + jY = (X' + jY') / H_hpf(f_k)
//     ln A = ln max(2 sqrt(X^2 + Y^2), 1e-300) - ln R                (A, raw lock-in amplitude)
//     ln|i| = ln(|Vn_c| / R)  (floor -690)
//     constant di/dz: e = ln A_sp - ln A;  crash if ln A - ln A_sp > 3.4 for 3 samples, or the
//       channel clipped for 50;  PI (Tustin) I += k_i T (e + e_prev) / 2, u = I + k_p e, clamped to
//       [u_min, u_max] by integrator clamping, exactly as core/loop/pi_bank.hpp
//     block sums of u, Vn_c / R, A, e and |Vn_c| / R (dedicated: through a copy of the lock-in LPF)
//
// Coefficients come from the library's designs at set-up only (mux::design_lowpass,
// design_highpass_first_order, design_notch, Biquad::response; sim::derive_seed); the actuator's
// Phi, Gamma and L are computed from matrix exponentials (naive_blocks.hpp). Nothing from sim/ or
// multiplexer/ is called while stepping except sim::Rng::normal() and the surface's virtual
// sample(). The blocks (one virtual step() each) live in naive_blocks.hpp.
//
// Seeds follow SimulatedTipBank: tip k (global id g = first_tip_id + k) draws thermal noise from
// derive_seed(seed, 8 g + 1) and shot noise from derive_seed(seed, 8 g + 2); channel c's preamp
// from derive_seed(seed, 8 g_first + 3), g_first the global id of its first tip.
//
// Scope (what the benchmark needs; anything else is refused at construction): piezotube
// actuators, first-order preamps, no crosstalk, no lateral calibration errors, tips at their
// grid origins (no lateral motion), loop modes withdrawn and constant di/dz. No approach or
// switch-over procedures: a caller engages di/dz directly (engage_didz).
//
// Units: V, A, nm at the tip (SI inside the actuator), Hz, s.

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <complex>
#include <cstdint>
#include <functional>
#include <memory>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "core/engine/array_engine.hpp"
#include "multiplexer/biquad.hpp"
#include "multiplexer/channel_topology.hpp"
#include "sim/random.hpp"
#include "sim/surface.hpp"
#include "sim/units.hpp"
#include "tests/benchmarks/naive/naive_blocks.hpp"
#include "tips/simulated_tip_bank.hpp"

namespace stmarray::engine::naive {

enum class NaiveMode : std::uint8_t { withdrawn, constant_didz };

struct NaiveTip {
  // physics
  std::unique_ptr<FirstOrderLag> hv;
  std::unique_ptr<PiezoActuator> actuator;
  sim::Rng thermal_rng, shot_rng;
  double x_nm = 0.0, y_nm = 0.0, base_nm = 0.0, bias_V = 0.0;
  double z_nm = 0.0, gap_nm = 0.0, current_A = 0.0, node_current_A = 0.0, min_gap_nm = 1e300;
  std::int64_t contact_samples = 0;
  int channel = 0;
  // DSP and control
  SinCosOscillator osc;
  double sin_now = 0.0, cos_now = 1.0;  // this sample's reference, for modulation and lock-in
  LockIn lock_in;
  mux::LockInParams lock_in_params;
  double modulation_V = 0.0;
  bool modulation_on = false;
  NaiveMode mode = NaiveMode::withdrawn;
  PiController pi;
  double ki_V_per_s = 1.0, omega_c_rad_s = 1e4;
  double ln_setpoint = 0.0, u = 0.0, u_cmd = 0.0, error = 0.0;
  double ln_current = 0.0, ln_didz = 0.0;
  int crash_count = 0, sat_count = 0;
  std::unique_ptr<Block> matched_lpf;  // dedicated channels only
  // block sums and means
  double acc_u = 0, acc_i = 0, acc_a = 0, acc_e = 0, acc_dc = 0;
  double blk_u = 0, blk_i = 0, blk_a = 0, blk_e = 0, blk_dc = 0;
};

struct NaiveChannel {
  std::unique_ptr<FirstOrderLag> preamp;
  std::unique_ptr<Block> notch;
  sim::Rng rng;
  std::vector<int> tips;
  double gain_V_per_A = 1e9, noise_sigma_A = 0.0;
  double current_A = 0.0, V = 0.0, notch_V = 0.0;
  bool saturated = false;
};

// ---------------------------------------------------------------------------------------------

class NaiveArrayEngine {
 public:
  using BlockCallback = std::function<void(const NaiveArrayEngine&)>;

  NaiveArrayEngine(const tips::SimulatedTipBankConfig& bank,
                   std::shared_ptr<const sim::Surface> surface, const EngineConfig& engine = {})
      : bank_(bank), engine_(engine), surface_(std::move(surface)) {
    bank_.validate();
    if (!surface_) throw std::invalid_argument("NaiveArrayEngine: a surface is required");
    fs_ = bank_.sample_rate_hz;
    engine_.validate(fs_);
    refuse_unsupported();
    thermal_on_ = bank_.thermal_noise && bank_.actuator.temperature_K > 0.0;
    n_ = bank_.n_tips;
    const mux::ChannelTopology topo =
        bank_.topology.n_tips() ? bank_.topology : mux::ChannelTopology::dedicated(n_);
    dedicated_ = topo.is_dedicated();
    // The simulated bank keeps 0.1 V of the DAC range free for the modulation.
    u_min_ = -bank_.dac.range_V + 0.1;
    u_max_ = bank_.dac.range_V - 0.1;

    const int cols = bank_.grid_cols > 0
                         ? bank_.grid_cols
                         : static_cast<int>(std::ceil(std::sqrt(static_cast<double>(n_))));
    const PiezoZoh zoh = discretise_piezo(bank_.actuator, fs_, bank_.thermal_noise);
    const double hv_a = std::exp(-kTwoPi * bank_.hv_amplifier.pole_hz / fs_);
    const double hv_b =
        -std::expm1(-kTwoPi * bank_.hv_amplifier.pole_hz / fs_) * bank_.hv_amplifier.gain;
    const double dac0 = bank_.quantization ? quantize(bank_.dac, u_min_) : u_min_;

    tips_.resize(static_cast<std::size_t>(n_));
    for (Eigen::Index k = 0; k < n_; ++k) {
      NaiveTip& t = tips_[static_cast<std::size_t>(k)];
      const Eigen::Index g = bank_.first_tip_id + k;
      const auto id = static_cast<std::uint64_t>(g);
      if (!bank_.origin_nm.empty()) {
        t.x_nm = bank_.origin_nm[static_cast<std::size_t>(k)].x();
        t.y_nm = bank_.origin_nm[static_cast<std::size_t>(k)].y();
      } else {
        t.x_nm = static_cast<double>(g % cols) * bank_.pitch_nm;
        t.y_nm = static_cast<double>(g / cols) * bank_.pitch_nm;
      }
      t.channel = topo.channel_of(k);
      t.bias_V = bank_.bias_V;
      const double v0 = bank_.hv_amplifier.gain * dac0;
      t.hv = std::make_unique<FirstOrderLag>(hv_a, hv_b, v0);
      t.actuator = std::make_unique<PiezoActuator>(zoh, v0);
      t.thermal_rng.seed(sim::derive_seed(bank_.seed, id * 8 + 1));
      t.shot_rng.seed(sim::derive_seed(bank_.seed, id * 8 + 2));
      t.z_nm = t.actuator->z_nm();
      t.base_nm = bank_.initial_gap_nm + t.z_nm + surface_->sample(t.x_nm, t.y_nm).height_nm;
      t.modulation_V = engine_.modulation_amplitude_V;
      t.u = u_min_;
      t.pi.u_min = u_min_;
      t.pi.u_max = u_max_;
      t.pi.integral = 0.0;
    }
    channels_.resize(static_cast<std::size_t>(topo.n_channels()));
    const double pa = std::exp(-kTwoPi * bank_.preamp.cutoff_hz / fs_);
    const double pb =
        -std::expm1(-kTwoPi * bank_.preamp.cutoff_hz / fs_) * bank_.preamp.gain_V_per_A;
    for (Eigen::Index c = 0; c < topo.n_channels(); ++c) {
      NaiveChannel& ch = channels_[static_cast<std::size_t>(c)];
      ch.tips = topo.tips_on(c);
      ch.preamp = std::make_unique<FirstOrderLag>(pa, pb, 0.0);
      ch.gain_V_per_A = pb / (1.0 - pa);  // DC gain of the discrete preamp
      const double d = bank_.preamp.input_noise_A_per_rtHz;
      ch.noise_sigma_A = bank_.preamp_noise ? std::sqrt(d * d * fs_ * 0.5) : 0.0;
      const auto first = static_cast<std::uint64_t>(bank_.first_tip_id + ch.tips.front());
      ch.rng.seed(sim::derive_seed(bank_.seed, first * 8 + 3));
    }
    // Default tones, as ArrayEngine chooses them: the configured frequency times
    // (1 + 0.37 slot) for the slot-th tip of a channel, capped at 0.45 fs.
    for (NaiveChannel& ch : channels_) {
      for (std::size_t j = 0; j < ch.tips.size(); ++j) {
        NaiveTip& t = tips_[static_cast<std::size_t>(ch.tips[j])];
        t.lock_in_params = engine_.lock_in;
        t.lock_in_params.frequency_hz = std::min(
            engine_.lock_in.frequency_hz * (1.0 + 0.37 * static_cast<double>(j)), 0.45 * fs_);
        configure_tone(t);
      }
    }
    for (std::size_t c = 0; c < channels_.size(); ++c) rebuild_notch(channels_[c]);
    for (NaiveTip& t : tips_) {
      t.pi.configure(t.ki_V_per_s, t.omega_c_rad_s, fs_);
      if (dedicated_) {
        const mux::LockInParams& p = t.lock_in_params;
        t.matched_lpf = std::make_unique<BiquadChain>(
            mux::design_lowpass(p.lpf_kind, p.lpf_order, p.lpf_cutoff_hz, fs_));
      }
    }
  }

  Eigen::Index n_tips() const noexcept { return n_; }
  Eigen::Index n_channels() const noexcept { return static_cast<Eigen::Index>(channels_.size()); }
  double sample_rate_hz() const noexcept { return fs_; }
  std::int64_t sample() const noexcept { return sample_; }
  double time_s() const noexcept { return static_cast<double>(sample_) / fs_; }

  // Tip's tone: oscillator (restarts at phase 0), lock-in reference (state zeroed) and the
  // notches on its channel (state zeroed), like ArrayEngine::set_modulation. amplitude_V < 0
  // keeps the present amplitude (initially EngineConfig::modulation_amplitude_V).
  void set_modulation(Eigen::Index tip, double frequency_hz, double amplitude_V = -1.0) {
    NaiveTip& t = at(tip);
    if (!(frequency_hz > 0.0 && frequency_hz < 0.5 * fs_))
      throw std::invalid_argument("NaiveArrayEngine: tip " + std::to_string(tip) +
                                  ": modulation frequency must be in (0, fs/2), got " +
                                  std::to_string(frequency_hz));
    if (amplitude_V >= 0.0) {
      if (!(amplitude_V < 1.0))
        throw std::invalid_argument("NaiveArrayEngine: modulation amplitude must be below 1 V");
      t.modulation_V = amplitude_V;
    }
    t.lock_in_params.frequency_hz = frequency_hz;
    configure_tone(t);
    rebuild_notch(channels_[static_cast<std::size_t>(t.channel)]);
  }
  double modulation_frequency_hz(Eigen::Index tip) const { return at(tip).osc.frequency_hz(); }
  double modulation_amplitude_V(Eigen::Index tip) const { return at(tip).modulation_V; }

  void set_didz_setpoint_A(Eigen::Index tip, double setpoint_A) {
    if (!(setpoint_A > 0.0 && setpoint_A < 1e-6))
      throw std::invalid_argument("NaiveArrayEngine: di/dz set-point must be in (0, 1 uA), got " +
                                  std::to_string(setpoint_A));
    at(tip).ln_setpoint = std::log(setpoint_A);
  }
  // Bumpless, like ZLoopBank::set_gains: keeps u and re-presets the integrator.
  void set_didz_gain(Eigen::Index tip, double ki_V_per_s, double omega_c_rad_s = 1e4) {
    if (!(ki_V_per_s > 0.0) || !(omega_c_rad_s > 0.0))
      throw std::invalid_argument("NaiveArrayEngine: ki_V_per_s and omega_c_rad_s must be > 0");
    NaiveTip& t = at(tip);
    t.ki_V_per_s = ki_V_per_s;
    t.omega_c_rad_s = omega_c_rad_s;
    t.pi.configure(ki_V_per_s, omega_c_rad_s, fs_);
    t.pi.preset(t.u, t.error);
  }
  // Engage constant di/dz from the present u, like ZLoopBank::engage_didz.
  void engage_didz(Eigen::Index tip, double ln_didz_now) {
    NaiveTip& t = at(tip);
    t.pi.configure(t.ki_V_per_s, t.omega_c_rad_s, fs_);
    t.pi.preset(t.u, t.ln_setpoint - ln_didz_now);
    t.mode = NaiveMode::constant_didz;
    t.crash_count = 0;
  }
  void withdraw(Eigen::Index tip) {
    NaiveTip& t = at(tip);
    t.mode = NaiveMode::withdrawn;
    t.u = u_min_;
  }
  bool engaged(Eigen::Index tip) const { return at(tip).mode == NaiveMode::constant_didz; }

  // One sample for every tip.
  void step() noexcept {
    const bool quant = bank_.quantization;
    for (NaiveTip& t : tips_) {
      double s = 0.0, c = 0.0;
      t.osc.at(sample_, s, c);
      t.sin_now = s;
      t.cos_now = c;
      t.u_cmd = t.u + (t.modulation_on ? t.modulation_V * s : 0.0);
      const double dac = quant ? quantize(bank_.dac, t.u_cmd) : std::clamp(t.u_cmd, u_min_, u_max_);
      const double drive = t.hv->output();
      t.z_nm = t.actuator->step(drive, thermal_on_ ? &t.thermal_rng : nullptr);
      t.hv->step(dac);
      const sim::SurfaceSample here = surface_->sample(t.x_nm, t.y_nm);
      t.gap_nm = t.base_nm - t.z_nm - here.height_nm;
      t.current_A = tunnel_current_A(t.gap_nm, here.barrier_eV, here.conductance_S, t.bias_V);
      if (t.gap_nm < t.min_gap_nm) t.min_gap_nm = t.gap_nm;
      if (t.gap_nm <= 0.0) ++t.contact_samples;
      t.node_current_A = t.current_A;
      if (bank_.shot_noise)
        t.node_current_A += shot_sigma_A(t.current_A, fs_) * t.shot_rng.normal();
    }
    const double rail = 0.999 * bank_.adc.range_V;
    for (NaiveChannel& ch : channels_) {
      double sum = 0.0;
      for (int k : ch.tips) sum += tips_[static_cast<std::size_t>(k)].node_current_A;
      ch.current_A = sum;
      double in = sum == sum ? sum : 0.0;
      if (ch.noise_sigma_A > 0.0) in += ch.noise_sigma_A * ch.rng.normal();
      const double y = ch.preamp->step(in);
      ch.V = quant ? quantize(bank_.adc, y) : std::clamp(y, -bank_.adc.range_V, bank_.adc.range_V);
      ch.saturated = std::abs(ch.V) >= rail;
      ch.notch_V = ch.notch ? ch.notch->step(ch.V) : ch.V;
    }
    for (std::size_t k = 0; k < tips_.size(); ++k) {
      NaiveTip& t = tips_[k];
      const NaiveChannel& ch = channels_[static_cast<std::size_t>(t.channel)];
      t.lock_in.step(ch.V, t.sin_now, t.cos_now);
      const double inv_r = 1.0 / ch.gain_V_per_A;
      const double ln_r = std::log(ch.gain_V_per_A);
      const double i_abs = std::abs(ch.notch_V) * inv_r;
      t.ln_current = i_abs > 1e-300 ? std::log(i_abs) : -690.0;
      t.ln_didz = t.lock_in.log_amplitude() - ln_r;
      step_loop(t, ch.saturated);
      t.acc_u += t.u;
      t.acc_e += t.error;
      t.acc_i += ch.notch_V * inv_r;
      t.acc_a += std::exp(t.ln_didz);
      t.acc_dc += t.matched_lpf ? t.matched_lpf->step(i_abs) : i_abs;
    }
    ++sample_;
  }

  // samples steps; every `decimation` samples the block means are formed and on_block called.
  void run(std::int64_t samples, std::int64_t decimation = 100,
           const BlockCallback& on_block = {}) {
    if (samples < 0 || decimation < 1)
      throw std::invalid_argument("NaiveArrayEngine::run: samples >= 0 and decimation >= 1");
    for (NaiveTip& t : tips_) t.acc_u = t.acc_i = t.acc_a = t.acc_e = t.acc_dc = 0.0;
    std::int64_t in_block = 0;
    for (std::int64_t i = 0; i < samples; ++i) {
      step();
      if (++in_block == decimation) {
        const double inv = 1.0 / static_cast<double>(in_block);
        for (NaiveTip& t : tips_) {
          t.blk_u = t.acc_u * inv;
          t.blk_i = t.acc_i * inv;
          t.blk_a = t.acc_a * inv;
          t.blk_e = t.acc_e * inv;
          t.blk_dc = t.acc_dc * inv;
          t.acc_u = t.acc_i = t.acc_a = t.acc_e = t.acc_dc = 0.0;
        }
        in_block = 0;
        if (on_block) on_block(*this);
      }
    }
  }

  // --- state and block means ---
  double u_V(Eigen::Index tip) const { return at(tip).u; }
  double gap_nm(Eigen::Index tip) const { return at(tip).gap_nm; }
  double junction_current_A(Eigen::Index tip) const { return at(tip).current_A; }
  double min_gap_nm(Eigen::Index tip) const { return at(tip).min_gap_nm; }
  double didz_raw_A(Eigen::Index tip) const { return std::exp(at(tip).ln_didz); }
  double channel_V(Eigen::Index channel) const {
    return channels_.at(static_cast<std::size_t>(channel)).V;
  }
  double block_u_V(Eigen::Index tip) const { return at(tip).blk_u; }
  double block_current_A(Eigen::Index tip) const { return at(tip).blk_i; }
  double block_didz_raw_A(Eigen::Index tip) const { return at(tip).blk_a; }
  double block_error(Eigen::Index tip) const { return at(tip).blk_e; }
  double block_matched_current_A(Eigen::Index tip) const { return at(tip).blk_dc; }

 private:
  void refuse_unsupported() const {
    auto no = [](const std::string& what) {
      throw std::invalid_argument("NaiveArrayEngine (frozen reference) supports " + what);
    };
    if (bank_.actuator.kind != sim::ActuatorKind::piezotube) no("piezotube actuators only");
    if (bank_.preamp.order != 1) no("first-order preamps only");
    if (bank_.crosstalk.mechanical_coupling != 0.0 || bank_.crosstalk.self_capacitance_F != 0.0 ||
        bank_.crosstalk.neighbour_capacitance_F != 0.0)
      no("no crosstalk (mechanical coupling and capacitances must be 0)");
    if (!bank_.lateral_error.empty()) no("no lateral calibration errors");
    if (kTwoPi * bank_.actuator.resonance_hz / fs_ > 10.0)
      no("actuator resonances below ~1.6 fs (w0 T <= 10)");
  }

  NaiveTip& at(Eigen::Index tip) {
    if (tip < 0 || tip >= n_)
      throw std::out_of_range("NaiveArrayEngine: tip " + std::to_string(tip) + " out of range");
    return tips_[static_cast<std::size_t>(tip)];
  }
  const NaiveTip& at(Eigen::Index tip) const {
    if (tip < 0 || tip >= n_)
      throw std::out_of_range("NaiveArrayEngine: tip " + std::to_string(tip) + " out of range");
    return tips_[static_cast<std::size_t>(tip)];
  }

  void configure_tone(NaiveTip& t) {
    const mux::LockInParams& p = t.lock_in_params;
    p.validate(fs_);
    t.osc.set(p.frequency_hz, fs_, sample_);
    t.lock_in.hpf.reset();
    std::complex<double> h_hp = 1.0;
    if (p.hpf_cutoff_hz > 0.0) {
      const mux::Biquad hp = mux::design_highpass_first_order(p.hpf_cutoff_hz, fs_);
      h_hp = hp.response(p.frequency_hz, fs_);
      t.lock_in.hpf = std::make_unique<BiquadChain>(std::vector<mux::Biquad>{hp});
    }
    const std::vector<mux::Biquad> lpf =
        mux::design_lowpass(p.lpf_kind, p.lpf_order, p.lpf_cutoff_hz, fs_);
    t.lock_in.lpf_x = std::make_unique<BiquadChain>(lpf);
    t.lock_in.lpf_y = std::make_unique<BiquadChain>(lpf);
    const std::complex<double> corr = 1.0 / h_hp;
    t.lock_in.corr_re = corr.real();
    t.lock_in.corr_im = corr.imag();
    t.lock_in.x = t.lock_in.y = 0.0;
  }

  // Notches at h f (folded about Nyquist), h = 1..harmonics, for every tone on the channel;
  // coincident notches built once, none at DC or Nyquist.
  void rebuild_notch(NaiveChannel& ch) {
    const mux::NotchParams& np = engine_.notch;
    const double same_hz = 1e-9 * fs_;
    std::vector<double> centres;
    std::vector<mux::Biquad> sections;
    for (int k : ch.tips) {
      const double f = tips_[static_cast<std::size_t>(k)].lock_in_params.frequency_hz;
      for (int h = 1; h <= np.harmonics; ++h) {
        double g = std::fmod(h * f, fs_);
        if (g > 0.5 * fs_) g = fs_ - g;
        if (g < same_hz || g > 0.5 * fs_ - same_hz) continue;
        bool duplicate = false;
        for (double c : centres) duplicate = duplicate || std::abs(c - g) < same_hz;
        if (duplicate) continue;
        centres.push_back(g);
        sections.push_back(mux::design_notch(g, np.bandwidth_hz, np.depth_db, fs_));
      }
    }
    ch.notch = std::make_unique<BiquadChain>(std::move(sections));
  }

  void step_loop(NaiveTip& t, bool channel_saturated) noexcept {
    if (t.mode == NaiveMode::constant_didz) {
      const double over = t.ln_didz - t.ln_setpoint;
      t.crash_count = over > 3.4 ? t.crash_count + 1 : 0;
      bool trip = t.crash_count >= 3;
      if (!trip) {
        t.sat_count = channel_saturated ? t.sat_count + 1 : 0;
        trip = t.sat_count >= 50;
      }
      if (trip) {
        t.mode = NaiveMode::withdrawn;
        t.u = u_min_;
      } else {
        t.error = t.ln_setpoint - t.ln_didz;
        t.u = t.pi.step(t.error);
      }
    } else {
      t.u = u_min_;
    }
    t.modulation_on = t.mode == NaiveMode::constant_didz;
  }

  tips::SimulatedTipBankConfig bank_;
  EngineConfig engine_;
  std::shared_ptr<const sim::Surface> surface_;
  Eigen::Index n_ = 0;
  double fs_ = 1e5;
  double u_min_ = -10.0, u_max_ = 10.0;
  bool dedicated_ = true;
  bool thermal_on_ = false;
  std::int64_t sample_ = 0;
  std::vector<NaiveTip> tips_;
  std::vector<NaiveChannel> channels_;
};

}  // namespace stmarray::engine::naive
