#include "tips/simulated_tip_bank.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>
#include <string>

#include "sim/junction.hpp"
#include "sim/noise.hpp"
#include "sim/units.hpp"

namespace stmarray::tips {

namespace {
// Stream ids for derive_seed(seed, tip_id * kStreams + stream).
constexpr std::uint64_t kStreams = 8;
constexpr std::uint64_t kStreamThermal = 1;
constexpr std::uint64_t kStreamShot = 2;
constexpr std::uint64_t kStreamPreamp = 3;
constexpr std::uint64_t kStreamDither = 4;

std::string where(const char* what) { return std::string("SimulatedTipBank: ") + what; }
}  // namespace

void CrosstalkParams::validate() const {
  if (!(mechanical_coupling >= 0.0 && mechanical_coupling < 0.25))
    throw std::invalid_argument(where("crosstalk.mechanical_coupling must be in [0, 0.25), got ") +
                                std::to_string(mechanical_coupling));
  if (!(self_capacitance_F >= 0.0 && self_capacitance_F < 1e-9))
    throw std::invalid_argument(where("crosstalk.self_capacitance_F must be in [0, 1 nF) (typical 1-10 fF), got ") +
                                num_text(self_capacitance_F));
  if (!(neighbour_capacitance_F >= 0.0 && neighbour_capacitance_F < 1e-9))
    throw std::invalid_argument(where("crosstalk.neighbour_capacitance_F must be in [0, 1 nF) (typical 1-10 fF), got ") +
                                num_text(neighbour_capacitance_F));
}

void SimulatedTipBankConfig::validate() const {
  if (n_tips < 1) throw std::invalid_argument(where("n_tips must be >= 1, got ") + std::to_string(n_tips));
  if (!(sample_rate_hz > 0.0) || !std::isfinite(sample_rate_hz))
    throw std::invalid_argument(where("sample_rate_hz must be > 0"));
  if (first_tip_id < 0) throw std::invalid_argument(where("first_tip_id must be >= 0"));
  if (topology.n_tips() != 0 && topology.n_tips() != n_tips)
    throw std::invalid_argument(where("topology has ") + std::to_string(topology.n_tips()) +
                                " tips but n_tips is " + std::to_string(n_tips));
  actuator.validate();
  hv_amplifier.validate();
  preamp.validate();
  dac.validate();
  adc.validate();
  if (!std::isfinite(bias_V) || std::abs(bias_V) > 20.0)
    throw std::invalid_argument(where("bias_V must be within +-20 V, got ") + std::to_string(bias_V));
  if (!(initial_gap_nm > 0.0) || !std::isfinite(initial_gap_nm))
    throw std::invalid_argument(where("initial_gap_nm must be > 0"));
  crosstalk.validate();
  if (!origin_nm.empty() && static_cast<Eigen::Index>(origin_nm.size()) != n_tips)
    throw std::invalid_argument(where("origin_nm must be empty or have one entry per tip"));
  if (!lateral_error.empty() && static_cast<Eigen::Index>(lateral_error.size()) != n_tips)
    throw std::invalid_argument(where("lateral_error must be empty or have one entry per tip"));
  if (grid_cols < 0 || pitch_nm < 0.0)
    throw std::invalid_argument(where("grid_cols and pitch_nm must be >= 0"));
}

SimulatedTipBank::SimulatedTipBank(const SimulatedTipBankConfig& config,
                                   std::shared_ptr<const sim::Surface> surface)
    : config_(config),
      surface_(std::move(surface)),
      n_(config.n_tips),
      hv_(config.n_tips, config.sample_rate_hz),
      actuators_(config.n_tips, config.sample_rate_hz),
      preamps_(config.topology.n_tips() ? config.topology.n_channels() : config.n_tips,
               config.sample_rate_hz) {
  config_.validate();
  if (!surface_) throw std::invalid_argument(where("a surface is required"));
  attach_surface();
  topology_ = config_.topology.n_tips() ? config_.topology : mux::ChannelTopology::dedicated(n_);
  channel_of_ = topology_.channel_of_tip();
  // Channels that are consecutive runs of tips, in order, are summed run by run (a register
  // accumulator per channel, not a scatter through memory); the additions are the same.
  channel_first_.assign(static_cast<std::size_t>(topology_.n_channels()) + 1, 0);
  channels_in_runs_ = true;
  for (Eigen::Index c = 0; c < topology_.n_channels(); ++c) {
    const std::vector<int>& on = topology_.tips_on(c);
    const int first = channel_first_[static_cast<std::size_t>(c)];
    for (std::size_t j = 0; j < on.size(); ++j) channels_in_runs_ = channels_in_runs_ && on[j] == first + static_cast<int>(j);
    channel_first_[static_cast<std::size_t>(c) + 1] = first + static_cast<int>(on.size());
  }

  const auto zeros = Eigen::ArrayXd::Zero(n_);
  bias_V_ = Eigen::ArrayXd::Constant(n_, config_.bias_V);
  dac_V_ = zeros;
  extra_force_N_ = zeros;
  true_x_nm_ = true_y_nm_ = h_nm_ = phi_eV_ = sigma_S_ = gap_nm_ = current_A_ = zeros;
  node_current_A_ = zeros;
  channel_current_A_ = Eigen::ArrayXd::Zero(topology_.n_channels());
  min_gap_nm_ = Eigen::ArrayXd::Constant(n_, 1e300);
  acc_gap_nm_ = acc_h_nm_ = zeros;
  contact_samples_ = Eigen::Array<std::int64_t, Eigen::Dynamic, 1>::Zero(n_);

  // Geometry.
  const int cols = config_.grid_cols > 0
                       ? config_.grid_cols
                       : static_cast<int>(std::ceil(std::sqrt(static_cast<double>(n_))));
  config_.grid_cols = cols;
  origin_.resize(n_);
  for (Eigen::Index k = 0; k < n_; ++k) {
    if (!config_.origin_nm.empty()) {
      origin_[k] = config_.origin_nm[k];
    } else {
      const Eigen::Index g = k + config_.first_tip_id;
      origin_[k] = Eigen::Vector2d(static_cast<double>(g % cols) * config_.pitch_nm,
                                   static_cast<double>(g / cols) * config_.pitch_nm);
    }
  }
  cos_rot_ = Eigen::ArrayXd::Ones(n_);
  sin_rot_ = zeros;
  scale_ = Eigen::ArrayXd::Ones(n_);
  if (!config_.lateral_error.empty()) {
    for (Eigen::Index k = 0; k < n_; ++k) {
      const LateralError& e = config_.lateral_error[k];
      cos_rot_[k] = std::cos(e.rotation_rad);
      sin_rot_[k] = std::sin(e.rotation_rad);
      scale_[k] = 1.0 + e.scale;
    }
    any_lateral_error_ = true;
  }
  build_neighbours();
  check_coupling_stability();

  // Per-tip physics and seeds.
  actuators_.set_thermal_noise(config_.thermal_noise);
  shot_rng_ = sim::RngBank(n_);
  shot_draw_.setZero(n_);
  dither_rng_ = sim::RngBank(n_);
  dither_draw_.setZero(n_);
  for (Eigen::Index k = 0; k < n_; ++k) {
    const std::uint64_t id = static_cast<std::uint64_t>(config_.first_tip_id + k);
    hv_.configure(k, config_.hv_amplifier);
    actuators_.configure(k, config_.actuator);
    actuators_.set_seed(k, sim::derive_seed(config_.seed, id * kStreams + kStreamThermal));
    shot_rng_.seed(k, sim::derive_seed(config_.seed, id * kStreams + kStreamShot));
    dither_rng_.seed(k, sim::derive_seed(config_.seed, id * kStreams + kStreamDither));
  }
  preamps_.set_noise(config_.preamp_noise);
  for (Eigen::Index c = 0; c < topology_.n_channels(); ++c) {
    preamps_.configure(c, config_.preamp);
    const std::uint64_t id =
        static_cast<std::uint64_t>(config_.first_tip_id + topology_.tips_on(c).front());
    preamps_.set_seed(c, sim::derive_seed(config_.seed, id * kStreams + kStreamPreamp));
  }

  build_calibration();

  // Start fully retracted (the lowest usable command) at initial_gap_nm.
  dac_V_.setConstant(config_.quantization ? config_.dac.quantize(z_command_min_V()) : z_command_min_V());
  hv_.reset(dac_V_);
  actuators_.reset(hv_.output_V());
  if (config_.crosstalk.mechanical_coupling > 0.0) {
    // At rest the neighbours' extensions push too (the stepped model's force, c k sum z_j): start
    // in that coupled equilibrium, so that the gap is initial_gap_nm from the first sample (from
    // the uncoupled one, a 2x2 piezotube grid at c = 1e-2 drifted from 10 to 19.6 nm).
    // Jacobi iteration: the coupling is below what the stepped model keeps stable.
    const double c = config_.crosstalk.mechanical_coupling * config_.actuator.stiffness_N_per_m * 1e-9;
    Eigen::ArrayXd force = Eigen::ArrayXd::Zero(n_);
    for (int it = 0; it < 200; ++it) {
      const Eigen::ArrayXd z = actuators_.displacement_nm();
      for (Eigen::Index k = 0; k < n_; ++k) {
        double sum = 0.0;
        for (int q = neighbour_start_[k]; q < neighbour_start_[k + 1]; ++q) sum += z[neighbour_index_[q]];
        force[k] = c * sum;
      }
      actuators_.reset(hv_.output_V(), force);
      if (((actuators_.displacement_nm() - z).abs() <= 1e-12 * (1.0 + z.abs())).all()) break;
    }
  }
  base_nm_ = Eigen::ArrayXd::Constant(n_, config_.initial_gap_nm) + actuators_.displacement_nm();
  for (Eigen::Index k = 0; k < n_; ++k) {
    const sim::SurfaceSample s = surface_->sample(origin_[k].x(), origin_[k].y());
    base_nm_[k] += s.height_nm;
  }
  preamps_.reset(channel_current_A_);
  for (int r = 0; r < 3; ++r) {
    drive_ring_V_[r] = hv_.output_V();
    z_ring_nm_[r] = actuators_.displacement_nm();
    v_ring_nm_per_s_[r] = actuators_.velocity_nm_per_s();
  }
  crosstalk_on_ = config_.crosstalk.mechanical_coupling > 0.0 || config_.crosstalk.self_capacitance_F > 0.0 ||
                  config_.crosstalk.neighbour_capacitance_F > 0.0;
  dac_lsb_ = config_.dac.lsb_V();
  dac_half_codes_ = std::ldexp(1.0, config_.dac.bits - 1);
  adc_lsb_ = config_.adc.lsb_V();
  adc_half_codes_ = std::ldexp(1.0, config_.adc.bits - 1);
}

void SimulatedTipBank::build_calibration() {
  const int points = 1024;
  const double lo = -config_.dac.range_V, hi = config_.dac.range_V;
  cal_u0_ = lo;
  cal_du_ = (hi - lo) / (points - 1);
  cal_ext_nm_.assign(points, 0.0);
  z_max_V_ = hi - kDacHeadroom_V;
  const double limit_nm = 0.8 * config_.actuator.gap_nm / 3.0;
  const double gain = config_.hv_amplifier.gain;
  bool capped = false;
  for (int i = 0; i < points; ++i) {
    const double u = lo + cal_du_ * i;
    bool pull_in = false;
    double z = actuators_.static_displacement_nm(0, gain * u, &pull_in);
    if (config_.actuator.kind == sim::ActuatorKind::mems && !capped && (pull_in || z > limit_nm)) {
      z_max_V_ = i > 0 ? lo + cal_du_ * (i - 1) : lo;
      capped = true;
    }
    if (pull_in) z = config_.actuator.gap_nm / 3.0;
    cal_ext_nm_[i] = z;
  }
}

double SimulatedTipBank::static_extension_nm(Eigen::Index tip, double u) const {
  (void)tip;
  const double x = (std::clamp(u, cal_u0_, -cal_u0_) - cal_u0_) / cal_du_;
  const int i = std::min(static_cast<int>(x), static_cast<int>(cal_ext_nm_.size()) - 2);
  const double f = x - i;
  return cal_ext_nm_[i] * (1.0 - f) + cal_ext_nm_[i + 1] * f;
}

double SimulatedTipBank::z_sensitivity_nm_per_V(Eigen::Index tip, double u) const {
  (void)tip;
  const double x = (std::clamp(u, cal_u0_, -cal_u0_) - cal_u0_) / cal_du_;
  const int i = std::min(static_cast<int>(x), static_cast<int>(cal_ext_nm_.size()) - 2);
  return (cal_ext_nm_[i + 1] - cal_ext_nm_[i]) / cal_du_;
}

std::vector<int> SimulatedTipBank::neighbours(Eigen::Index tip) const {
  if (tip < 0 || tip >= n_) return {};
  return {neighbour_index_.begin() + neighbour_start_[tip], neighbour_index_.begin() + neighbour_start_[tip + 1]};
}

mux::Neighbours grid_neighbours(Eigen::Index first, Eigen::Index count, int cols) {
  mux::Neighbours out(static_cast<std::size_t>(count > 0 ? count : 0));
  if (cols < 1) return out;
  for (Eigen::Index k = 0; k < count; ++k) {
    const Eigen::Index g = k + first;
    const Eigen::Index r = g / cols, c = g % cols;
    const Eigen::Index cand[4][2] = {{r - 1, c}, {r + 1, c}, {r, c - 1}, {r, c + 1}};
    for (const auto& rc : cand) {
      if (rc[0] < 0 || rc[1] < 0 || rc[1] >= cols) continue;
      const Eigen::Index j = rc[0] * cols + rc[1] - first;
      if (j < 0 || j >= count) continue;
      out[static_cast<std::size_t>(k)].push_back(static_cast<int>(j));
    }
  }
  return out;
}

double default_preamp_gain_V_per_A(Eigen::Index tips_on_channel) {
  const sim::PreampParams paper;
  return tips_on_channel > 8 ? 4.0 / (static_cast<double>(tips_on_channel) * 1e-9) : paper.gain_V_per_A;
}

void SimulatedTipBank::build_neighbours() {
  // Restricted to tips hosted by this bank, as compressed rows.
  const mux::Neighbours nb = grid_neighbours(config_.first_tip_id, n_, config_.grid_cols);
  neighbour_start_.assign(n_ + 1, 0);
  neighbour_index_.clear();
  for (Eigen::Index k = 0; k < n_; ++k) {
    for (int j : nb[static_cast<std::size_t>(k)]) neighbour_index_.push_back(j);
    neighbour_start_[k + 1] = static_cast<int>(neighbour_index_.size());
  }
}

Eigen::Index SimulatedTipBank::check(Eigen::Index tip) const {
  if (tip < 0 || tip >= n_)
    throw std::out_of_range(where("tip index ") + std::to_string(tip) + " out of range [0, " +
                            std::to_string(n_) + ")");
  return tip;
}

std::string SimulatedTipBank::describe() const {
  std::ostringstream s;
  s << "SimulatedTipBank(" << n_ << " tips, " << topology_.describe() << ", "
    << (config_.actuator.kind == sim::ActuatorKind::mems ? "MEMS" : "piezotube") << ", "
    << config_.sample_rate_hz << " Hz, seed " << config_.seed << ")";
  return s.str();
}

void SimulatedTipBank::set_bias_V(Eigen::Index tip, double bias_V) {
  check(tip);
  require_idle("SimulatedTipBank::set_bias_V");
  if (!std::isfinite(bias_V) || std::abs(bias_V) > 20.0)
    throw std::invalid_argument(where("bias_V must be finite and within +-20 V, got ") +
                                std::to_string(bias_V));
  bias_V_[tip] = bias_V;
}

void SimulatedTipBank::coarse_step_nm(Eigen::Index tip, double step_nm) {
  check(tip);
  if (!std::isfinite(step_nm) || std::abs(step_nm) > 1e5)
    throw std::invalid_argument(where("coarse step must be finite and below 100 um"));
  base_nm_[tip] -= step_nm;
}

void SimulatedTipBank::set_base_nm(Eigen::Index tip, double base_nm) {
  check(tip);
  require_idle("SimulatedTipBank::set_base_nm");
  if (!std::isfinite(base_nm))
    throw std::invalid_argument(where("base_nm must be finite, got ") + num_text(base_nm));
  base_nm_[tip] = base_nm;
}

void SimulatedTipBank::set_surface(std::shared_ptr<const sim::Surface> surface) {
  require_idle("SimulatedTipBank::set_surface");
  if (!surface) throw std::invalid_argument(where("a surface is required"));
  surface_ = std::move(surface);
  attach_surface();
}

void SimulatedTipBank::check_coupling_stability() const {
  // The coupling force is sampled, so it reaches a tip a little late: at the resonance w0 the
  // midpoint estimate z + v T/2 over a held sample lags by phi = w0 T/2 - atan(w0 T/2), with
  // gain |1 + i w0 T/2| sinc(w0 T/2) (the hold). The array's in-phase mode couples with the
  // adjacency's largest eigenvalue mu (4 for an endless grid, 3.24 for 4 x 4): it sees negative
  // damping coupling mu |H| sin(phi) against the actuator's own 1/Q, and beyond that the
  // simulated array rings up (measured: a 4x4 MEMS array at 100 kHz holds at coupling 0.018 and
  // rings up at 0.025). Refuse that, rather than simulate an instability.
  const double coupling = config_.crosstalk.mechanical_coupling;
  if (!(coupling > 0.0) || neighbour_index_.empty()) return;
  // mu by power iteration on the (symmetric, non-negative) adjacency.
  Eigen::ArrayXd v = Eigen::ArrayXd::Ones(n_), w(n_);
  double mu = 0.0;
  for (int it = 0; it < 200; ++it) {
    for (Eigen::Index k = 0; k < n_; ++k) {
      double s = 0.0;
      for (int q = neighbour_start_[k]; q < neighbour_start_[k + 1]; ++q) s += v[neighbour_index_[q]];
      w[k] = s;
    }
    const double next = w.matrix().norm() / v.matrix().norm();
    v = w / w.maxCoeff();
    if (std::abs(next - mu) < 1e-9 * next) {
      mu = next;
      break;
    }
    mu = next;
  }
  const double half = 0.5 * kTwoPi * config_.actuator.resonance_hz / config_.sample_rate_hz;
  const double phi = half - std::atan(half);
  const double loss = std::hypot(1.0, half) * (std::sin(half) / half) * std::sin(phi);
  const double limit = 1.0 / (config_.actuator.quality_factor * loss * mu);
  if (coupling > limit)
    throw std::invalid_argument(
        where("crosstalk.mechanical_coupling ") + num_text(coupling) + " is more than this actuator (" +
        num_text(config_.actuator.resonance_hz) + " Hz, Q " + num_text(config_.actuator.quality_factor) +
        ") on this grid can be simulated stably at " + num_text(config_.sample_rate_hz) +
        " Hz: the sampled coupling would act as negative damping. Keep it <= " + num_text(limit) +
        ", or raise sample_rate_hz");
}

void SimulatedTipBank::attach_surface() {
  surface_cache_.reset();
  sampler_ = surface_.get();
  const auto* si = dynamic_cast<const sim::Si100Surface*>(surface_.get());
  if (si != nullptr && config_.surface_cache) {
    sim::Si100SurfaceCache::Params p;
    p.max_tips = static_cast<int>(n_);
    surface_cache_ = std::make_unique<sim::Si100SurfaceCache>(*si, p);
    sampler_ = surface_cache_.get();
  }
}

void SimulatedTipBank::step(const Eigen::ArrayXd& z_command_V, const Eigen::ArrayXd& x_nm,
                            const Eigen::ArrayXd& y_nm, Eigen::ArrayXd& channel_V) noexcept {
  step_shard(0, n_, 0, topology_.n_channels(), z_command_V, x_nm, y_nm, channel_V, 0);
  commit_samples(1);
}

namespace {
// Same arithmetic as sim::Quantizer::quantize with the constants hoisted out of the loop.
inline double quantize(double v, double lsb, double half_codes) noexcept {
  if (v != v) return 0.0;
  double code = std::floor(v / lsb + 0.5);
  code = code < -half_codes ? -half_codes : code;
  code = code > half_codes - 1.0 ? half_codes - 1.0 : code;
  return code * lsb;
}

// Gap, junction current and the gap statistics for tips [b, e). Out of line and branch-free over
// restrict pointers, so the loop and its exponential vectorise (inlined into step_shard, GCC 12
// does not vectorise it).
[[gnu::noinline]] STMARRAY_WIDE_SIMD void junction_range(const double* __restrict z, const double* __restrict base,
                                      const double* __restrict h, const double* __restrict phi,
                                      const double* __restrict sigma, const double* __restrict bias,
                                      double* __restrict gap, double* __restrict acc_gap,
                                      double* __restrict acc_h, double* __restrict current,
                                      double* __restrict min_gap, std::int64_t* __restrict contact,
                                      Eigen::Index b, Eigen::Index e) noexcept {
  for (Eigen::Index k = b; k < e; ++k) {
    const double g = base[k] - z[k] - h[k];
    gap[k] = g;
    acc_gap[k] += g;
    acc_h[k] += h[k];
    current[k] = sim::Junction::current_A(g, phi[k], sigma[k], bias[k]);
    min_gap[k] = g < min_gap[k] ? g : min_gap[k];
    contact[k] += g <= 0.0 ? 1 : 0;
  }
}

}  // namespace

void SimulatedTipBank::step_shard(Eigen::Index tb, Eigen::Index te, Eigen::Index cb, Eigen::Index ce,
                                  const Eigen::ArrayXd& z_command_V, const Eigen::ArrayXd& x_nm,
                                  const Eigen::ArrayXd& y_nm, Eigen::ArrayXd& channel_V,
                                  std::int64_t ahead) noexcept {
  const double fs = config_.sample_rate_hz;
  const std::int64_t now = sample_count_ + ahead;
  const double t = static_cast<double>(now) / fs;
  const Eigen::Index m = te - tb;
  const int r_cur = static_cast<int>(now % 3), r_next = (r_cur + 1) % 3, r_prev = (r_cur + 2) % 3;
  const Eigen::ArrayXd& z_cur = z_ring_nm_[r_cur];
  const Eigen::ArrayXd& d_cur = drive_ring_V_[r_cur];
  const Eigen::ArrayXd& d_prev = drive_ring_V_[r_prev];

  // DAC and HV amplifier; the actuator sees the HV output held over this sample.
  if (config_.quantization && config_.dac_dither) {
    dither_rng_.triangular(dither_draw_.data(), tb, te);
    for (Eigen::Index k = tb; k < te; ++k)
      dac_V_[k] = quantize(z_command_V[k] + dither_draw_[k] * dac_lsb_, dac_lsb_, dac_half_codes_);
  } else if (config_.quantization) {
    for (Eigen::Index k = tb; k < te; ++k) dac_V_[k] = quantize(z_command_V[k], dac_lsb_, dac_half_codes_);
  } else {
    dac_V_.segment(tb, m) = z_command_V.segment(tb, m).max(-config_.dac.range_V).min(config_.dac.range_V);
  }
  const Eigen::ArrayXd& drive = hv_.output_V();

  // Mechanical crosstalk: neighbours' extensions push on each tip. The force is held over the
  // sample, so it takes the neighbours' extension at the sample's middle, z + v T / 2 from the
  // state committed last sample: the extension at its start alone lags by half a sample, 45
  // degrees at a MEMS resonance of fs / 4, which made coupled MEMS arrays oscillate.
  if (config_.crosstalk.mechanical_coupling > 0.0) {
    const double c = config_.crosstalk.mechanical_coupling * config_.actuator.stiffness_N_per_m * 1e-9;
    const double half_T = 0.5 / fs;
    const Eigen::ArrayXd& v_cur = v_ring_nm_per_s_[r_cur];
    for (Eigen::Index k = tb; k < te; ++k) {
      double s = 0.0;
      for (int q = neighbour_start_[k]; q < neighbour_start_[k + 1]; ++q) {
        const int j = neighbour_index_[q];
        s += z_cur[j] + half_T * v_cur[j];
      }
      extra_force_N_[k] = c * s;
    }
  }
  actuators_.step(drive, extra_force_N_, tb, te);
  hv_.step(dac_V_, tb, te);

  // Lateral position in the surface frame.
  if (any_lateral_error_) {
    for (Eigen::Index k = tb; k < te; ++k) {
      const LateralError& e = config_.lateral_error[k];
      const double cx = scale_[k] * (cos_rot_[k] * x_nm[k] - sin_rot_[k] * y_nm[k]);
      const double cy = scale_[k] * (sin_rot_[k] * x_nm[k] + cos_rot_[k] * y_nm[k]);
      true_x_nm_[k] = origin_[k].x() + cx + e.offset_x_nm + e.drift_x_nm_per_s * t;
      true_y_nm_[k] = origin_[k].y() + cy + e.offset_y_nm + e.drift_y_nm_per_s * t;
    }
  } else {
    for (Eigen::Index k = tb; k < te; ++k) {
      true_x_nm_[k] = origin_[k].x() + x_nm[k];
      true_y_nm_[k] = origin_[k].y() + y_nm[k];
    }
  }
  sampler_->sample_range(true_x_nm_, true_y_nm_, h_nm_, phi_eV_, sigma_S_, tb, te);

  // Junction.
  junction_range(actuators_.displacement_nm().data(), base_nm_.data(), h_nm_.data(), phi_eV_.data(),
                 sigma_S_.data(), bias_V_.data(), gap_nm_.data(), acc_gap_nm_.data(),
                 acc_h_nm_.data(), current_A_.data(), min_gap_nm_.data(),
                 contact_samples_.data(), tb, te);
  if (config_.shot_noise) {
    const double e_fs = kElementaryCharge_C * fs;
    shot_rng_.normal(shot_draw_.data(), tb, te);
    for (Eigen::Index k = tb; k < te; ++k)
      node_current_A_[k] = current_A_[k] + std::sqrt(e_fs * std::abs(current_A_[k])) * shot_draw_[k];
  } else {
    node_current_A_.segment(tb, m) = current_A_.segment(tb, m);
  }
  const CrosstalkParams& xt = config_.crosstalk;
  if (xt.self_capacitance_F > 0.0 || xt.neighbour_capacitance_F > 0.0) {
    // i = C dV/dt of the actuator drives (backward difference over the last sample; committed
    // values, so a neighbour in another shard is seen the same way).
    for (Eigen::Index k = tb; k < te; ++k) {
      double dv = xt.self_capacitance_F * (d_cur[k] - d_prev[k]);
      for (int q = neighbour_start_[k]; q < neighbour_start_[k + 1]; ++q) {
        const int j = neighbour_index_[q];
        dv += xt.neighbour_capacitance_F * (d_cur[j] - d_prev[j]);
      }
      node_current_A_[k] += dv * fs;
    }
  }

  if (crosstalk_on_) {
    z_ring_nm_[r_next].segment(tb, m) = actuators_.displacement_nm().segment(tb, m);
    v_ring_nm_per_s_[r_next].segment(tb, m) = actuators_.velocity_nm_per_s().segment(tb, m);
    drive_ring_V_[r_next].segment(tb, m) = hv_.output_V().segment(tb, m);
  }

  // Channel sums, preamps, ADC (this shard's channels hold exactly this shard's tips).
  if (channels_in_runs_) {
    for (Eigen::Index c = cb; c < ce; ++c) {
      double sum = 0.0;
      for (int k = channel_first_[static_cast<std::size_t>(c)]; k < channel_first_[static_cast<std::size_t>(c) + 1]; ++k)
        sum += node_current_A_[k];
      channel_current_A_[c] = sum;
    }
  } else {
    channel_current_A_.segment(cb, ce - cb).setZero();
    for (Eigen::Index k = tb; k < te; ++k) channel_current_A_[channel_of_[k]] += node_current_A_[k];
  }
  preamps_.step(channel_current_A_, cb, ce);
  const Eigen::ArrayXd& out = preamps_.output_V();
  if (config_.quantization) {
    for (Eigen::Index c = cb; c < ce; ++c) channel_V[c] = quantize(out[c], adc_lsb_, adc_half_codes_);
  } else {
    channel_V.segment(cb, ce - cb) =
        out.segment(cb, ce - cb).max(-config_.adc.range_V).min(config_.adc.range_V);
  }
}

void SimulatedTipBank::commit_samples(std::int64_t samples) noexcept {
  sample_count_ += samples;  // advances the crosstalk ring: [next] becomes [cur]
  acc_samples_ += samples;
}

void SimulatedTipBank::take_block_means(Eigen::ArrayXd& gap_nm, Eigen::ArrayXd& height_nm) {
  if (acc_samples_ == 0) {
    gap_nm = gap_nm_;
    height_nm = h_nm_;
    return;
  }
  const double inv = 1.0 / static_cast<double>(acc_samples_);
  gap_nm = acc_gap_nm_ * inv;
  height_nm = acc_h_nm_ * inv;
  acc_gap_nm_.setZero();
  acc_h_nm_.setZero();
  acc_samples_ = 0;
}

void SimulatedTipBank::faults(Eigen::Array<std::uint8_t, Eigen::Dynamic, 1>& out) const noexcept {
  faults(out, 0, n_);
}

void SimulatedTipBank::faults(Eigen::Array<std::uint8_t, Eigen::Dynamic, 1>& out, Eigen::Index begin,
                              Eigen::Index end) const noexcept {
  const std::uint8_t* __restrict pulled = actuators_.pulled_in_flags().data();
  std::uint8_t* __restrict o = out.data();
  constexpr auto kPullIn = static_cast<std::uint8_t>(BankFault::pull_in);
  constexpr auto kNone = static_cast<std::uint8_t>(BankFault::none);
  for (Eigen::Index k = begin; k < end; ++k) o[k] = pulled[k] != 0 ? kPullIn : kNone;
}

void SimulatedTipBank::clear_fault(Eigen::Index tip) {
  check(tip);
  actuators_.clear_pull_in(tip);
}

std::complex<double> SimulatedTipBank::z_response_nm_per_V(Eigen::Index tip,
                                                           double frequency_hz) const {
  check(tip);
  const double op_drive = hv_.output_V()[tip];
  return hv_.response(tip, frequency_hz) * actuators_.response_nm_per_V(tip, frequency_hz, op_drive);
}

double SimulatedTipBank::static_drive_V(double z_command_V) const noexcept {
  // The HV amplifier's static output for the command, kept inside the usable range (a MEMS
  // range ends before pull-in, where no operating point exists).
  const double u = std::clamp(std::isfinite(z_command_V) ? z_command_V : 0.0, z_command_min_V(), z_command_max_V());
  return config_.hv_amplifier.gain * u;
}

std::complex<double> SimulatedTipBank::z_response_at_nm_per_V(Eigen::Index tip, double frequency_hz,
                                                              double z_command_V) const {
  check(tip);
  return hv_.response(tip, frequency_hz) *
         actuators_.response_nm_per_V(tip, frequency_hz, static_drive_V(z_command_V));
}

double SimulatedTipBank::adc_lsb_V() const noexcept {
  if (!config_.quantization) return 0.0;
  if (config_.preamp_noise) {
    const sim::PreampParams& p = config_.preamp;
    const double noise_V = p.input_noise_A_per_rtHz * p.gain_V_per_A * std::sqrt(0.5 * kPi * p.cutoff_hz);
    if (noise_V >= adc_lsb_) return 0.0;
  }
  return adc_lsb_;
}

double SimulatedTipBank::static_compliance_gain(Eigen::Index tip, double z_command_V) const {
  check(tip);
  const double k_eff = actuators_.effective_stiffness_N_per_m(tip, static_drive_V(z_command_V));
  return k_eff > 0.0 ? config_.actuator.stiffness_N_per_m / k_eff : 1.0;
}

double SimulatedTipBank::mechanical_gain(Eigen::Index tip, double frequency_hz) const {
  check(tip);
  // The actuator's response to its drive at the operating point, relative to its static one:
  // the force per volt cancels, the mechanics (resonance, electrostatic softening) remain.
  const double op_drive = hv_.output_V()[tip];
  const double dc = std::abs(actuators_.response_nm_per_V(tip, 0.0, op_drive));
  return dc > 0.0 ? std::abs(actuators_.response_nm_per_V(tip, frequency_hz, op_drive)) / dc : 1.0;
}

std::complex<double> SimulatedTipBank::current_response_V_per_A(Eigen::Index channel,
                                                                double frequency_hz) const {
  if (channel < 0 || channel >= topology_.n_channels())
    throw std::out_of_range(where("channel index out of range"));
  return preamps_.response_V_per_A(channel, frequency_hz);
}

}  // namespace stmarray::tips
