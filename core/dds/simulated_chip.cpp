#include "core/dds/simulated_chip.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>

#include "core/dds/dds_util.hpp"
#include "multiplexer/channel_topology.hpp"
#include "multiplexer/frequency_planner.hpp"
#include "multiplexer/tone_dealing.hpp"
#include "sim/si100_surface.hpp"
#include "sim/surface.hpp"

namespace stmarray::dds {
using detail::num;
namespace {

void require(bool ok, const std::string& what) {
  if (!ok) throw std::invalid_argument("SimulatedChipSpec." + what);
}

}  // namespace

const char* to_string(SurfaceKind kind) noexcept {
  return kind == SurfaceKind::si100 ? "si100" : "corrugated";
}
const char* to_string(ChipActuator kind) noexcept {
  return kind == ChipActuator::mems ? "mems" : "piezotube";
}
const char* to_string(ChipChannels kind) noexcept {
  return kind == ChipChannels::shared ? "shared" : "dedicated";
}

SurfaceKind parse_surface_kind(const std::string& name) {
  if (name == "corrugated") return SurfaceKind::corrugated;
  if (name == "si100") return SurfaceKind::si100;
  throw std::invalid_argument("surface must be 'corrugated' or 'si100', got '" + name + "'");
}
ChipActuator parse_actuator(const std::string& name) {
  if (name == "piezotube") return ChipActuator::piezotube;
  if (name == "mems") return ChipActuator::mems;
  throw std::invalid_argument("actuator must be 'piezotube' or 'mems', got '" + name + "'");
}
ChipChannels parse_channels(const std::string& name) {
  if (name == "dedicated") return ChipChannels::dedicated;
  if (name == "shared") return ChipChannels::shared;
  throw std::invalid_argument("channels must be 'dedicated' or 'shared', got '" + name + "'");
}

int SimulatedChipSpec::grid_cols_resolved() const noexcept {
  if (grid_cols > 0) return grid_cols;
  int c = static_cast<int>(std::ceil(std::sqrt(static_cast<double>(std::max(1, n_tips_total)))));
  return std::max(1, c);
}

int SimulatedChipSpec::grid_rows_resolved() const noexcept {
  const int c = grid_cols_resolved();
  return (std::max(1, n_tips_total) + c - 1) / c;
}

void SimulatedChipSpec::validate() const {
  require(n_tips_total >= 1 && n_tips_total <= 65536,
          "n_tips_total = " + num(n_tips_total) + " must be in [1, 65536]");
  require(grid_cols >= 0, "grid_cols = " + num(grid_cols) + " must be >= 0 (0 = square grid)");
  require(std::isfinite(pitch_nm) && pitch_nm >= 0.0,
          "pitch_nm = " + num(pitch_nm) + " must be finite and >= 0");
  require(std::isfinite(field_nm) && field_nm > 0.0,
          "field_nm = " + num(field_nm) + " must be finite and > 0");
  require(tips_per_channel >= 1, "tips_per_channel = " + num(tips_per_channel) + " must be >= 1");
  require(channels == ChipChannels::shared || tips_per_channel == 1,
          "tips_per_channel = " + num(tips_per_channel) + " needs channels = shared");
  require(std::isfinite(sample_rate_hz) && sample_rate_hz >= 1e3 && sample_rate_hz <= 1e7,
          "sample_rate_hz = " + num(sample_rate_hz) + " must be in [1e3, 1e7]");
  require(std::isfinite(initial_gap_nm) && initial_gap_nm > 0.0,
          "initial_gap_nm = " + num(initial_gap_nm) + " must be > 0");
  require(std::isfinite(bias_V) && bias_V != 0.0 && std::abs(bias_V) <= 20.0,
          "bias_V = " + num(bias_V) + " must be non-zero and within [-20, 20] V (the bank's range)");
  require(std::isfinite(modulation_V) && modulation_V >= 0.0 && modulation_V <= 0.1,
          "modulation_V = " + num(modulation_V) + " must be in [0, 0.1] V");
  require(std::isfinite(modulation_nm) && modulation_nm <= 0.2,
          "modulation_nm = " + num(modulation_nm) + " must be <= 0.2 nm (< 0: the actuator's default, 0: use modulation_V)");
  require(threads >= 1 && threads <= 256, "threads = " + num(threads) + " must be in [1, 256]");
  require(std::isfinite(band_lo_hz) && std::isfinite(band_hi_hz) && band_lo_hz > 0.0 &&
              band_hi_hz > band_lo_hz,
          "band_lo_hz / band_hi_hz = " + num(band_lo_hz) + " / " + num(band_hi_hz) +
              " must satisfy 0 < lo < hi");
  lock_in.validate(sample_rate_hz);
}

void SimulatedChipSpec::validate_range(int first, int count) const {
  validate();
  if (first < 0 || count < 1 || first + static_cast<long long>(count) > n_tips_total) {
    throw std::invalid_argument("tip range [" + num(first) + ", " + num(first + count) +
                                ") is not inside the array's tips [0, " + num(n_tips_total) +
                                "): first must be >= 0, count >= 1");
  }
  if (channels == ChipChannels::shared) {
    const int m = tips_per_channel;
    const bool end_ok = (first + count) % m == 0 || first + count == n_tips_total;
    if (first % m != 0 || !end_ok) {
      throw std::invalid_argument("tip range [" + num(first) + ", " + num(first + count) +
                                  ") splits a shared channel of " + num(m) +
                                  " tips: first and first + count must be multiples of " +
                                  "tips_per_channel (or the end of the array)");
    }
  }
}

scan::ChipGeometryParams SimulatedChipSpec::geometry_params() const {
  scan::ChipGeometryParams p;
  p.cols = grid_cols_resolved();
  p.rows = grid_rows_resolved();
  p.pitch_nm = pitch_nm;
  p.field_nm = field_nm;
  p.seed = seed;
  p.errors =
      calibration_errors ? scan::CalibrationErrorSpread{} : scan::CalibrationErrorSpread::none();
  return p;
}

tips::SimulatedTipBankConfig SimulatedChipSpec::bank_config(const scan::ChipGeometry& geometry,
                                                            int first, int count) const {
  validate_range(first, count);
  tips::SimulatedTipBankConfig cfg;
  cfg.n_tips = count;
  cfg.sample_rate_hz = sample_rate_hz;
  cfg.seed = seed;
  cfg.first_tip_id = first;
  cfg.actuator = actuator == ChipActuator::mems ? sim::ZActuatorParams::mems()
                                                : sim::ZActuatorParams::piezotube();
  cfg.topology = channels == ChipChannels::shared
                     ? mux::ChannelTopology::shared(count, tips_per_channel)
                     : mux::ChannelTopology::dedicated(count);
  // The whole chip's largest channel, so every split of the chip over nodes gives the same gains.
  cfg.preamp.gain_V_per_A = tips::default_preamp_gain_V_per_A(chip_topology().max_tips_per_channel());
  cfg.bias_V = bias_V;
  cfg.initial_gap_nm = initial_gap_nm;
  cfg.shot_noise = cfg.preamp_noise = cfg.thermal_noise = noise;
  cfg.quantization = quantization;
  cfg.dac_dither = dac_dither;
  geometry.apply_to(cfg);
  return cfg;
}

std::shared_ptr<const sim::Surface> SimulatedChipSpec::make_surface() const {
  if (surface == SurfaceKind::si100) {
    sim::Si100Surface::Params p;
    p.seed = surface_seed;
    return std::make_shared<sim::Si100Surface>(p);
  }
  return std::make_shared<sim::CorrugatedSurface>(sim::CorrugatedSurface::Params{});
}

mux::ChannelTopology SimulatedChipSpec::chip_topology() const {
  return channels == ChipChannels::shared ? mux::ChannelTopology::shared(n_tips_total, tips_per_channel)
                                          : mux::ChannelTopology::dedicated(n_tips_total);
}

std::vector<double> SimulatedChipSpec::tone_plan_hz(mux::FrequencyPlanRequest req) const {
  if (channels != ChipChannels::shared || tips_per_channel == 1) return {lock_in.frequency_hz};
  // The engine's request, for the whole chip: tones to deal around every neighbour on it.
  req.tips_per_channel = mux::tones_needed(chip_topology(),
                                           tips::grid_neighbours(0, n_tips_total, grid_cols_resolved()),
                                           false);
  req.tones_for_tips.clear();  // the node's own, not the chip's
  req.tones_reason.clear();
  req.band_lo_hz = band_lo_hz;
  req.band_hi_hz = band_hi_hz;
  req.lpf_order = lock_in.lpf_order;
  req.lpf_cutoff_hz = lock_in.lpf_cutoff_hz;
  req.lpf_kind = lock_in.lpf_kind;
  req.sample_rate_hz = sample_rate_hz;
  // Wider LPFs need the resonance further off (FrequencyPlanRequest::validate).
  req.resonance_guard_hz = std::max(req.resonance_guard_hz, lock_in.lpf_cutoff_hz);
  return mux::plan_frequencies(req).frequencies_hz;
}

SimulatedChip::SimulatedChip(const SimulatedChipSpec& spec, int first, int count)
    : spec_(spec), first_(first), count_(count) {
  spec_.validate_range(first, count);
  geometry_ = std::make_unique<scan::ChipGeometry>(spec_.geometry_params());
  bank_ = std::make_shared<tips::SimulatedTipBank>(spec_.bank_config(*geometry_, first, count),
                                                   spec_.make_surface());
  engine::EngineConfig ec;
  ec.lock_in = spec_.lock_in;
  ec.modulation_amplitude_V = spec_.modulation_V;
  if (spec_.modulation_nm > 0.0)
    ec.modulation_amplitude_nm = spec_.modulation_nm;
  else if (spec_.modulation_nm < 0.0 && spec_.actuator == ChipActuator::mems)
    ec.modulation_amplitude_nm = engine::kPaperModulation_nm;
  ec.threads = spec_.threads;
  engine_ = std::make_unique<engine::ArrayEngine>(bank_, ec);
  const std::vector<double> tones = spec_.tone_plan_hz(engine_->frequency_plan_request());
  if (tones.size() > 1) {
    // Dealt over the whole chip (every node deals the same), as ArrayEngine deals a plan.
    const std::vector<int> tone = mux::deal_tones(
        spec_.chip_topology(), tips::grid_neighbours(0, spec_.n_tips_total, spec_.grid_cols_resolved()),
        static_cast<int>(tones.size()));
    for (int k = 0; k < count; ++k) {
      // The depth at the tip is kept, as a local plan keeps it (ArrayEngine::apply_frequency_plan):
      // the volts kept instead had put 1.5 pm on a piezotube tip at a tone above its resonance.
      const double f = tones[static_cast<std::size_t>(tone[static_cast<std::size_t>(first + k)])];
      const double a_nm = engine_->requested_modulation_nm(k);
      const double g = std::abs(bank_->z_response_nm_per_V(k, f));
      const double v = g > 0.0 && a_nm > 0.0 ? std::min(a_nm / g, engine::kModulationHeadroom_V)
                                             : engine_->modulation_amplitude_V(k);
      engine_->set_modulation(k, f, v);
    }
  }
}

}  // namespace stmarray::dds
