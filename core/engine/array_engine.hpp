#pragma once
// The sample-synchronous array engine. Every sample period T = 1/fs (default 100 kHz) of
// simulated time it steps every tip (structure of arrays over tips):
//
//   u_k + z_m,k sin(w_k t)  ──► tip bank (DAC, HV amp, actuator, junction, channel sums, preamp,
//                               ADC) ──► channel_V[c]
//   channel_V[c(k)] ──► lock-in k at w_k ──► A_k (raw, A) ──► ln A_k ─┐
//   channel_V[c]    ──► notch bank (all tones on c, 5 harmonics) ──► ln|i_c| ─┴► z loops ──► u_k
//
// Nothing per sample allocates, throws or blocks. Procedures (approach, switch-over) run inside
// the loops' state machines; the API starts them and run() advances time. Threads, when asked
// for, own whole current channels (contiguous tip ranges); results do not depend on their count.
// Without neighbour crosstalk the engine computes in time blocks (EngineConfig::chunk_tips): a
// chunk of whole channels through many samples, then the next chunk; every observer and every
// recorded block still sees all tips at the same sample, and the bits are those of stepping all
// tips sample by sample (RunControl::sample_by_sample, what a hardware bank needs).
//
// Units: u in V (DAC), currents in A, lock-in amplitudes in A (ADC volts / preamp DC gain),
// calibrated di/dz in A/m, topography in nm (−u times the tip's DC z sensitivity).

#include <Eigen/Core>
#include <algorithm>
#include <atomic>
#include <cmath>
#include <thread>
#include <cstdint>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/loop/z_loop_bank.hpp"
#include "multiplexer/frequency_planner.hpp"
#include "multiplexer/lock_in_bank.hpp"
#include "multiplexer/notch_bank.hpp"
#include "multiplexer/oscillator_bank.hpp"
#include "multiplexer/tone_dealing.hpp"
#include "sim/units.hpp"
#include "tips/tip_bank.hpp"

namespace stmarray::engine {

using loop::MaskArray;

// The paper's modulation at the tip: 0.8 mV at 2 kHz on its piezotube moves the tip ~0.05 nm
// (PHYSICS.md). The default for actuators whose nm per V is far from the piezotube's.
inline constexpr double kPaperModulation_nm = 0.05;
// The largest modulation amplitude on the z command: the bank's command range leaves this much
// to the DAC rails, so the modulation added on top of u is never clipped.
inline constexpr double kModulationHeadroom_V = 0.1;
// The largest modulation amplitude at the tip, 4x the paper's: 2 kappa a = 2.9 at 2 eV, where the
// current already peaks at 4x its mean (e^x / I0(x)) and the junction's harmonics above the
// notches' reach are strong. Deeper, the loops' crash guards, the notches and the ADC see what
// no plan covers (a MEMS tip at 0.28 nm crashed on its switch-over).
inline constexpr double kMaxModulation_nm = 0.2;
// The least modulation at the tip with which a tip on a shared channel approaches (it detects
// tunnelling from its own tone): 1 pm. Below it the tone drowns: at 1e-5 nm tips engaged 2 nm
// from the surface, at 1e-6 nm they were driven into it. 3 pm engaged every tip of 4 per
// channel, piezotube and MEMS, over 3 seeds; at 1 pm a MEMS tip was left short of its
// set-point, and the demo's piezotube tip at 1.5 pm (0.8 mV above the resonance) engages.
inline constexpr double kMinToneDetectionModulation_nm = 1e-3;
// The smallest |bias| an approach accepts: below it the junction (77.5 uS at contact) carries
// too little current for a nA-scale set-point at any gap outside contact.
inline constexpr double kMinApproachBias_V = 1e-3;

// Bounds on how much a channel mate's tone coming or going can move a tip's lock-in reading,
// relative to the tip's own signal, from what no frequency plan can place (dB; +inf where the
// effect is absent). See ArrayEngine::rejection_floors.
struct RejectionFloors {
  double dac_db = std::numeric_limits<double>::infinity();       // a mate's DAC quantization
  double adc_db = std::numeric_limits<double>::infinity();       // the channel's ADC quantization
  double coupling_db = std::numeric_limits<double>::infinity();  // own tone via coupled mates
  double min_db() const noexcept { return std::min(dac_db, std::min(adc_db, coupling_db)); }
};

struct EngineConfig {
  mux::LockInParams lock_in;          // default for every tip (frequency per tip via set_modulation)
  mux::NotchParams notch;
  double modulation_amplitude_V = 0.8e-3;  // [paper] on the z command
  // > 0: every tip's modulation amplitude at the tip (nm), instead of what modulation_amplitude_V
  // gives at lock_in.frequency_hz; each tip's voltage is set for it (an actuator's nm per V
  // differs by orders of magnitude: the paper's 0.8 mV moves a piezotube tip 0.05 nm and a MEMS
  // tip 1.4 pm). Construction throws if a tip would need more than the DAC headroom (0.1 V).
  double modulation_amplitude_nm = 0.0;
  // A procedure that switches a tip's modulation on (approach by tone, switch-over, hold with
  // it) ramps it in over this long instead of stepping it on: a step rings the actuator's
  // resonance (a piezotube's Q 15 at 4 kHz took a 0.15 nm modulation 0.3 nm into the surface).
  // Several decay times 2Q / w0 of the actuator (1.2 ms for both defaults). 0 = step.
  double modulation_ramp_s = 5e-3;
  double nominal_barrier_eV = 2.0;    // for gain design and set-point prediction [model]
  double cc_crossover_hz = 150.0;     // default constant-current loop crossover [model]
  // di/dz loop crossover; 0 = from each tip's lock-in LPF: 0.85 x the frequency where the LPF's
  // phase lag reaches 45 deg (40 Hz for the paper's 8th-order 300 Hz Butterworth).
  double didz_crossover_hz = 0.0;
  int threads = 1;
  // Time blocks (when the bank allows them, i.e. no neighbour crosstalk): each thread steps its
  // tips in chunks of whole channels of about chunk_tips tips, every chunk through up to
  // max_block_samples consecutive samples (never past a recorded block's end) before the next
  // chunk. A chunk's state stays in the core's cache for the whole block, threads meet once per
  // block instead of once per sample, and, with a thread's chunks taken in order, two threads
  // work next to the tip where their ranges meet at opposite ends of a block, so the cache lines
  // there (hardware prefetch pulls a few beyond the range) cross between cores once per block,
  // not once per sample. With threads, chunks are max(32, shard / 4) tips (at most chunk_tips)
  // for that reason, so a shard of 128 tips or more has at least 4. Results are bit-identical
  // to sample-by-sample stepping: no tip reads another chunk's state. chunk_tips ~256 keeps a
  // chunk's ~2 kB/tip of state in a 2 MB L2.
  int chunk_tips = 256;
  int max_block_samples = 1000;
  // A thread is only worth its hand-off with enough tips to step. Measured on 2 cores
  // (bench_engine, time blocks): 2 threads run 128 tips at 1.4x the speed of one, 64 at 1.1x.
  int min_tips_per_thread = 64;
  // The same without time blocks (neighbour crosstalk, or RunControl::sample_by_sample): then
  // the hand-off and the cross-core traffic come every sample; 2 threads ran 256 tips at 0.65x
  // and 1024 at 1.14x the speed of one.
  int min_tips_per_thread_sample_by_sample = 512;
  void validate(double sample_rate_hz) const;
};

// Called at every decimation point with the block means of the last `decimation` samples.
class Observer {
 public:
  virtual ~Observer() = default;
  // Called once before the first sample of a run (block accumulators start from zero here).
  virtual void on_run_start(class ArrayEngine& engine) { (void)engine; }
  virtual void on_block(const class ArrayEngine& engine, std::int64_t sample) = 0;
};

// Lateral commands per sample (scanner frame, nm). Called once per sample for every range of
// whole channels the engine steps, [begin, end); it must write x_nm[k], y_nm[k] for exactly
// those tips and be safe to call concurrently for disjoint ranges (no shared mutable state).
// A range's samples come in order, but different ranges need not be at the same sample (time
// blocks): positions must be a function of the sample and the tip only.
class LateralTrajectory {
 public:
  virtual ~LateralTrajectory() = default;
  virtual void positions(std::int64_t sample, Eigen::Index begin, Eigen::Index end,
                         Eigen::ArrayXd& x_nm, Eigen::ArrayXd& y_nm) noexcept = 0;
};

struct RunControl {
  std::int64_t decimation = 100;          // samples per recorded block
  Observer* observer = nullptr;
  LateralTrajectory* trajectory = nullptr;
  // Called from the calling thread ~20 times, the last time when the run ends (1 unless it
  // stopped early).
  std::function<void(double fraction)> progress;
  // At most this many samples between progress calls (0: only the ~20), so that a caller polling
  // for an interrupt there hears it soon in a long run.
  std::int64_t progress_every = 0;
  const std::atomic<bool>* cancel = nullptr;       // checked every block
  // Stop early once no tip is approaching or switching over (for procedures).
  bool until_idle = false;
  // Step every tip one sample at a time, as a hardware port must (no time blocks): for timing
  // single samples. The results are the same either way.
  bool sample_by_sample = false;
};

struct RunResult {
  std::int64_t samples = 0;
  bool cancelled = false;
  bool idle = false;
};

class ArrayEngine {
 public:
  ArrayEngine(std::shared_ptr<tips::TipBank> bank, const EngineConfig& config = {});
  ~ArrayEngine();

  Eigen::Index n_tips() const noexcept { return n_; }
  double sample_rate_hz() const noexcept { return fs_; }
  double time_s() const noexcept { return static_cast<double>(sample_) / fs_; }
  std::int64_t sample() const noexcept { return sample_; }
  tips::TipBank& bank() noexcept { return *bank_; }
  const tips::TipBank& bank() const noexcept { return *bank_; }
  const EngineConfig& config() const noexcept { return config_; }
  loop::ZLoopBank& loops() noexcept { return loops_; }
  const loop::ZLoopBank& loops() const noexcept { return loops_; }
  const mux::LockInBank& lock_ins() const noexcept { return lock_in_; }

  // --- per-tip configuration (between runs; validated) ---
  // Sets the tip's modulation tone: oscillator, its lock-in's reference, and the notches on its
  // channel. amplitude_V < 0 keeps the present amplitude.
  // Setting the present tone is a no-op, and a new amplitude alone restarts nothing. In constant
  // di/dz the set-point follows a new amplitude (x I1(2 kappa a') / I1(2 kappa a) at the nominal
  // barrier: the tip keeps its gap); switching the modulation off there, or any new amplitude
  // while the tip approaches or switches over, is refused (std::logic_error). A new tone
  // is refused (std::logic_error) while the tip
  // is approaching, switching over, in constant current or constant di/dz, or while a tip on its
  // channel is in constant current or switching over: it restarts the lock-in and the channel's
  // notches, which those loops read. Withdraw or hold the tips first. Same for set_lock_in and
  // (any tip not withdrawn or holding) apply_frequency_plan. On a shared channel, approach,
  // switch-over and engage_didz refuse a tip whose tone is closer to a channel mate's than the
  // lock-in LPFs reject by 20 dB (std::invalid_argument): the two could not be told apart.
  // amplitude_V: in [0, kModulationHeadroom_V]; std::nullopt keeps the present amplitude in volts.
  void set_modulation(Eigen::Index tip, double frequency_hz, std::optional<double> amplitude_V = std::nullopt);
  double modulation_frequency_hz(Eigen::Index tip) const;
  double modulation_amplitude_V(Eigen::Index tip) const;
  // The amplitude as the modulation at the tip (nm, in [0, kMaxModulation_nm]): the voltage that
  // moves this tip by amplitude_nm at its present tone. Throws std::invalid_argument, naming the
  // largest amplitude this tone allows, if that needs more than the DAC headroom (0.1 V) where
  // the actuator responds least along its range; in constant di/dz as set_modulation.
  void set_modulation_nm(Eigen::Index tip, double amplitude_nm);
  void set_lock_in(Eigen::Index tip, const mux::LockInParams& params);
  // Apply a frequency plan. Every channel's tips get distinct tones of the plan, dealt by
  // mux::deal_tones over TipBank::neighbours (an actuator's motion reaches its grid neighbours'
  // junctions, and so their channels): adjacent channels get disjoint tone sets when the plan
  // has enough tones (frequency_plan_request(true)), else grid neighbours on different channels
  // get different tones (with no neighbours, slot j gets tone j); every lock-in
  // gets the plan's LPF (kind, order, cutoff); loop gains are re-designed for that LPF. Each
  // tip's modulation voltage is rescaled so its modulation amplitude at the tip (nm) stays what
  // it was: the actuator's response differs between tones (a piezotube resonates at 4 kHz), and
  // set-points of tips on different tones should mean the same gap. The voltage is capped at
  // the DAC headroom (0.1 V): where a tone needs more (far above a piezotube's resonance) the
  // modulation at the tip falls short, as tip_modulation_nm then says (Python warns). Throws if
  // a channel holds more tips than the plan has tones.
  void apply_frequency_plan(const mux::FrequencyPlan& plan);
  // The planning request that describes this array (tips per channel, at least 2 when tips have
  // neighbours so that neighbours can differ; sample rate; the
  // actuator's resonance, with its 2f guarded too when the actuator is electrostatic; the
  // deepest modulation of any tip, which sets how strong the junction's harmonics are); the
  // caller fills band and LPF.
  // With disjoint_neighbour_channels, enough tones that channels holding grid neighbours get
  // disjoint tone sets (colours x tips per channel; see apply_frequency_plan).
  mux::FrequencyPlanRequest frequency_plan_request(bool disjoint_neighbour_channels = false) const;
  // Whether a tip's drive reaches another channel, not through any junction: capacitively, into a
  // grid neighbour's current node there (TipBank::neighbour_capacitance_F > 0). The lock-in
  // background each tip has taken off follows its own drive only, so where the tone a neighbour
  // leaks is a tip's own on that channel, a change of the leaking tip's drive moves that tip
  // (-7 pm at 5 fF). Plans for such arrays want disjoint_neighbour_channels, which keeps the leak
  // off every tone of the channel (Array.plan_frequencies' default then).
  bool drive_leaks_across_channels() const;
  // A plan rates each interferer against its own amplitude at the ADC; a tip whose own tone
  // reads weaker than a mate's (the preamp rolls off, the modulation is capped) sees the ratio on
  // top. This is the largest such ratio between mates of any channel, in dB, for equal currents
  // (0 without shared channels): a plan's guarantee less this bounds each tip's reading against
  // its own signal.
  double tone_tilt_db() const;
  // What a frequency plan cannot keep out of a tip's passband, as bounds on the change a mate's
  // tone coming or going makes to the tip's reading (relative to its own, mates at the same
  // current; shared channels only):
  // - dac_db (undithered DACs only: SimulatedTipBankConfig::dac_dither): a mate's DAC
  //   quantizes its modulation into a staircase whose harmonics alias everywhere (a tone on an
  //   fs/m grid is periodic, so some land exactly on this tip's tone). The DAC error is at most
  //   half a step, so any one component of it reads at most one step (LSB), moving the mate by
  //   LSB |G(f)|; its junction brings components at f_tip -+ k f_mate onto f_tip with weight
  //   I_k(x_mate). Loose where a resonance amplifies a sideband (a piezotube plan of 5-9 kHz
  //   tones: ~18 dB against 54 dB measured); with dither the error is noise and this is +inf.
  // - adc_db: the channel's ADC error changes by at most a step when a tone comes or goes:
  //   -20 log10(2 LSB / the tip's tone at the ADC at its current set-point).
  // - coupling_db: a channel mate b whose coupled neighbour plays the tip's tone (the tip
  //   itself, or a tip on another channel with the same tone) carries that tone in its
  //   junction, scaled by the DC factor I0(x_b) of b's own modulation, at zero offset: sum over
  //   mates of c |M_b(f_tip)| sum_n x_n (I0(x_b) - 1), against the tip's own 2 I1(x_tip).
  //   (Withdrawing b takes its whole return away, I0(x_b) instead of I0(x_b) - 1: that is the
  //   mechanical crosstalk a withdrawal shows, not a tone's.)
  // Conservative (worst-case phases, every step of error on the one frequency); +inf where the
  // bank does not quantize or nothing is coupled.
  RejectionFloors rejection_floors() const;
  // Refused (std::invalid_argument) when a loop's margins fall below 20 deg / 1.5x.
  void set_gains(Eigen::Index tip, const loop::LoopGains& gains);
  struct LoopMargins {
    double phase_margin_deg = 180.0, gain_margin = 1e300, crossover_hz = 0.0;
  };
  // A tip's di/dz (didz) or constant-current loop with these gains, from the model's responses:
  // PI x 2 kappa x the actuator (at its largest nm per V) x the lock-in LPFs or the preamp x one
  // sample's delay. Phase margin at the first crossover; gain margin at every -180 deg.
  LoopMargins loop_margins(Eigen::Index tip, double ki_V_per_s, double omega_c_rad_s, bool didz) const;
  // Default gains designed for this tip's plant: k_i = 2 pi f_x / (2 kappa |dz/du|).
  loop::LoopGains designed_gains(Eigen::Index tip) const;
  void set_threads(int threads);
  int threads() const noexcept { return threads_; }
  // Threads a run actually uses: at most threads() and the machine's hardware threads, one per
  // shard of whole channels, and only
  // when each thread gets at least config().min_tips_per_thread tips (min_tips_per_thread_
  // sample_by_sample when the run cannot use time blocks).
  int effective_threads(bool sample_by_sample = false,
                        std::int64_t decimation = RunControl{}.decimation) const;
  // Time blocks shorter than this (a run recording every few samples) thread as if sample by
  // sample: the hand-off comes nearly every sample.
  static constexpr std::int64_t kMinThreadedBlock = 16;

  // --- procedures (start them; run() advances them) ---
  // Per tip. On a shared channel detection is by the tip's own tone and the tip engages di/dz
  // feedback at the raw amplitude predicted for setpoint_A (constant current cannot separate
  // tips that share a preamp).
  void begin_approach(Eigen::Index tip, double setpoint_A, double bias_V,
                      const loop::ApproachParams& params = {});
  // All or nothing: every tip is checked (and every bias) before any tip changes; params holds
  // one ApproachParams for all tips or one per tip. A refusal leaves every tip as it was.
  void begin_approach(const std::vector<Eigen::Index>& tips, double setpoint_A, double bias_V,
                      const std::vector<loop::ApproachParams>& params);
  void begin_switch_over(Eigen::Index tip, const loop::SwitchOverParams& params = {});
  // From a tunnelling tip (held, or in another loop; its current at least 1 % of setpoint_A). On a
  // shared channel only while every mate is withdrawn and fully retracted; approach, hold_at and
  // engage_didz then refuse the mates while it lasts.
  void engage_constant_current(Eigen::Index tip, double setpoint_A);
  // Operator withdraw. On a shared channel the first 1.5 nm are retracted smoothly (30 ms) so the
  // other tips on the preamp see no current step; on a dedicated channel at once.
  void withdraw(Eigen::Index tip);
  void hold(Eigen::Index tip);
  void hold(Eigen::Index tip, bool modulation_on);
  // Hold at controller output u_V (a gap chosen by hand, e.g. for spectroscopy); validated.
  void hold_at(Eigen::Index tip, double u_V, bool modulation_on);
  // Engage constant di/dz at set-point setpoint_A (raw lock-in amplitude), bumplessly from the
  // present u and the present lock-in reading (which must be valid: modulation on and settled).
  void engage_didz(Eigen::Index tip, double setpoint_A);
  // Set-points and bias through the engine, which checks them against what the tip's channel can
  // carry (the tip's peak current with its modulation, plus its mates' DC currents, below 80 %
  // of the ADC's full scale: beyond it the channel clips, and on a shared channel every tip on
  // it goes blind) and, for the bias, against what tunnels while the tip's loop reads the
  // current. Changes nothing when refused.
  void set_cc_setpoint_A(Eigen::Index tip, double setpoint_A);
  void set_didz_setpoint_A(Eigen::Index tip, double setpoint_A);
  void set_bias_V(Eigen::Index tip, double bias_V);
  // The DC current a tip's loop holds or is heading for (0 withdrawn; a held tip what its loop
  // held when put on hold, else its constant-current set-point), A.
  double held_current_A(Eigen::Index tip) const;
  // Predicted raw lock-in amplitude (A) for a DC current setpoint_A on this tip's junction at the
  // nominal barrier: 2 I1(x)/I0(x) * I * |G_pre(f)| / R with x = 2 kappa a.
  double predicted_didz_raw_A(Eigen::Index tip, double setpoint_A) const;
  // Modulation amplitude at the tip (nm), from the bank's calibration.
  double tip_modulation_nm(Eigen::Index tip) const;
  // The lock-in background subtracted from this tip's reading (A, as the raw amplitude, at the
  // tone's drive now): what its tone-detecting approach measured at full retraction, per volt of
  // drive (ApproachParams::null_feedthrough; capacitive feedthrough of the drive, mechanical
  // crosstalk from tunnelling neighbours). 0 until measured; a new tone or lock-in clears it.
  double feedthrough_null_A(Eigen::Index tip) const;
  // What it was last asked to be (construction, set_modulation, set_lock_in): a frequency plan
  // rescales each tip's voltage toward this, so a plan that had to cap it does not lose it for
  // the next plan.
  double requested_modulation_nm(Eigen::Index tip) const;
  bool channel_is_shared(Eigen::Index tip) const;

  // Lateral command held between samples (when no trajectory is given).
  void set_lateral_nm(Eigen::Index tip, double x_nm, double y_nm);

  // One run at a time: run() refuses (std::logic_error) while another is in progress, whether in
  // another thread or called from the run's own observer or progress callback. During a run the
  // setters and procedures above (and the bank's own setters) refuse calls from other threads;
  // the run's callbacks, on its thread, may make them, between samples.
  RunResult run(std::int64_t samples, const RunControl& control = {});
  bool running() const noexcept { return in_run_.load(std::memory_order_acquire); }
  // A run is in progress on another thread than the caller's: setters would be refused.
  bool busy_elsewhere() const noexcept {
    return running() && run_thread_.load(std::memory_order_acquire) != std::this_thread::get_id();
  }
  RunResult run_seconds(double seconds, const RunControl& control = {});

  // --- block means of the last recorded block (valid inside Observer::on_block) ---
  const Eigen::ArrayXd& block_u_V() const noexcept { return blk_u_; }
  const Eigen::ArrayXd& block_current_A() const noexcept { return blk_i_; }   // notch-filtered, signed
  const Eigen::ArrayXd& block_didz_raw_A() const noexcept { return blk_a_; }   // raw lock-in amplitude
  const Eigen::ArrayXd& block_error() const noexcept { return blk_e_; }
  // |DC current| through a copy of each tip's lock-in LPF, time-aligned with the amplitude
  // (dedicated channels only; otherwise the plain block mean of |current|).
  const Eigen::ArrayXd& block_matched_current_A() const noexcept { return blk_dc_; }
  const Eigen::ArrayXd& lateral_x_nm() const noexcept { return x_nm_; }
  const Eigen::ArrayXd& lateral_y_nm() const noexcept { return y_nm_; }
  // Derived per tip from block means:
  // Topography from the controller output through the bank's calibration curve (nm).
  double topography_nm(Eigen::Index tip, double u_V) const noexcept {
    return -bank_->static_extension_nm(tip, u_V);
  }
  double didz_A_per_m(Eigen::Index tip, double raw_A) const noexcept { return raw_A * didz_scale_[tip]; }
  // Barrier height (eV) from the first harmonic and the DC current by exact Bessel inversion;
  // NaN on a shared channel (the DC current is the sum of several tips) and while the tip's
  // modulation is off (withdrawn, constant current, hold without it: the lock-in reads noise).
  double barrier_eV(Eigen::Index tip, double raw_A, double current_A) const noexcept;
  // The largest z sensitivity over the command range (nm/V): gains and approach speeds are
  // designed for it, so a nonlinear (MEMS) actuator is never driven faster than intended.
  double z_gain_nm_per_V(Eigen::Index tip) const noexcept { return z_gain_nm_per_V_[tip]; }

 private:
  // A thread's share of the work: whole channels [c0, c1) holding exactly tips [t0, t1).
  struct Shard {
    Eigen::Index t0, t1, c0, c1;
  };
  void update_calibration(Eigen::Index tip);
  double lpf_settle_time_s(Eigen::Index tip);  // to 10 %, cached per LPF design
  struct SettleKey {
    mux::LowpassKind kind;
    int order;
    double cutoff_hz;
  };
  std::vector<std::pair<SettleKey, double>> settle_cache_;
  void refresh_notches(int channel);
  void require_retunable(Eigen::Index tip, const char* what) const;  // throws if retuning hurts a loop
  enum class SeparableFrom : std::uint8_t { every_mate, engaged_mates };
  // Throws on a tone too close to a mate's (every mate, or those reading their lock-ins).
  void require_separable(Eigen::Index tip, const mux::LockInParams& p,
                         SeparableFrom from = SeparableFrom::every_mate) const;
  bool tone_sounds(Eigen::Index tip) const;
  void require_tone_may_start(Eigen::Index tip) const;  // hold(tip, true): its silent tone
  void schedule_gains(Eigen::Index tip);  // the loops' gain schedule along the command range
  double modulation_scale(Eigen::Index tip) const;  // the command's s(u) now (1: no table)
  // The modulation's volts (and its fade) as on the command now, before update_calibration
  // normalises the table where the tip is (s = 1 there).
  void rebase_modulation(Eigen::Index tip);
  // Throws (std::logic_error, saying what cannot be done) while a channel mate is in constant
  // current or switching over from it: a second tip tunnelling on the channel would corrupt it.
  void require_no_constant_current_mate(Eigen::Index tip, const char* what) const;
  // Throws std::invalid_argument naming `what` when the tip holding dc_A (at its peaks with a
  // modulation of modulation_nm at the tip, if > 0) plus others_A plus its mates' held currents
  // would pass 80 % of its channel's ADC full scale. leaves_its_gap: what is asked takes the tip
  // back from where it is (an approach), so its own share of the channel's current now is
  // unknown, as a withdrawn tip's.
  void require_channel_headroom(Eigen::Index tip, double dc_A, double modulation_nm, double others_A,
                                const std::string& what, bool leaves_its_gap = false) const;
  // Throws std::invalid_argument ("tip k: what: |bias_V| must be at least ...") below
  // kMinApproachBias_V: the junction carries too little current there for a loop to read.
  void require_tunnelling_bias(Eigen::Index tip, double bias_V, const std::string& what) const;
  // The DC current (A) a raw di/dz amplitude stands for on this tip at the nominal barrier and
  // its present modulation (di/dz is proportional to the current); 0 without a modulation.
  double dc_for_didz_A(Eigen::Index tip, double didz_raw_A) const;
  // A loop reading the current of a junction biased below kMinApproachBias_V (set on the bank
  // directly) would drive its tip into the sample: withdrawn, as a fault. Between blocks.
  void enforce_bias_interlock() noexcept;
  // Every check of an approach, and its parameters completed; changes nothing (but caches).
  // others_A: the current of mates approached with it (held_current_A counts the rest).
  loop::ApproachParams prepare_approach(Eigen::Index tip, double setpoint_A, double bias_V,
                                        const loop::ApproachParams& params, double others_A = 0.0);
  void start_approach(Eigen::Index tip, const loop::ApproachParams& p);
  double held_dc_when_held(Eigen::Index tip) const;  // held_dc_A_ for a tip put on hold now
  // A held tip's di/dz set-point moved to its new tone's reading (per_A_before: the predicted
  // reading per ampere before the change).
  void rescale_held_setpoint(Eigen::Index tip, double per_A_before);
  // Throws std::logic_error when the tip's sweep could push a coupled neighbour held where it
  // tunnels (and not approached with it, `approached`) by more than 0.1 nm.
  void require_no_held_neighbour_in_reach(Eigen::Index tip, const std::vector<bool>& approached) const;
  // The command (V) at which the tip's static extension is z_nm, within the command range.
  double command_at_extension_V(Eigen::Index tip, double z_nm) const;
  mux::Neighbours neighbour_lists() const;  // TipBank::neighbours of every tip
  // z_sensitivity_nm_per_V at stages::kModScalePoints points evenly over the command range.
  std::vector<double> sensitivity_grid(Eigen::Index k) const;  // throws if retuning would hurt a loop
  // `whole` cut into runs of whole channels of >= per tips, at most max_pieces of them.
  std::vector<Shard> cut(const Shard& whole, Eigen::Index per, int max_pieces) const;
  std::vector<Shard> make_shards(int threads) const;
  // A shard cut into chunks of whole channels of about config().chunk_tips tips (the shard
  // itself when its channels do not hold contiguous tip ranges).
  std::vector<Shard> chunks_of(const Shard& shard, bool threaded) const;
  bool time_blocks(bool sample_by_sample) const noexcept;
  bool long_blocks(bool blocks, std::int64_t decimation) const noexcept;
  std::vector<Shard> run_shards(bool long_blocks) const;
  // Sample sample() + ahead for the shard's tips.
  void step_shard(const Shard& s, LateralTrajectory* trajectory, std::int64_t ahead) noexcept;
  // Samples sample() .. sample() + samples - 1, chunk after chunk.
  void step_block(const std::vector<Shard>& chunks, LateralTrajectory* trajectory,
                  std::int64_t samples) noexcept;
  void commit_samples(std::int64_t samples) noexcept;
  void check(Eigen::Index tip) const;
  static std::string tip_msg(Eigen::Index tip, const std::string& what);  // "tip k: what"
  // check(tip), and refuses (std::logic_error naming `what`) while a run steps this engine in
  // another thread: every setter and procedure starts with it.
  void check_idle(Eigen::Index tip, const char* what) const;
  void require_idle(const char* what) const;
  // Run state: in_run_ for the whole of run() (a second run, from another thread or from the
  // run's own callback, is refused), on run_thread_: while it lasts only that thread (the run's
  // callbacks: observer, progress, between samples) may reconfigure. The engine is not
  // thread-safe beyond this: a setter already under way when another thread starts a run is not
  // caught (in Python the GIL serialises the two).
  std::atomic<bool> in_run_{false};
  std::atomic<std::thread::id> run_thread_{};

  std::shared_ptr<tips::TipBank> bank_;
  EngineConfig config_;
  Eigen::Index n_;
  Eigen::Index n_channels_;
  double fs_;
  int threads_ = 1;
  std::int64_t sample_ = 0;
  double min_tone_offset_hz_ = 0.0;  // from the applied frequency plan (0: none applied)

  mux::OscillatorBank osc_;
  mux::LockInBank lock_in_;
  mux::NotchBank notch_;
  loop::ZLoopBank loops_;

  std::vector<int> channel_of_;
  Eigen::ArrayXd modulation_V_, u_, u_cmd_, x_nm_, y_nm_, channel_V_, notch_V_, lock_in_in_, ln_channel_A_;
  Eigen::ArrayXd ln_current_A_, ln_didz_A_, coarse_nm_, inv_gain_V_per_A_, ln_gain_;
  Eigen::ArrayXd z_gain_nm_per_V_, didz_scale_, tip_mod_nm_, frequency_hz_;
  Eigen::ArrayXd held_dc_A_;  // the DC a tip's loop held when it was put on hold (0: unknown)
  // The modulation at the tip last asked for (construction, set_modulation, set_lock_in), which
  // a frequency plan aims at; tip_mod_nm_ falls short of it where the DAC headroom caps.
  Eigen::ArrayXd requested_mod_nm_;
  // Electrostatic actuator only: per tip, its response at its tone along the command range
  // relative to where it was calibrated (stages::kModScalePoints values); the modulation voltage
  // is divided by it, so the modulation at the tip stays tip_mod_nm_ wherever the tip is held.
  // Empty for a linear actuator.
  std::vector<double> mod_response_;
  MaskArray modulation_on_, channel_saturated_, bank_fault_, chan_sat_;
  // Per tip, the modulation's envelope in [0, 1] (stages::command); a procedure that switches
  // a tip's modulation on restarts it from 0 (arm_ramp), and it rises by ramp_step_ a sample.
  Eigen::ArrayXd envelope_;
  double ramp_step_ = 1.0;
  // Per tip, the tone being faded out (V on the command, signed) and its step a sample, and
  // whether the modulation was on last sample (stages::command): a tone switched off, or an
  // amplitude changed, ramps over the same 1 / ramp_step_ samples instead of stepping.
  Eigen::ArrayXd fade_V_, fade_step_V_, was_on_;
  void arm_ramp(Eigen::Index tip);
  void retune_tone(Eigen::Index tip, double frequency_hz);  // the oscillator, ending any fade
  // Throws std::logic_error while the tip's tone fades out, unless it is withdrawn and uncoupled,
  // or, held with its tone sounding, if retuning it to frequency_hz at `volts` (on the command
  // now) would ring it past kMaxModulation_nm with its modulation.
  void require_smooth_retune(Eigen::Index tip, const char* what, double frequency_hz, double volts) const;
  // The deepest modulation at the tip (nm) the DAC headroom gives at this tone anywhere along
  // the actuator's range.
  double modulation_reach_nm(Eigen::Index tip, double frequency_hz) const;
  double designed_crossover_hz(Eigen::Index tip) const;  // the di/dz loop's, for its LPF
  // 2 kappa (1/nm) at the nominal barrier: the junction's decay the engine designs with.
  double nominal_two_kappa_per_nm() const noexcept {
    return kTwoKappa_per_nm_per_sqrt_eV * std::sqrt(config_.nominal_barrier_eV);
  }
  // Why a modulation of a_nm at the tip at this tone cannot be had (over kMaxModulation_nm, or
  // more than the DAC headroom gives where the actuator responds least along its range); empty
  // if it can.
  std::string modulation_problem(Eigen::Index tip, double frequency_hz, double a_nm) const;
  // The lock-in background (feedthrough_null_A): per tip, X and Y per volt of the tone's drive
  // on the command, whether one is set, and its measurement's sums over the window. It is taken
  // off the tip's lock-in input, as the tone 2 d (X sin + Y cos) it reads as (X, Y) d, so the
  // LPFs filter it as they filter the feedthrough itself: subtracted from their output, a MEMS
  // tip's drive, which falls by a third within 2 ms of leaving full retraction, ran ahead of
  // the reading and read as a tone of its own.
  Eigen::ArrayXd null_x_, null_y_, null_sum_x_, null_sum_y_, null_sum_drive_;
  Eigen::ArrayXd drive_V_;  // the tone's drive on the command this sample (stages::ToneRamp::drive_V)
  MaskArray null_on_, null_clipped_;
  double tone_drive_V(Eigen::Index tip) const;  // the tone's amplitude on the command now (V)
  void measure_nulls(Eigen::Index t0, Eigen::Index t1) noexcept;
  void clear_null(Eigen::Index tip);
  // Matched low-pass on the DC current for the barrier ratio (dedicated topologies).
  bool matched_dc_ = false;
  mux::BiquadCascadeBank dc_lpf_;
  Eigen::ArrayXd dc_tmp_;
  // block accumulators and means
  Eigen::ArrayXd acc_u_, acc_i_, acc_a_, acc_e_, acc_dc_, blk_u_, blk_i_, blk_a_, blk_e_, blk_dc_;
  void configure_matched_lpf(Eigen::Index tip);
};

}  // namespace stmarray::engine
