#include "core/engine/array_engine.hpp"

#include "core/engine/bessel_ratio.hpp"
#include "core/engine/engine_stages.hpp"

#include <algorithm>
#include <cmath>
#include <complex>
#include <limits>
#include <stdexcept>
#include <string>

#include "multiplexer/tone_dealing.hpp"
#include "sim/units.hpp"

namespace stmarray::engine {


std::string ArrayEngine::tip_msg(Eigen::Index tip, const std::string& what) {
  return "tip " + std::to_string(tip) + ": " + what;
}

void EngineConfig::validate(double fs) const {
  lock_in.validate(fs);
  notch.validate();
  if (!(modulation_amplitude_V >= 0.0 && modulation_amplitude_V <= kModulationHeadroom_V))
    throw std::invalid_argument("engine: modulation_amplitude_V must be in [0, 0.1] V, got " +
                                num_text(modulation_amplitude_V));
  if (!(modulation_amplitude_nm >= 0.0 && modulation_amplitude_nm <= kMaxModulation_nm))
    throw std::invalid_argument("engine: modulation_amplitude_nm must be in [0, " +
                                num_text(kMaxModulation_nm) + "] nm (0 = from modulation_amplitude_V), got " +
                                num_text(modulation_amplitude_nm));
  if (!(modulation_ramp_s >= 0.0 && modulation_ramp_s <= 1.0))
    throw std::invalid_argument("engine: modulation_ramp_s must be in [0, 1] s, got " +
                                num_text(modulation_ramp_s));
  if (!(nominal_barrier_eV > 0.0 && nominal_barrier_eV < 20.0))
    throw std::invalid_argument("engine: nominal_barrier_eV must be in (0, 20) eV");
  if (!(cc_crossover_hz > 0.0) || !(didz_crossover_hz >= 0.0))
    throw std::invalid_argument("engine: cc_crossover_hz must be > 0 Hz and didz_crossover_hz >= 0 (0 = auto)");
  // A sampled PI loop crossing over near the sample rate (and far above any actuator's
  // resonance) only rings: 5 % of fs is already 5 kHz at the paper's 100 kHz.
  if (!(cc_crossover_hz <= 0.05 * fs) || !(didz_crossover_hz <= 0.05 * fs))
    throw std::invalid_argument("engine: loop crossovers must be at most 5 % of the sample rate (" +
                                num_text(0.05 * fs) + " Hz), got cc_crossover_hz = " + num_text(cc_crossover_hz) +
                                ", didz_crossover_hz = " + num_text(didz_crossover_hz));
  if (threads < 1 || threads > 256)
    throw std::invalid_argument("engine: threads must be in [1, 256], got " + std::to_string(threads));
  if (min_tips_per_thread < 1 || min_tips_per_thread_sample_by_sample < 1)
    throw std::invalid_argument(
        "engine: min_tips_per_thread and min_tips_per_thread_sample_by_sample must be >= 1");
  if (chunk_tips < 1)
    throw std::invalid_argument("engine: chunk_tips must be >= 1, got " + std::to_string(chunk_tips));
  if (max_block_samples < 1)
    throw std::invalid_argument("engine: max_block_samples must be >= 1, got " +
                                std::to_string(max_block_samples));
}

ArrayEngine::ArrayEngine(std::shared_ptr<tips::TipBank> bank, const EngineConfig& config)
    : bank_(std::move(bank)), config_(config) {
  if (!bank_) throw std::invalid_argument("ArrayEngine: a tip bank is required");
  n_ = bank_->n_tips();
  n_channels_ = bank_->n_channels();
  fs_ = bank_->sample_rate_hz();
  config_.validate(fs_);
  threads_ = config_.threads;

  const mux::ChannelTopology& topo = bank_->topology();
  channel_of_ = topo.channel_of_tip();
  osc_ = mux::OscillatorBank(n_, fs_);
  lock_in_ = mux::LockInBank(n_, fs_);
  notch_ = mux::NotchBank(n_channels_, fs_, static_cast<int>(topo.max_tips_per_channel()), config_.notch);
  // The bank's command range leaves kModulationHeadroom_V to the DAC rails, so the modulation
  // added on top of u is never clipped (a clipped sine shifts the DC current and loses the tone).
  loops_ = loop::ZLoopBank(n_, fs_, bank_->z_command_min_V(), bank_->z_command_max_V());
  for (Eigen::Index k = 0; k < n_; ++k) {
    loops_.set_shares_channel(k, topo.tips_on(topo.channel_of(k)).size() > 1);
    loops_.set_channel(k, topo.channel_of(k));
  }

  const auto zeros = Eigen::ArrayXd::Zero(n_);
  modulation_V_ = Eigen::ArrayXd::Constant(n_, config_.modulation_amplitude_V);
  envelope_ = Eigen::ArrayXd::Ones(n_);
  fade_V_ = fade_step_V_ = was_on_ = Eigen::ArrayXd::Zero(n_);
  ramp_step_ = config_.modulation_ramp_s > 0.0 ? 1.0 / (config_.modulation_ramp_s * fs_) : 1.0;
  u_ = Eigen::ArrayXd::Constant(n_, bank_->z_command_min_V());
  u_cmd_ = x_nm_ = y_nm_ = lock_in_in_ = coarse_nm_ = zeros;
  // No reading yet: "no signal" until the first sample (0 would read as 1 A).
  ln_current_A_ = ln_didz_A_ = Eigen::ArrayXd::Constant(n_, stages::kLnFloor);
  z_gain_nm_per_V_ = didz_scale_ = tip_mod_nm_ = requested_mod_nm_ = frequency_hz_ = held_dc_A_ = zeros;
  channel_V_ = notch_V_ = ln_channel_A_ = Eigen::ArrayXd::Zero(n_channels_);
  inv_gain_V_per_A_ = ln_gain_ = Eigen::ArrayXd::Zero(n_channels_);
  for (Eigen::Index c = 0; c < n_channels_; ++c) {
    const double r = std::abs(bank_->current_response_V_per_A(c, 0.0));
    if (!(r > 0)) throw std::invalid_argument("ArrayEngine: channel " + std::to_string(c) + " has zero gain");
    inv_gain_V_per_A_[c] = 1.0 / r;
    ln_gain_[c] = std::log(r);
  }
  modulation_on_ = channel_saturated_ = bank_fault_ = MaskArray::Zero(n_);
  chan_sat_ = MaskArray::Zero(n_channels_);
  acc_u_ = acc_i_ = acc_a_ = acc_e_ = acc_dc_ = blk_u_ = blk_i_ = blk_a_ = blk_e_ = blk_dc_ = zeros;
  dc_tmp_ = zeros;
  null_x_ = null_y_ = null_sum_x_ = null_sum_y_ = null_sum_drive_ = drive_V_ = zeros;
  null_on_ = null_clipped_ = MaskArray::Zero(n_);
  matched_dc_ = topo.is_dedicated();
  if (matched_dc_) dc_lpf_ = mux::BiquadCascadeBank(n_, 4);

  // Default tones: tips on one channel get evenly spread frequencies inside the lock-in band
  // only when the caller does not plan them; here every tip starts at the configured frequency
  // plus a per-channel-slot offset so a shared channel is at least separable. A frequency plan
  // (multiplexer/frequency_planner) should replace these for real work.
  for (Eigen::Index c = 0; c < n_channels_; ++c) {
    const auto& tips_on = topo.tips_on(c);
    for (std::size_t j = 0; j < tips_on.size(); ++j) {
      const Eigen::Index k = tips_on[j];
      lock_in_.configure(k, config_.lock_in);
      const double f = config_.lock_in.frequency_hz * (1.0 + 0.37 * static_cast<double>(j));
      frequency_hz_[k] = std::min(f, 0.45 * fs_);
      osc_.set_frequency(k, frequency_hz_[k]);
      mux::LockInParams p = config_.lock_in;
      p.frequency_hz = frequency_hz_[k];
      lock_in_.configure(k, p);
    }
  }
  for (Eigen::Index c = 0; c < n_channels_; ++c) refresh_notches(static_cast<int>(c));
  // Every tip gets the modulation amplitude at the tip that modulation_amplitude_V gives at the
  // configured reference frequency (the paper's 0.8 mV at 2 kHz -> ~0.05 nm), whatever its tone,
  // or modulation_amplitude_nm when that is set.
  for (Eigen::Index k = 0; k < n_; ++k) {
    const double a_ref =
        config_.modulation_amplitude_nm > 0.0
            ? config_.modulation_amplitude_nm
            : config_.modulation_amplitude_V *
                  std::abs(bank_->z_response_nm_per_V(k, config_.lock_in.frequency_hz));
    const double g = std::abs(bank_->z_response_nm_per_V(k, frequency_hz_[k]));
    if (!(a_ref <= kMaxModulation_nm))
      throw std::invalid_argument(tip_msg(
          k, "modulation_amplitude_V = " + num_text(config_.modulation_amplitude_V) + " V moves the tip " +
                 num_text(a_ref) + " nm at " + num_text(config_.lock_in.frequency_hz) +
                 " Hz, more than the " + num_text(kMaxModulation_nm) + " nm allowed (the paper's 0.8 mV moves "
                 "a piezotube tip 0.05 nm); give modulation_amplitude_nm for a depth at the tip"));
    if (config_.modulation_amplitude_nm > 0.0) {
      const std::string problem = modulation_problem(k, frequency_hz_[k], a_ref);
      if (!problem.empty())
        throw std::invalid_argument(tip_msg(k, "modulation_amplitude_nm = " + num_text(a_ref) + " nm " + problem));
    }
    if (g > 0) modulation_V_[k] = std::min(a_ref / g, kModulationHeadroom_V);
    requested_mod_nm_[k] = a_ref;
  }
  for (Eigen::Index k = 0; k < n_; ++k) {
    update_calibration(k);
    loops_.set_gains(k, designed_gains(k));
    schedule_gains(k);
    configure_matched_lpf(k);
  }
  // With mechanical coupling c, a tip retracting by d moves its neighbours by c d. A trip steps
  // back by what moves them kNeighbourStep_nm (already far out of tunnelling at c <= 1e-2), then
  // every withdrawal ramps at the speed that moves them at what their di/dz loops follow within
  // kNeighbourStep_nm (velocity constant ~ 2 pi f_c): no cascade of crashes along the chip.
  // The step is at least kOutOfTunnelling_nm (the current falls by e^-14 or more), whatever the
  // coupling: getting the crashed tip out comes first.
  const double c = bank_->mechanical_coupling();
  if (c > 0.0) {
    constexpr double kNeighbourStep_nm = 0.02, kOutOfTunnelling_nm = 1.0;
    for (Eigen::Index k = 0; k < n_; ++k) {
      const double fc = config_.didz_crossover_hz > 0 ? config_.didz_crossover_hz : 40.0;
      const double speed_nm_per_s = kTwoPi * fc * kNeighbourStep_nm / c;
      const double g = z_gain_nm_per_V_[k];
      if (g > 0)
        loops_.set_retraction(k, std::max(kNeighbourStep_nm / c, kOutOfTunnelling_nm) / g,
                              speed_nm_per_s / g);
    }
  }
}

void ArrayEngine::configure_matched_lpf(Eigen::Index k) {
  if (!matched_dc_) return;
  const mux::LockInParams& p = lock_in_.params(k);
  dc_lpf_.set_lane(k, mux::design_lowpass(p.lpf_kind, p.lpf_order, p.lpf_cutoff_hz, fs_));
}

ArrayEngine::~ArrayEngine() = default;

void ArrayEngine::check(Eigen::Index tip) const {
  if (tip < 0 || tip >= n_)
    throw std::out_of_range("tip index " + std::to_string(tip) + " out of range [0, " +
                            std::to_string(n_) + ")");
}

void ArrayEngine::require_idle(const char* what) const {
  if (busy_elsewhere())
    throw std::logic_error(std::string("ArrayEngine::") + what +
                           ": a run is stepping this engine in another thread; call it from the "
                           "run's progress callback or observer, or after the run returns");
}

void ArrayEngine::check_idle(Eigen::Index tip, const char* what) const {
  check(tip);
  require_idle(what);
}

void ArrayEngine::refresh_notches(int channel) {
  std::vector<double> tones;
  for (int k : bank_->topology().tips_on(channel)) tones.push_back(frequency_hz_[k]);
  notch_.set_tones(channel, tones);
}

std::vector<double> ArrayEngine::sensitivity_grid(Eigen::Index k) const {
  // The grid of stages::command_scaled's table, also the approach's speed profile.
  constexpr int P = stages::kModScalePoints;
  const double lo = bank_->z_command_min_V(), hi = bank_->z_command_max_V();
  std::vector<double> g(P);
  for (int i = 0; i < P; ++i)
    g[static_cast<std::size_t>(i)] = bank_->z_sensitivity_nm_per_V(k, lo + (hi - lo) * i / (P - 1.0));
  return g;
}

void ArrayEngine::update_calibration(Eigen::Index k) {
  const double f = frequency_hz_[k];
  const std::vector<double> g = sensitivity_grid(k);
  z_gain_nm_per_V_[k] = *std::max_element(g.begin(), g.end());
  tip_mod_nm_[k] = modulation_V_[k] * std::abs(bank_->z_response_nm_per_V(k, f));
  if (bank_->electrostatic_resonance_hz() > 0.0) {
    // The response above is at the present operating point; an electrostatic actuator's
    // response at f changes along the range (the V^2 law, and the electrostatic spring that
    // softens it more the further it extends), so the modulation voltage is scaled by
    // |G(f; now)| / |G(f; u)| wherever the loop holds the tip (capped by the DAC headroom);
    // the table holds the relative response |G(f; u)| / |G(f; now)|, which interpolates well.
    constexpr int P = stages::kModScalePoints;
    if (mod_response_.empty()) mod_response_.assign(static_cast<std::size_t>(n_) * P, 1.0);
    const double lo = bank_->z_command_min_V(), hi = bank_->z_command_max_V();
    const double r_now = std::abs(bank_->z_response_nm_per_V(k, f));
    const double cap = modulation_V_[k] > 0 ? kModulationHeadroom_V / modulation_V_[k] : 1.0;
    for (int i = 0; i < P; ++i) {
      const double r = std::abs(bank_->z_response_at_nm_per_V(k, f, lo + (hi - lo) * i / (P - 1.0)));
      mod_response_[static_cast<std::size_t>(k) * P + static_cast<std::size_t>(i)] =
          r > 0 && r_now > 0 ? std::max(r / r_now, 1.0 / cap) : 1.0;
    }
  }
  const double pre_f = std::abs(bank_->current_response_V_per_A(channel_of_[k], f));
  const double r = 1.0 / inv_gain_V_per_A_[channel_of_[k]];
  // raw (A) * R -> ADC volts; / |G_pre(f)| -> first-harmonic current (A); / a (m) -> A/m
  didz_scale_[k] = tip_mod_nm_[k] > 0 ? r / pre_f / (tip_mod_nm_[k] * 1e-9) : 0.0;
}

namespace {
bool same_lock_in(const mux::LockInParams& a, const mux::LockInParams& b) {
  return a.frequency_hz == b.frequency_hz && a.lpf_cutoff_hz == b.lpf_cutoff_hz &&
         a.lpf_order == b.lpf_order && a.lpf_kind == b.lpf_kind && a.hpf_cutoff_hz == b.hpf_cutoff_hz;
}
}  // namespace

void ArrayEngine::require_retunable(Eigen::Index tip, const char* what) const {
  // Retuning restarts the tip's lock-in (its filters start from zero) and rebuilds the notches
  // of its channel (their state restarts too). A loop fed by either would lose its signal for a
  // lock-in settling time and drive its tip into the surface: the tip's own loop reads its
  // lock-in in every mode but withdrawn and hold, and a channel mate in constant current (or
  // switching over) reads the notched channel current.
  const auto refuses = [&](Eigen::Index k, bool self) {
    const loop::ZMode m = loops_.mode(k);
    if (loops_.busy(k) || m == loop::ZMode::constant_current || m == loop::ZMode::switching_over)
      return true;
    return self && (m == loop::ZMode::constant_didz || m == loop::ZMode::approaching);
  };
  const auto say = [&](Eigen::Index k) {
    std::string m = tip_msg(tip, std::string("cannot ") + what + " while ");
    if (k == tip)
      m += "it is " + std::string(loop::to_string(loops_.mode(tip))) +
           ": that restarts its lock-in, and its loop would lose its feedback signal";
    else
      m += "tip " + std::to_string(k) + ", on the same current channel, is " +
           loop::to_string(loops_.mode(k)) +
           ": that restarts the channel's notch filters, which its loop reads";
    return m + "; withdraw or hold the tip first";
  };
  if (refuses(tip, true)) throw std::logic_error(say(tip));
  for (int k : bank_->topology().tips_on(channel_of_[tip]))
    if (k != tip && refuses(k, false)) throw std::logic_error(say(k));
}

void ArrayEngine::require_separable(Eigen::Index tip, const mux::LockInParams& p,
                                    SeparableFrom from) const {
  // Only the tones separate the tips of a shared channel: a mate's tone inside this tip's
  // lock-in passband (or this tone inside the mate's) would be read as di/dz. Refuse a tone
  // closer to a mate's than the LPFs reject by kMinSeparationDb. Engaging a tip checks every
  // mate; a retune of a sounding tone, the mates whose loops read their lock-ins now.
  constexpr double kMinSeparationDb = 20.0;
  const auto rejection_db = [&](const mux::LockInParams& q, double offset_hz) {
    const double g = std::abs(mux::cascade_response(
        mux::design_lowpass(q.lpf_kind, q.lpf_order, q.lpf_cutoff_hz, fs_), offset_hz, fs_));
    return g > 0 ? std::max(0.0, -20.0 * std::log10(g)) : 400.0;
  };
  for (int j : bank_->topology().tips_on(channel_of_[tip])) {
    if (j == tip) continue;
    const loop::ZMode mj = loops_.mode(j);
    const bool reads_lock_in = mj == loop::ZMode::constant_didz || mj == loop::ZMode::approaching ||
                               mj == loop::ZMode::switching_over;
    if (from == SeparableFrom::engaged_mates && !reads_lock_in) continue;
    const double offset = std::abs(p.frequency_hz - frequency_hz_[j]);
    // Engaging reads both lock-ins; a mate reads this tone through its own LPFs only.
    const double r = from == SeparableFrom::engaged_mates
                         ? rejection_db(lock_in_.params(j), offset)
                         : std::min(rejection_db(p, offset), rejection_db(lock_in_.params(j), offset));
    if (r < kMinSeparationDb) {
      const std::string where =
          offset == 0.0 ? "is tip " + std::to_string(j) + "'s tone too, on the same current channel"
                        : "is " + num_text(offset) + " Hz from tip " + std::to_string(j) + "'s " +
                              num_text(frequency_hz_[j]) +
                              " Hz on the same current channel, where the lock-in LPFs reject it by only " +
                              num_text(r) + " dB (at least " + num_text(kMinSeparationDb) + " dB needed)";
      const std::string what =
          from == SeparableFrom::every_mate
              ? ": the two tips could not be told apart; retune (plan_frequencies) before engaging it"
              : ": tip " + std::to_string(j) + " is " + loop::to_string(mj) +
                    " and its loop would read this tone as its own di/dz; pick another "
                    "frequency, or hold or withdraw tip " + std::to_string(j) + " first";
      throw std::invalid_argument(
          tip_msg(tip, "a tone at " + num_text(p.frequency_hz) + " Hz " + where + what));
    }
  }
}

// A tip's tone sounds (its modulation is on, at an amplitude above 0).
bool ArrayEngine::tone_sounds(Eigen::Index tip) const {
  return modulation_on_[tip] != 0 && modulation_V_[tip] > 0.0;
}

void ArrayEngine::set_lock_in(Eigen::Index tip, const mux::LockInParams& params) {
  check_idle(tip, "set_lock_in");
  mux::LockInParams p = params;
  p.validate(fs_);
  if (same_lock_in(p, lock_in_.params(tip))) return;
  require_retunable(tip, "reconfigure its lock-in");
  if (p.frequency_hz != frequency_hz_[tip])
    require_smooth_retune(tip, "retune its lock-in", p.frequency_hz, modulation_amplitude_V(tip));
  if (tone_sounds(tip)) require_separable(tip, p, SeparableFrom::engaged_mates);
  rebase_modulation(tip);  // the volts stay what the command has now
  const double per_A_before = predicted_didz_raw_A(tip, 1.0);
  lock_in_.configure(tip, p);
  clear_null(tip);  // measured in the old lock-in's frame
  // The same tone goes on untouched: set again, the oscillator restarted from phase 0, and a held
  // tip's sounding tone stepped and rang it up to 0.33 nm (10 nA on its channel) on a new LPF.
  if (p.frequency_hz != frequency_hz_[tip]) retune_tone(tip, p.frequency_hz);
  frequency_hz_[tip] = p.frequency_hz;
  refresh_notches(channel_of_[tip]);
  update_calibration(tip);
  requested_mod_nm_[tip] = tip_mod_nm_[tip];
  configure_matched_lpf(tip);
  rescale_held_setpoint(tip, per_A_before);
}

void ArrayEngine::apply_frequency_plan(const mux::FrequencyPlan& plan) {
  require_idle("apply_frequency_plan");
  const mux::ChannelTopology& topo = bank_->topology();
  if (static_cast<Eigen::Index>(plan.frequencies_hz.size()) < topo.max_tips_per_channel())
    throw std::invalid_argument("frequency plan has " + std::to_string(plan.frequencies_hz.size()) +
                                " tones but a channel holds " + std::to_string(topo.max_tips_per_channel()) +
                                " tips; plan for tips_per_channel = " +
                                std::to_string(topo.max_tips_per_channel()));
  if (plan.sample_rate_hz > 0 && std::abs(plan.sample_rate_hz - fs_) > 1e-6 * fs_)
    throw std::invalid_argument("frequency plan was made for " + num_text(plan.sample_rate_hz) +
                                " Hz sampling, the engine runs at " + num_text(fs_) + " Hz");
  // Every tip's new lock-in, validated, and whether anything changes, before anything does.
  const std::vector<int> tone =
      mux::deal_tones(topo, neighbour_lists(), static_cast<int>(plan.frequencies_hz.size()));
  std::vector<mux::LockInParams> next(static_cast<std::size_t>(n_));
  bool changes = false;
  for (Eigen::Index c = 0; c < n_channels_; ++c) {
    const auto& tips_on = topo.tips_on(c);
    for (std::size_t j = 0; j < tips_on.size(); ++j) {
      const Eigen::Index k = tips_on[j];
      mux::LockInParams p = lock_in_.params(k);
      p.frequency_hz = plan.frequencies_hz[static_cast<std::size_t>(tone[static_cast<std::size_t>(k)])];
      p.lpf_kind = plan.lpf_kind;
      p.lpf_order = plan.lpf_order;
      if (plan.lpf_cutoff_hz > 0) p.lpf_cutoff_hz = plan.lpf_cutoff_hz;
      p.validate(fs_);
      changes = changes || !same_lock_in(p, lock_in_.params(k));
      if (p.frequency_hz != frequency_hz_[k]) {
        // The volts the plan gives it (below): the same depth at the tip, capped by the headroom.
        const double g = std::abs(bank_->z_response_nm_per_V(k, p.frequency_hz));
        const double v = requested_mod_nm_[k] > 0 && g > 0 ? std::min(requested_mod_nm_[k] / g, kModulationHeadroom_V)
                                                           : modulation_amplitude_V(k);
        require_smooth_retune(k, "take a new tone from a frequency plan", p.frequency_hz, v);
      }
      next[static_cast<std::size_t>(k)] = p;
    }
  }
  if (!changes) {
    min_tone_offset_hz_ = plan.min_offset_hz;
    return;
  }
  // A plan also re-designs every loop's gains, so no tip may be using its loop.
  for (Eigen::Index k = 0; k < n_; ++k) {
    const loop::ZMode m = loops_.mode(k);
    if (m != loop::ZMode::withdrawn && m != loop::ZMode::hold)
      throw std::logic_error(tip_msg(k, std::string("cannot apply a frequency plan while it is ") +
                                            loop::to_string(m) +
                                            ": the plan restarts every lock-in and notch and "
                                            "re-designs the loop gains; withdraw or hold every tip "
                                            "first"));
  }
  for (Eigen::Index c = 0; c < n_channels_; ++c) {
    const auto& tips_on = topo.tips_on(c);
    for (std::size_t j = 0; j < tips_on.size(); ++j) {
      const Eigen::Index k = tips_on[j];
      const mux::LockInParams& p = next[static_cast<std::size_t>(k)];
      const double a_nm = requested_mod_nm_[k];  // not what an earlier plan may have capped
      rebase_modulation(k);
      const double per_A_before = predicted_didz_raw_A(k, 1.0);
      lock_in_.configure(k, p);
      retune_tone(k, p.frequency_hz);
      frequency_hz_[k] = p.frequency_hz;
      const double g = std::abs(bank_->z_response_nm_per_V(k, p.frequency_hz));
      if (a_nm > 0 && g > 0) modulation_V_[k] = std::min(a_nm / g, kModulationHeadroom_V);
      update_calibration(k);
      configure_matched_lpf(k);
      rescale_held_setpoint(k, per_A_before);
    }
    refresh_notches(static_cast<int>(c));
  }
  for (Eigen::Index k = 0; k < n_; ++k) loops_.set_gains(k, designed_gains(k));
  min_tone_offset_hz_ = plan.min_offset_hz;
}

mux::Neighbours ArrayEngine::neighbour_lists() const {
  mux::Neighbours nb(static_cast<std::size_t>(n_));
  for (Eigen::Index k = 0; k < n_; ++k) nb[static_cast<std::size_t>(k)] = bank_->neighbours(k);
  return nb;
}

mux::FrequencyPlanRequest ArrayEngine::frequency_plan_request(bool disjoint_neighbour_channels) const {
  mux::FrequencyPlanRequest r;
  const mux::Neighbours nb = neighbour_lists();
  const mux::ChannelTopology& topo = bank_->topology();
  r.tips_per_channel = mux::tones_needed(topo, nb, disjoint_neighbour_channels);
  // More tones than tips at some channel size: a refusal then counts tips.
  r.tones_for_tips = mux::tones_for_tip_counts(topo, nb, disjoint_neighbour_channels, mux::kMaxTonesPerChannel);
  if (!r.tones_for_tips.empty())
    r.tones_reason = disjoint_neighbour_channels ? "with disjoint_neighbour_channels"
                                                 : "so that grid neighbours get different tones";
  r.sample_rate_hz = fs_;
  r.actuator_resonance_hz = bank_->actuator_resonance_hz();
  // Every 2f kept clear, whatever the actuator: an electrostatic one pushes at 2f (the V^2 law),
  // and any other still meets 2f through the junction's harmonic on a mate, a DAC's staircase or
  // a drive's non-linearity. (FrequencyPlanRequest::resonance_guard_2f = false opts out.)
  r.resonance_guard_2f = true;
  // The deepest modulation of any tip sets how strong the junction's unmodelled harmonics are.
  // (Capped inside the request's range: by then the harmonics are as strong as the signal.)
  r.modulation_depth = std::min(
      49.0, nominal_two_kappa_per_nm() * tip_mod_nm_.maxCoeff());
  // Products need a second tone on a junction: a neighbour's, through the mechanical coupling.
  std::size_t most = 0;
  for (const std::vector<int>& around : nb) most = std::max(most, around.size());
  r.intermod_level = std::min(1.0, bank_->mechanical_coupling() * static_cast<double>(most));
  return r;
}

void ArrayEngine::set_threads(int threads) {
  require_idle("set_threads");
  if (threads < 1 || threads > 256)
    throw std::invalid_argument("threads must be in [1, 256], got " + std::to_string(threads));
  threads_ = threads;
}

bool ArrayEngine::channel_is_shared(Eigen::Index tip) const {
  check(tip);
  return bank_->topology().tips_on(channel_of_[tip]).size() > 1;
}

double ArrayEngine::predicted_didz_raw_A(Eigen::Index tip, double setpoint_A) const {
  check(tip);
  const double two_kappa = nominal_two_kappa_per_nm();
  const double x = two_kappa * tip_mod_nm_[tip];
  const double pre_f = std::abs(bank_->current_response_V_per_A(channel_of_[tip], frequency_hz_[tip]));
  return setpoint_A * bessel_ratio(x) * pre_f * inv_gain_V_per_A_[channel_of_[tip]];
}

double ArrayEngine::barrier_eV(Eigen::Index tip, double raw_A, double current_A) const noexcept {
  const int c = channel_of_[tip];
  // Without the tip's modulation on (withdrawn, constant current, hold without it) the lock-in
  // reads noise, not a first harmonic: no barrier.
  if (bank_->topology().tips_on(c).size() > 1 || !(tip_mod_nm_[tip] > 0) || !modulation_on_[tip])
    return std::numeric_limits<double>::quiet_NaN();
  const double pre_f = std::abs(bank_->current_response_V_per_A(c, frequency_hz_[tip]));
  const double h1 = raw_A / inv_gain_V_per_A_[c] / pre_f;  // first-harmonic current amplitude (A)
  const double dc = std::abs(current_A);
  if (!(dc > 0)) return std::numeric_limits<double>::quiet_NaN();
  const double x = invert_bessel_ratio(h1 / dc);
  const double two_kappa = x / tip_mod_nm_[tip];
  const double r = two_kappa / kTwoKappa_per_nm_per_sqrt_eV;
  return r * r;
}

}  // namespace stmarray::engine
