#pragma once
// Runs a scan job on an ArrayEngine: for each tile index, every target tip scans its tile at the
// same time (one RasterTrajectory for all tips, one engine run for the whole job).
//
//   job (ScanJobSpec) ──► validate ──► RasterSchedule ──► RasterTrajectory ──► engine.run
//                                                              PixelBinner ◄──── blocks (D = S/B)
//   on_status ◄── accepted, running, progress (~20x), done / failed / rejected    (JobStatus)
//   on_line   ◄── one ScanLineRecord per tip, tile line and direction, as it completes (ScanLine)
//   return    ──► ScanResult: per tip and tile forward/backward channels, nominal positions,
//                 ground truth (simulated banks: true pixel positions, heights at them)
//
// The engine runs from its present sample; the scan takes ScanResult::end_time_s -
// start_time_s of engine time. Tips keep whatever loop they are in (constant current or di/dz);
// a target tip that is not tracking gives NaN pixels and invalid lines, counted in tips_failed.
// Job state: done if at least one target tip delivered only valid lines, else failed; cancelled
// (options.cancel) is failed with reason "cancelled". Callbacks run on the calling thread.
// Invalid jobs are reported as rejected through on_status and thrown (std::invalid_argument).

#include <atomic>
#include <cstdint>
#include <functional>

#include "core/engine/array_engine.hpp"
#include "core/scan/chip_geometry.hpp"
#include "core/scan/scan_job.hpp"
#include "core/scan/scan_records.hpp"
#include "core/scan/scan_result.hpp"

namespace stmarray::scan {

struct ScanRunOptions {
  std::function<void(const ScanLineRecord&)> on_line;
  std::function<void(const ScanStatus&)> on_status;
  const std::atomic<bool>* cancel = nullptr;
  int blocks_per_pixel = 1;        // must divide the samples per pixel
  bool truth = true;               // ground truth when the bank is simulated (not for a cancelled job)
  bool truth_heights = true;       // ... including mean heights at the true pixel positions
  bool sampled_truth = false;      // the bank's own per-sample gap and height, averaged per pixel
  bool accept_hold = false;        // held tips (open loop, fixed gap) give valid pixels
  std::int32_t first_tip_id = -1;  // global id of engine tip 0; -1 = the simulated bank's, or 0
  engine::Observer* observer = nullptr;  // also called at every block, after the binner
};

class ScanRunner {
 public:
  // The engine's tip k is the chip's tip first_tip_id + k.
  ScanRunner(engine::ArrayEngine& engine, const ChipGeometry& geometry);
  ScanResult run(const ScanJobSpec& spec, const ScanRunOptions& options = {});

 private:
  engine::ArrayEngine& engine_;
  const ChipGeometry& geometry_;
};

}  // namespace stmarray::scan
