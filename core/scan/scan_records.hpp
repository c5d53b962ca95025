#pragma once
// What a running scan reports: one line record per tip, tile line and direction as the line
// completes, and job status records (accepted, running, progress, done / failed).
//
// These mirror the DDS topics field for field (core/dds/idl/stmarray.idl: ScanLine, JobStatus),
// so carrying a scan across processes is a copy per field:
//   ScanLineRecord -> ScanLineMsg   (job_id, tip_id, line, direction, tile, pixels, x/y_start_nm,
//                                    start_time_s, the five float channels)
//   ScanStatus     -> JobStatusMsg  (job_id, state, progress, reason, engine_time_s, items_done,
//                                    items_total, tips_failed; node_id and wall-clock times are
//                                    the node's to add)
// plus fields the wire does not need (tip engine index, tile grid position, validity).
//
// Channels are in spatial order (pixel 0 at the smallest scanner x) for both directions, each
// `pixels` long: topography_nm (from the controller output, -extension), current_A (notch-
// filtered, signed; the channel sum on a shared channel), didz_raw_A (lock-in amplitude),
// didz_A_per_m (calibrated), barrier_eV (NaN on shared channels). A pixel during which the tip
// was not tracking (withdrawn, crashed, saturated, ...) is NaN in every channel, and its line
// has valid = false: never silently wrong.

#include <cstdint>
#include <string>
#include <vector>

#include "core/scan/raster_schedule.hpp"

namespace stmarray::scan {

struct ScanLineRecord {
  std::string job_id;
  std::int32_t tip_id = 0;  // global tip id (engine index + the node's first tip id)
  std::int32_t tip = 0;     // engine index
  std::uint32_t tile = 0;   // index within this tip's tiles
  std::uint32_t line = 0;   // index within the tile
  Direction direction = Direction::forward;
  std::uint32_t pixels = 0;
  double x_start_nm = 0.0;  // nominal sample-frame centre of pixel 0
  double y_start_nm = 0.0;
  double start_time_s = 0.0;  // engine time of the line's first pixel (time order)
  bool valid = true;          // false: at least one pixel NaN (tip not tracking)
  std::vector<float> topography_nm, current_A, didz_raw_A, didz_A_per_m, barrier_eV;
};

enum class JobState : std::uint8_t { accepted, rejected, running, progress, done, failed };
const char* to_string(JobState state) noexcept;

struct ScanStatus {
  std::string job_id;
  JobState state = JobState::accepted;
  double progress = 0.0;  // [0, 1]
  std::string reason;     // why rejected / failed, or a note
  double engine_time_s = 0.0;
  std::uint32_t items_done = 0;  // tip-lines (one per tip, line and direction) delivered
  std::uint32_t items_total = 0;
  std::uint32_t tips_failed = 0;  // target tips with at least one invalid line
};

}  // namespace stmarray::scan
