#pragma once
// A simulated tip bank: the physics of sim/ wired into the TipBank interface.
//
// Per sample, for every tip k (T = 1 / sample_rate_hz):
//
//   u_k ──DAC(20 bit)──► HV amp ──► z actuator (+ crosstalk force, thermal force) ──► z_k
//   gap_k  = base_k − z_k − h(x_k, y_k)                       (nm; base set by the coarse motor)
//   i_k    = sigma · V_b · exp(−10.25 √phi · gap_k) + shot noise + C dV/dt feedthrough
//   I_c    = Σ_{k on c} i_k  ──► preamp (R, pole, input noise) ──ADC(20 bit)──► channel_V[c]
//
// Seeds: tip k's random streams derive from (seed, first_tip_id + k) only, so a tip behaves the
// same whatever the size or grouping of the bank it sits in; a channel's preamp noise derives
// from the global id of its first tip.

#include <Eigen/Core>
#include <memory>
#include <vector>

#include "multiplexer/channel_topology.hpp"
#include "sim/hv_amplifier_bank.hpp"
#include "multiplexer/tone_dealing.hpp"
#include "sim/preamp_bank.hpp"
#include "sim/quantizer.hpp"
#include "sim/random.hpp"
#include "sim/surface.hpp"
#include "sim/surface_cache.hpp"
#include "sim/z_actuator_bank.hpp"
#include "tips/tip_bank.hpp"

namespace stmarray::tips {

struct CrosstalkParams {
  // Mechanical coupling c_kj / k between grid neighbours (dimensionless) [model: 1e-3..1e-2].
  double mechanical_coupling = 0.0;
  // Capacitive feedthrough of a tip's actuator drive into its own current node and into its
  // grid neighbours' nodes (F) [model: 1..10 fF].
  double self_capacitance_F = 0.0;
  double neighbour_capacitance_F = 0.0;
  void validate() const;
};

// Per-tip lateral calibration error: true = origin + (1 + scale) R(rotation) cmd + offset.
struct LateralError {
  double scale = 0.0;
  double rotation_rad = 0.0;
  double offset_x_nm = 0.0, offset_y_nm = 0.0;
  double drift_x_nm_per_s = 0.0, drift_y_nm_per_s = 0.0;
};

struct SimulatedTipBankConfig {
  Eigen::Index n_tips = 1;
  mux::ChannelTopology topology;  // empty = dedicated
  double sample_rate_hz = 1e5;     // [paper]
  std::uint64_t seed = 1;
  Eigen::Index first_tip_id = 0;   // global id of local tip 0 (a node may host part of an array)
  sim::ZActuatorParams actuator = sim::ZActuatorParams::piezotube();
  sim::HvAmplifierParams hv_amplifier;
  sim::PreampParams preamp;
  sim::Quantizer dac;
  sim::Quantizer adc;
  double bias_V = -2.5;              // [paper]
  double initial_gap_nm = 600.0;     // gap with the actuator fully retracted, before approach
  bool shot_noise = true;
  bool preamp_noise = true;
  bool thermal_noise = true;
  bool quantization = true;
  // With quantization, add triangular (TPDF) dither of +-1 DAC step to the z command before the
  // DAC quantizes it, as precision DSP controllers do: the DAC's error becomes white noise
  // (variance LSB^2 / 4) independent of the command. Undithered, a tip's modulation of a few
  // tens of steps is a staircase whose harmonics alias everywhere, and on a shared channel some
  // land exactly on a mate's tone (50-60 dB below it for the paper's 0.8 mV). Off by default
  // here (the frozen naive reference has no dither); stmarray.Array.simulated turns it on.
  bool dac_dither = false;
  // A Si100Surface is sampled through a per-tip feature cache (sim/surface_cache.hpp): the same
  // bits, about half the cost for scanning tips, ~4.4 kB per tip.
  bool surface_cache = true;
  CrosstalkParams crosstalk;
  // Chip geometry: tip k sits at origin_nm[k] on the surface (scanner frame origin). Empty =
  // a grid of grid_cols columns at pitch_nm.
  std::vector<Eigen::Vector2d> origin_nm;
  int grid_cols = 0;                 // 0 = ceil(sqrt(n))
  double pitch_nm = 0.0;             // 0 = all tips over the same spot
  std::vector<LateralError> lateral_error;  // empty = perfect scanners

  void validate() const;
};

// 4-connected grid neighbours of the tips [first, first + count) of a chip with `cols` columns
// (global tip id g at row g / cols, column g % cols), as indices into that range; neighbours
// outside the range are left out.
mux::Neighbours grid_neighbours(Eigen::Index first, Eigen::Index count, int cols);

// Default preamp gain for a channel of k tips: 1 V/nA [paper] up to 8 tips; above that
// 4 V / (k x 1 nA), so k tips near the 0.5 nA set-point sum to ~2 V of a 10 V ADC.
double default_preamp_gain_V_per_A(Eigen::Index tips_on_channel);

class SimulatedTipBank final : public TipBank {
 public:
  SimulatedTipBank(const SimulatedTipBankConfig& config, std::shared_ptr<const sim::Surface> surface);

  Eigen::Index n_tips() const noexcept override { return n_; }
  const mux::ChannelTopology& topology() const noexcept override { return topology_; }
  double sample_rate_hz() const noexcept override { return config_.sample_rate_hz; }
  std::string describe() const override;
  static constexpr double kDacHeadroom_V = 0.1;  // room for the modulation at the rails
  double z_command_min_V() const noexcept override { return -config_.dac.range_V + kDacHeadroom_V; }
  // A MEMS actuator's usable range ends before pull-in: the command whose static extension is
  // 80 % of g0/3 (0.1 V inside the DAC rail for a piezotube).
  double z_command_max_V() const noexcept override { return z_max_V_; }

  void set_bias_V(Eigen::Index tip, double bias_V) override;
  double bias_V(Eigen::Index tip) const override { return bias_V_[check(tip)]; }
  void coarse_step_nm(Eigen::Index tip, double step_nm) override;

  void step(const Eigen::ArrayXd& z_command_V, const Eigen::ArrayXd& x_nm,
            const Eigen::ArrayXd& y_nm, Eigen::ArrayXd& channel_V) noexcept override;
  bool supports_shards() const noexcept override { return true; }
  // Neighbour crosstalk (mechanical, or capacitive from a neighbour's drive) reads other tips'
  // committed state every sample; without it a tip depends only on its own channel.
  bool supports_time_blocks() const noexcept override {
    return config_.crosstalk.mechanical_coupling == 0.0 &&
           config_.crosstalk.neighbour_capacitance_F == 0.0;
  }
  void step_shard(Eigen::Index tip_begin, Eigen::Index tip_end, Eigen::Index channel_begin,
                  Eigen::Index channel_end, const Eigen::ArrayXd& z_command_V, const Eigen::ArrayXd& x_nm,
                  const Eigen::ArrayXd& y_nm, Eigen::ArrayXd& channel_V,
                  std::int64_t ahead) noexcept override;
  void commit_samples(std::int64_t samples) noexcept override;
  void faults(Eigen::Array<std::uint8_t, Eigen::Dynamic, 1>& out) const noexcept override;
  void faults(Eigen::Array<std::uint8_t, Eigen::Dynamic, 1>& out, Eigen::Index begin,
              Eigen::Index end) const noexcept override;
  void clear_fault(Eigen::Index tip) override;

  std::complex<double> z_response_nm_per_V(Eigen::Index tip, double frequency_hz) const override;
  std::complex<double> z_response_at_nm_per_V(Eigen::Index tip, double frequency_hz,
                                              double z_command_V) const override;
  std::complex<double> current_response_V_per_A(Eigen::Index channel,
                                                  double frequency_hz) const override;
  double adc_full_scale_V() const noexcept override { return config_.adc.range_V; }
  // 0 when dithered: the DAC's error is then noise, not spurs on a mate's tone.
  double dac_lsb_V() const noexcept override {
    return config_.quantization && !config_.dac_dither ? dac_lsb_ : 0.0;
  }
  // 0 when the preamp's own noise at the ADC (first-order: density R sqrt(pi f_c / 2)) exceeds
  // a step: it dithers the ADC, whose error is then noise too.
  double adc_lsb_V() const noexcept override;
  double mechanical_gain(Eigen::Index tip, double frequency_hz) const override;
  double static_compliance_gain(Eigen::Index tip, double z_command_V) const override;
  double electrostatic_resonance_hz() const noexcept override {
    return config_.actuator.kind == sim::ActuatorKind::mems ? config_.actuator.resonance_hz : 0.0;
  }
  double actuator_resonance_hz() const noexcept override { return config_.actuator.resonance_hz; }
  std::vector<int> neighbours(Eigen::Index tip) const override;  // 4-connected grid neighbours
  double mechanical_coupling() const noexcept override { return config_.crosstalk.mechanical_coupling; }
  double neighbour_capacitance_F() const noexcept override { return config_.crosstalk.neighbour_capacitance_F; }
  double static_extension_nm(Eigen::Index tip, double z_command_V) const override;
  double z_sensitivity_nm_per_V(Eigen::Index tip, double z_command_V) const override;

  // --- simulation truth (not available from hardware) ---------------------------------------
  const SimulatedTipBankConfig& config() const noexcept { return config_; }
  const Eigen::ArrayXd& gap_nm() const noexcept { return gap_nm_; }
  const Eigen::ArrayXd& current_A() const noexcept { return current_A_; }   // noiseless junction
  const Eigen::ArrayXd& height_nm() const noexcept { return h_nm_; }        // h under each tip
  const Eigen::ArrayXd& barrier_eV() const noexcept { return phi_eV_; }
  const Eigen::ArrayXd& conductance_S() const noexcept { return sigma_S_; }
  const Eigen::ArrayXd& extension_nm() const noexcept { return actuators_.displacement_nm(); }
  const Eigen::ArrayXd& base_nm() const noexcept { return base_nm_; }
  const Eigen::ArrayXd& true_x_nm() const noexcept { return true_x_nm_; }
  const Eigen::ArrayXd& true_y_nm() const noexcept { return true_y_nm_; }
  double min_gap_nm(Eigen::Index tip) const { return min_gap_nm_[check(tip)]; }
  // Means of the gap and of h under each tip over the samples since the last call (then
  // restarted): truth to set beside block-averaged measurements. A point sample would alias
  // the modulation (a block of whole modulation periods always ends at the same phase).
  void take_block_means(Eigen::ArrayXd& gap_nm, Eigen::ArrayXd& height_nm);
  std::int64_t contact_samples(Eigen::Index tip) const { return contact_samples_[check(tip)]; }
  double time_s() const noexcept { return static_cast<double>(sample_count_) / config_.sample_rate_hz; }
  const sim::Surface& surface() const noexcept { return *surface_; }
  // The per-tip feature cache in use (null unless the surface is a Si100Surface and
  // config.surface_cache is on).
  const sim::Si100SurfaceCache* surface_cache() const noexcept { return surface_cache_.get(); }
  // Replace the surface (between steps), e.g. to raise a step for a crash scenario.
  void set_surface(std::shared_ptr<const sim::Surface> surface);
  void set_base_nm(Eigen::Index tip, double base_nm);
  // Hold the lateral position of a tip (x, y) in the surface frame (used by tests).
  Eigen::Vector2d origin_nm(Eigen::Index tip) const { return origin_[check(tip)]; }

 private:
  Eigen::Index check(Eigen::Index tip) const;
  void build_neighbours();
  void check_coupling_stability() const;
  double static_drive_V(double z_command_V) const noexcept;  // HV output for a command held  // throws: coupling the sampled model cannot keep stable
  void build_calibration();

  SimulatedTipBankConfig config_;
  std::shared_ptr<const sim::Surface> surface_;
  std::unique_ptr<sim::Si100SurfaceCache> surface_cache_;  // over surface_, when it is a Si100Surface
  const sim::Surface* sampler_ = nullptr;                  // what step_shard samples: cache or surface
  void attach_surface();
  Eigen::Index n_;
  mux::ChannelTopology topology_;
  sim::HvAmplifierBank hv_;
  sim::ZActuatorBank actuators_;
  sim::PreampBank preamps_;
  sim::RngBank shot_rng_;     // one shot-noise stream per tip
  Eigen::ArrayXd shot_draw_;  // scratch: this sample's draws
  sim::RngBank dither_rng_;     // one DAC-dither stream per tip (dac_dither)
  Eigen::ArrayXd dither_draw_;  // scratch: this sample's dither, in DAC steps
  std::vector<Eigen::Vector2d> origin_;
  std::vector<int> neighbour_start_, neighbour_index_;  // CSR over grid neighbours
  std::vector<int> channel_of_;
  std::vector<int> channel_first_;  // channel c holds tips [first[c], first[c + 1]) ...
  bool channels_in_runs_ = false;   // ... when every channel is such a run
  Eigen::ArrayXd bias_V_, base_nm_, dac_V_, extra_force_N_;
  // Crosstalk sources other shards may read, in a ring of three samples indexed by
  // sample_count_ % 3: [cur] = state at the start of this sample (read), [prev] = one sample
  // earlier (read, for dV/dt), [next] = written by each shard for its own tips at the end of its
  // step. No serial copy between samples (that would pull every other shard's fresh data across
  // cores each sample), and no shard ever writes what another may still be reading.
  Eigen::ArrayXd z_ring_nm_[3], v_ring_nm_per_s_[3], drive_ring_V_[3];
  bool crosstalk_on_ = false;
  Eigen::ArrayXd acc_gap_nm_, acc_h_nm_;
  std::int64_t acc_samples_ = 0;
  double dac_lsb_ = 0, dac_half_codes_ = 0, adc_lsb_ = 0, adc_half_codes_ = 0;
  Eigen::ArrayXd true_x_nm_, true_y_nm_, h_nm_, phi_eV_, sigma_S_, gap_nm_, current_A_;
  Eigen::ArrayXd node_current_A_, channel_current_A_, min_gap_nm_;
  Eigen::ArrayXd cos_rot_, sin_rot_, scale_;
  Eigen::Array<std::int64_t, Eigen::Dynamic, 1> contact_samples_;
  std::int64_t sample_count_ = 0;
  bool any_lateral_error_ = false;
  // Calibration curve on a uniform command grid (shared: every tip has the same actuator).
  std::vector<double> cal_ext_nm_;
  double cal_u0_ = -10.0, cal_du_ = 1.0;
  double z_max_V_ = 10.0;
};

}  // namespace stmarray::tips
