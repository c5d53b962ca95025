#pragma once
// The assembled result of a scan job: per target tip and tile, forward and backward images of
// every channel, the tile's nominal position, and (simulated banks) the ground truth.
//
// Images are io::Image (row-major float32): row r = scan line r (y grows with r), column c =
// pixel c along x, so they are the stitcher's tiles as they stand (stitch::Tile::height_nm =
// forward.topography_nm, pixel_nm, nominal_origin_nm, tip). Geometry of a tile, sample frame:
//
//   nominal centre of pixel (c, r) = nominal_origin_nm + (c, r) pixel_nm
//   nominal_origin_nm = tip_position (ChipGeometry) + tile origin (ScanJobSpec) + pixel_nm / 2
//
// Truth, per direction (pixels in spatial order like the images): the mean true position of
// every pixel over its samples (tips::SimulatedTipBank's lateral model applied to the command
// the tip received, creep included), and the mean surface height there (truth.height_nm), so an
// image can be compared with h at its true pixel positions. With sampled truth the bank's own
// per-sample gap and height are averaged too (sampled_gap_nm, sampled_height_nm).

#include <Eigen/Core>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "core/io/image.hpp"
#include "core/scan/chip_geometry.hpp"
#include "core/scan/scan_job.hpp"
#include "core/scan/scan_records.hpp"

namespace stmarray::scan {

using PositionImage = Eigen::Array<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

struct ScanChannels {
  io::Image topography_nm, current_A, didz_raw_A, didz_A_per_m, barrier_eV;
  std::vector<std::uint8_t> line_valid;  // per line: 0 if any pixel of it is NaN
};

struct ScanTruth {
  PositionImage x_nm, y_nm;  // mean true pixel positions
  io::Image height_nm;       // mean surface height over each pixel's true positions
  io::Image sampled_gap_nm, sampled_height_nm;  // empty unless sampled truth was recorded
};

struct ScanTile {
  int tip = 0;  // engine index
  std::int32_t tip_id = 0;
  int tile = 0;  // index within the tip's tiles (iy * tiles_x + ix)
  int tile_x = 0, tile_y = 0;
  int pixels = 0, lines = 0;
  double pixel_nm = 0.0;
  Eigen::Vector2d nominal_origin_nm{0.0, 0.0};
  double start_time_s = 0.0;  // engine time of the first forward pixel
  ScanChannels forward, backward;
  bool has_truth = false;
  Eigen::Vector2d true_origin_nm{0.0, 0.0};  // truth_forward x/y at pixel (0, 0)
  ScanTruth truth_forward, truth_backward;
  bool valid() const noexcept;  // every line of both directions valid
};

struct ScanResult {
  std::string job_id;
  ScanJobSpec spec;
  std::int64_t samples_per_pixel = 0;
  double effective_speed_nm_per_s = 0.0;
  double start_time_s = 0.0, end_time_s = 0.0;
  std::vector<int> tips;                    // target tips, in the order of `tiles` (tip-major)
  std::vector<ScanTile> tiles;              // tiles[i * n_tiles + m] for tips[i]
  std::vector<TipCalibration> calibration;  // ground truth per target tip (simulated banks)
  ScanStatus status;
  bool cancelled = false;
  // The tracking check (tracking_limit.hpp): the speed above which a tip is predicted to lose
  // tracking (infinity if nothing limits it or the check did not run) and, when the job runs
  // closer than kTrackingMarginalFraction to it, why (also in the final status reason).
  double tracking_limit_nm_per_s = std::numeric_limits<double>::infinity();
  std::string tracking_note;
  const ScanTile& tile(int tip, int m) const;  // throws std::out_of_range
};

}  // namespace stmarray::scan
