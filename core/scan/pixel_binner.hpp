#pragma once
// Bins the engine's block means into image pixels, per tip, line and direction, and hands each
// finished tip-line to a sink. An engine Observer: run the engine with decimation
// D = S / B (S = samples per pixel of the schedule, B = blocks_per_pixel, B divides S) from the
// schedule's start sample, so every block lies inside one pixel.
//
//   pixel value = mean over its B blocks = mean over its S samples of
//     u (V)        -> topography_nm = engine.topography_nm(k, mean u)     (height = -extension)
//     i (A)        -> current_A
//     A (A)        -> didz_raw_A, didz_A_per_m = engine.didz_A_per_m(k, mean A)
//     |i| matched  -> barrier_eV = engine.barrier_eV(k, mean A, mean |i|)
//
// Validity: a block in which the tip's loop status is not `tracking` (or, with accept_hold, the
// tip is in `hold` mode) makes its pixel NaN in every channel and its line invalid.
//
// Truth (simulated banks only): the per-sample mean of the bank's true gap and surface height
// under the tip over each pixel (SimulatedTipBank::take_block_means, taken at every block, so
// the binner must be the bank's only truth reader during the run).
//
// Runs on the engine's calling thread; allocates only when a line is handed over.

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "core/engine/array_engine.hpp"
#include "core/scan/raster_schedule.hpp"
#include "core/scan/scan_records.hpp"

namespace stmarray::tips {
class SimulatedTipBank;
}

namespace stmarray::scan {

// Simulation truth averaged over a line's pixels (spatial order, like the record's channels).
struct LineTruth {
  std::vector<float> gap_nm, height_nm;
};

class LineSink {
 public:
  virtual ~LineSink() = default;
  // truth is null unless the binner records it.
  virtual void on_line(const ScanLineRecord& record, const LineTruth* truth) = 0;
};

struct PixelBinnerOptions {
  std::string job_id = "scan";
  int blocks_per_pixel = 1;
  bool accept_hold = false;  // a held tip (open loop, fixed gap) gives valid pixels
  bool truth = false;        // simulated banks only; ignored otherwise
  std::int32_t first_tip_id = 0;
};

class PixelBinner final : public engine::Observer {
 public:
  // target[k] != 0 for the tips that scan; tip_position_nm[k]: nominal field centre of tip k in
  // the sample frame (ChipGeometry::tip_position_nm), for the records' start positions.
  PixelBinner(const RasterSchedule& schedule, std::vector<std::uint8_t> target,
              std::vector<Eigen::Vector2d> tip_position_nm, const PixelBinnerOptions& options,
              LineSink& sink);

  std::int64_t decimation() const noexcept {
    return schedule_.samples_per_pixel() / options_.blocks_per_pixel;
  }
  // Restarts the bank's truth means (when recording truth), so the first block holds only its
  // own samples.
  void on_run_start(engine::ArrayEngine& engine) override;
  void on_block(const engine::ArrayEngine& engine, std::int64_t sample) override;

  std::uint32_t lines_delivered() const noexcept { return delivered_; }
  // Target tips with at least one invalid line so far.
  std::uint32_t tips_failed() const noexcept;

 private:
  void finish_pixel(const engine::ArrayEngine& engine, Eigen::Index k, int pixel);
  void emit_line(Eigen::Index k, const RasterPoint& p, Direction dir);

  RasterSchedule schedule_;
  std::vector<std::uint8_t> target_;
  std::vector<Eigen::Vector2d> tip_pos_;
  PixelBinnerOptions options_;
  LineSink& sink_;
  tips::SimulatedTipBank* sim_bank_ = nullptr;
  bool sim_checked_ = false;
  Eigen::ArrayXd blk_gap_, blk_h_;
  std::int64_t in_pixel_ = 0;  // blocks accumulated in the current pixel
  // Per tip: accumulators of the current pixel and the current line's pixels (5 channels).
  Eigen::ArrayXd acc_u_, acc_i_, acc_a_, acc_dc_, acc_gap_, acc_h_;
  Eigen::Array<std::uint8_t, Eigen::Dynamic, 1> pixel_ok_, line_ok_, tip_failed_;
  std::vector<std::vector<float>> line_;   // [k]: 5 * pixels, channel-major
  std::vector<std::vector<float>> truth_;  // [k]: 2 * pixels
  std::uint32_t delivered_ = 0;
};

}  // namespace stmarray::scan
