#pragma once
// Scans only some tiles of a scan job's grid (the re-run of tiles a lost node never delivered),
// one tile at a time, each as a 1 x 1 raster shifted to its place in the full grid:
//
//   for each tile m of the subset:
//     Delta_m   = o_m(full spec) - o_0(1 x 1 spec)                (scanner frame, nm)
//     cmd_k[n]  = raster_1x1(n, rest_k - Delta_m) + Delta_m       (RasterTrajectory, shifted)
//     records   : tile = m, positions = tip position + Delta_m + the 1 x 1 tile's pixel centres
//
// so every line lands where the full job would have put it (same pixels, same nominal start
// positions, same tile index); only the moves between tiles and the engine times differ from a
// full run. Lines are binned by scan::PixelBinner and delivered through on_line as they finish;
// non-target tips hold their lateral command. The spec must already be validated (against the
// field and the sample rate, as parse_node_job does). Runs on the calling thread.

#include <atomic>
#include <cstdint>
#include <functional>
#include <vector>

#include "core/engine/array_engine.hpp"
#include "core/scan/chip_geometry.hpp"
#include "core/scan/scan_job.hpp"
#include "core/scan/scan_records.hpp"

namespace stmarray::dds {

struct TileSubsetScanOptions {
  std::function<void(const scan::ScanLineRecord&)> on_line;
  std::function<void(double fraction, std::uint32_t lines_done)> on_progress;  // ~20x per tile
  const std::atomic<bool>* cancel = nullptr;
  engine::Observer* observer = nullptr;  // called at every block after the binner
  int blocks_per_pixel = 1;
  std::int32_t first_tip_id = 0;  // global id of engine tip 0 (the chip's tip numbering)
};

struct TileSubsetScanResult {
  std::uint32_t lines = 0;        // tip-lines delivered
  std::uint32_t items_total = 0;  // target tips x tiles x lines x 2
  std::uint32_t tips_failed = 0;  // target tips with at least one invalid line
  bool cancelled = false;
  double start_time_s = 0.0, end_time_s = 0.0;
};

// Throws std::invalid_argument for tiles outside the grid or tips outside the engine.
TileSubsetScanResult run_tile_subset(engine::ArrayEngine& engine,
                                     const scan::ChipGeometry& geometry,
                                     const scan::ScanJobSpec& spec, const std::vector<int>& tiles,
                                     const TileSubsetScanOptions& options);

}  // namespace stmarray::dds
