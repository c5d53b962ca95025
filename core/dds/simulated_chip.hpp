#pragma once
// A simulated chip of tips [first, first + count) of one array: its geometry, tip bank and engine,
// built the same way whoever builds it (a node process, an in-process node, an in-process
// reference run), so the same SimulatedChipSpec and tip range always give the same tips.
//
//   SimulatedChipSpec (whole array: n_tips_total, seed, grid, surface, actuator, channels, ...)
//        │ bank_config(first, count) ──► tips::SimulatedTipBankConfig (first_tip_id = first;
//        │                               origins and lateral errors from scan::ChipGeometry)
//        ▼
//   SimulatedChip: ChipGeometry (whole array) + SimulatedTipBank + ArrayEngine (+ tone plan)
//
// Determinism: tip k's random streams depend on (seed, first + k) only and a channel's preamp
// noise on its first tip's global id, so a chip hosting part of an array steps bit-identically to
// those tips of a whole-array chip as long as crosstalk is off (it is: the spec has none) and the
// engines run the same samples. Shared channels must not straddle chips: first and count must be
// multiples of tips_per_channel (except for a last, shorter channel at the end of the array).
// Tones: dedicated channels use lock_in.frequency_hz for every tip; shared channels take the
// tones of one frequency plan (multiplexer/frequency_planner.hpp) over [band_lo_hz, band_hi_hz],
// clear of the actuator's resonance, dealt over the whole chip's grid (mux::deal_tones: grid
// neighbours on different channels get different tones), the same on every chip. A channel of
// more than 8 tips gets the default gain scaled down (tips::default_preamp_gain_V_per_A).
//
// Units: nm, Hz, V, A as named. Not a hot path; validate() throws std::invalid_argument naming
// the field, its value and the valid range.

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "core/engine/array_engine.hpp"
#include "core/scan/chip_geometry.hpp"
#include "tips/simulated_tip_bank.hpp"

namespace stmarray::dds {

enum class SurfaceKind : std::uint8_t { corrugated, si100 };
enum class ChipActuator : std::uint8_t { piezotube, mems };
enum class ChipChannels : std::uint8_t { dedicated, shared };

const char* to_string(SurfaceKind kind) noexcept;
const char* to_string(ChipActuator kind) noexcept;
const char* to_string(ChipChannels kind) noexcept;
// Parse "corrugated" | "si100", "piezotube" | "mems", "dedicated" | "shared"; throw
// std::invalid_argument listing the valid names.
SurfaceKind parse_surface_kind(const std::string& name);
ChipActuator parse_actuator(const std::string& name);
ChipChannels parse_channels(const std::string& name);

struct SimulatedChipSpec {
  // The array.
  int n_tips_total = 4;
  std::uint64_t seed = 1;
  int grid_cols = 0;                // 0 = ceil(sqrt(n_tips_total)); rows = ceil(n / cols)
  double pitch_nm = 0.0;            // tip spacing on the chip; 0 = every tip over the same spot
  double field_nm = 100.0;          // side of the square field each scanner reaches
  bool calibration_errors = false;  // draw per-tip lateral errors (CalibrationErrorSpread)
  // The sample.
  SurfaceKind surface = SurfaceKind::corrugated;
  std::uint64_t surface_seed = 1;  // si100 only
  // The hardware.
  ChipActuator actuator = ChipActuator::piezotube;
  ChipChannels channels = ChipChannels::dedicated;
  int tips_per_channel = 1;  // shared only
  double sample_rate_hz = 1e5;
  double initial_gap_nm = 600.0;  // gap at full retraction before approach
  double bias_V = -2.5;
  bool noise = true;
  bool quantization = true;
  bool dac_dither = true;  // TPDF dither on the z DAC (tips::SimulatedTipBankConfig::dac_dither)
  // Lock-in and loops.
  mux::LockInParams lock_in;
  double modulation_V = 0.8e-3;
  // The modulation at the tip (nm) instead, when > 0; < 0 (the default) takes the actuator's
  // default: modulation_V on a piezotube, engine::kPaperModulation_nm on a MEMS actuator (whose
  // nm per V is ~35x smaller: 0.8 mV would move it 1.4 pm); 0 uses modulation_V on both.
  double modulation_nm = -1.0;
  double band_lo_hz = 2000.0;  // tone band on shared channels
  double band_hi_hz = 9000.0;
  int threads = 1;  // engine threads per chip

  int grid_cols_resolved() const noexcept;
  int grid_rows_resolved() const noexcept;
  void validate() const;
  // Throws if [first, first + count) is not a valid chip of this array (see the header).
  void validate_range(int first, int count) const;
  scan::ChipGeometryParams geometry_params() const;
  tips::SimulatedTipBankConfig bank_config(const scan::ChipGeometry& geometry, int first,
                                           int count) const;
  std::shared_ptr<const sim::Surface> make_surface() const;
  // The plan's tones (see the header); shared channels plan once per call. `engine` is a node
  // engine's own request (ArrayEngine::frequency_plan_request: resonance and its 2f guard,
  // modulation depth, crosstalk level); the chip sets the tone count for the whole chip, the band
  // and the LPF.
  std::vector<double> tone_plan_hz(mux::FrequencyPlanRequest engine) const;
  mux::ChannelTopology chip_topology() const;  // every tip of the chip
};

class SimulatedChip {
 public:
  SimulatedChip(const SimulatedChipSpec& spec, int first, int count);

  const SimulatedChipSpec& spec() const noexcept { return spec_; }
  int first_tip() const noexcept { return first_; }
  int n_tips() const noexcept { return count_; }
  const scan::ChipGeometry& geometry() const noexcept { return *geometry_; }
  tips::SimulatedTipBank& bank() noexcept { return *bank_; }
  const tips::SimulatedTipBank& bank() const noexcept { return *bank_; }
  engine::ArrayEngine& engine() noexcept { return *engine_; }
  const engine::ArrayEngine& engine() const noexcept { return *engine_; }
  std::shared_ptr<tips::SimulatedTipBank> bank_ptr() const noexcept { return bank_; }

 private:
  SimulatedChipSpec spec_;
  int first_, count_;
  std::unique_ptr<scan::ChipGeometry> geometry_;
  std::shared_ptr<tips::SimulatedTipBank> bank_;
  std::unique_ptr<engine::ArrayEngine> engine_;
};

}  // namespace stmarray::dds
