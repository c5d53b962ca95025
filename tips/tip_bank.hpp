#pragma once
// The tip bank: the only thing the engine calls to move a tip or read a current. A bank hosts
// n_tips tips whose currents sum into n_channels current channels (preamps) as its topology
// says. A hardware bank implements the same interface over real DACs and ADCs.
//
// Per sample (sample period T = 1 / sample_rate_hz), for every tip (step(): all at once;
// step_shard(): a shard's tips, possibly several samples ahead of other shards, see below):
//
//   z_command_V[k] (DAC volts, before the HV amplifier)  ┐
//   x_nm[k], y_nm[k] (lateral command, scanner frame)     ├─► step() ─► channel_V[c] (ADC volts)
//                                                          ┘
// The command written at sample n acts over [n, n+1); the ADC value returned is sampled at the
// end of that interval. Positive z command extends the tip toward the sample.
//
// Slow settings (bias, coarse positioner) are changed between steps, never inside one.

#include <Eigen/Core>
#include <atomic>
#include <complex>
#include <cstdint>
#include <string>
#include <thread>
#include <vector>

#include "multiplexer/channel_topology.hpp"

namespace stmarray::tips {

// Faults the bank itself can observe (hardware: e.g. actuator capacitance; simulation: model).
enum class BankFault : std::uint8_t { none = 0, pull_in = 1 };

class TipBank {
 public:
  virtual ~TipBank() = default;

  virtual Eigen::Index n_tips() const noexcept = 0;
  virtual const mux::ChannelTopology& topology() const noexcept = 0;
  virtual double sample_rate_hz() const noexcept = 0;
  virtual std::string describe() const = 0;

  // The usable z-command range (V) for the controller output u. It must leave at least 0.1 V
  // to the DAC rails: the modulation (up to 0.1 V) rides on top of u and must never clip.
  virtual double z_command_min_V() const noexcept { return -9.9; }
  virtual double z_command_max_V() const noexcept { return 9.9; }

  virtual void set_bias_V(Eigen::Index tip, double bias_V) = 0;
  virtual double bias_V(Eigen::Index tip) const = 0;
  // Coarse positioner: moves the tip's base toward (positive) or away from the sample.
  virtual void coarse_step_nm(Eigen::Index tip, double step_nm) = 0;
  // Time one coarse step occupies (the engine keeps the tip retracted meanwhile).
  virtual double coarse_step_duration_s() const noexcept { return 5e-3; }

  // One sample for every tip. channel_V must have n_channels() entries. Never throws.
  virtual void step(const Eigen::ArrayXd& z_command_V, const Eigen::ArrayXd& x_nm,
                    const Eigen::ArrayXd& y_nm, Eigen::ArrayXd& channel_V) noexcept = 0;
  // Threaded stepping. The engine cuts the bank into shards of whole channels: contiguous tips
  // [tip_begin, tip_end) whose channels are exactly [channel_begin, channel_end). Each shard is
  // stepped for sample committed + ahead (ahead >= 0), then commit_samples(n) commits n samples
  // at once, on one thread. Anything a shard reads from other shards (crosstalk) must come from
  // state committed at the previous sample, so results do not depend on how the bank is cut.
  // A bank that cannot do this keeps supports_shards() false and is stepped through step() on
  // one thread.
  virtual bool supports_shards() const noexcept { return false; }
  // Time blocks: when no shard reads anything of another (no neighbour crosstalk), the engine
  // may step one shard through samples ahead = 0, 1, ..., n-1 before it steps the next, and
  // commit the n samples together. A hardware bank, stepped by its ADC clock, never can.
  virtual bool supports_time_blocks() const noexcept { return false; }
  virtual void step_shard(Eigen::Index tip_begin, Eigen::Index tip_end, Eigen::Index channel_begin,
                          Eigen::Index channel_end, const Eigen::ArrayXd& z_command_V,
                          const Eigen::ArrayXd& x_nm, const Eigen::ArrayXd& y_nm,
                          Eigen::ArrayXd& channel_V, std::int64_t ahead) noexcept {}
  virtual void commit_samples(std::int64_t samples) noexcept {}

  // Per-tip faults observed by the bank after the last step (BankFault values).
  virtual void faults(Eigen::Array<std::uint8_t, Eigen::Dynamic, 1>& out) const noexcept = 0;
  // Entries [begin, end) only (for a shard's thread).
  virtual void faults(Eigen::Array<std::uint8_t, Eigen::Dynamic, 1>& out, Eigen::Index begin,
                      Eigen::Index end) const noexcept = 0;
  // Clear sticky faults of a tip once it is withdrawn (e.g. a released MEMS after pull-in).
  virtual void clear_fault(Eigen::Index tip) = 0;

  // Calibration, as a hardware bank would know it from its calibration data:
  // small-signal tip extension per z-command volt at frequency f (DAC → HV amp → actuator),
  // evaluated at the tip's present operating point.
  virtual std::complex<double> z_response_nm_per_V(Eigen::Index tip, double frequency_hz) const = 0;
  // The same at the operating point a constant z command z_command_V holds the tip at. An
  // electrostatic actuator's response changes along its range (its force per volt, and the
  // electrostatic spring that softens it); a linear one's does not, which is the default.
  virtual std::complex<double> z_response_at_nm_per_V(Eigen::Index tip, double frequency_hz,
                                                      double z_command_V) const {
    (void)z_command_V;
    return z_response_nm_per_V(tip, frequency_hz);
  }
  // Static calibration curve: tip extension (nm, toward the sample) for a constant z command,
  // and its slope. Linear for a piezotube; the electrostatic V^2 law makes a MEMS curve bend.
  virtual double static_extension_nm(Eigen::Index tip, double z_command_V) const = 0;
  virtual double z_sensitivity_nm_per_V(Eigen::Index tip, double z_command_V) const = 0;
  // ADC volts per ampere of channel current at frequency f (0 for DC).
  virtual std::complex<double> current_response_V_per_A(Eigen::Index channel,
                                                          double frequency_hz) const = 0;
  // Resonance of an electrostatic z actuator (Hz), 0 if the actuator is linear. An electrostatic
  // drive V_dc + v sin(wt) also pushes at 2w (the V^2 law), so frequency plans keep every tone
  // and every 2f away from it.
  virtual double electrostatic_resonance_hz() const noexcept { return 0.0; }
  // Mechanical resonance of the z actuator (Hz), 0 if unknown: frequency plans keep every tone
  // away from it (a tone on it drives the tip, and any crosstalk, Q times harder).
  virtual double actuator_resonance_hz() const noexcept { return electrostatic_resonance_hz(); }
  // Tips (indices into this bank) whose actuators sit next to this tip's on the chip, so that
  // mechanical crosstalk between them is possible; empty if unknown. Frequency plans give them
  // different tones.
  virtual std::vector<int> neighbours(Eigen::Index tip) const { return {}; }
  // Mechanical coupling between neighbouring actuators (extension of a neighbour per extension
  // of this tip, dimensionless), 0 if none or unknown: withdrawals are then rate-limited so that
  // a retracting tip does not throw its neighbours off their surfaces.
  virtual double mechanical_coupling() const noexcept { return 0.0; }
  // Capacitance from a neighbour's actuator drive to this tip's current node (F), 0 if none or
  // unknown: a neighbour on another channel then puts its tone on that channel.
  virtual double neighbour_capacitance_F() const noexcept { return 0.0; }
  // Full-scale of the current ADC (V); a sample at or beyond it means the channel saturated.
  virtual double adc_full_scale_V() const noexcept { return 10.0; }
  // One step of the z-command DAC and of the current ADC (V); 0 if the bank does not quantize
  // (or does not know). A converter's error is at most half a step, which bounds the spurs it
  // can put on a tip's reading (ArrayEngine::rejection_floors).
  virtual double dac_lsb_V() const noexcept { return 0.0; }
  virtual double adc_lsb_V() const noexcept { return 0.0; }
  // |z at frequency_hz / z static| of this tip's actuator under a force on its mechanics (its
  // resonance, without the drive electronics): how much harder a neighbour's motion at that
  // frequency moves it than a static one, per unit of mechanical_coupling(). 1 if unknown.
  virtual double mechanical_gain(Eigen::Index tip, double frequency_hz) const { return 1.0; }
  // k / k_eff of this tip's actuator held at z_command_V: how much further than a static force
  // alone (F / k) the tip moves under one there (an electrostatic actuator softens towards its
  // pull-in; 1 for a linear actuator or if unknown).
  virtual double static_compliance_gain(Eigen::Index tip, double z_command_V) const { return 1.0; }

  Eigen::Index n_channels() const noexcept { return topology().n_channels(); }

  // The thread of the run that steps this bank (the engine sets it for the whole run, and
  // clears it with a default id). Configuration calls from any other thread meanwhile would race
  // the step: a bank's own setters refuse them with require_idle. The run's own callbacks
  // (observer, progress) run on that thread, between samples, and may reconfigure.
  void set_run_thread(std::thread::id id) noexcept { run_thread_.store(id, std::memory_order_release); }
  bool in_run() const noexcept { return run_thread_.load(std::memory_order_acquire) != std::thread::id{}; }

 protected:
  // Throws std::logic_error naming `what` when called from another thread during a run.
  void require_idle(const char* what) const;

 private:
  std::atomic<std::thread::id> run_thread_{};
};

}  // namespace stmarray::tips
