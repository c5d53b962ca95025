#pragma once
// A scan job: what every target tip images, and where in its field.
//
//   pixel_nm  = tile_nm / pixels            (square pixels; a tile is pixels x lines of them)
//   tile height H = lines * pixel_nm        (lines = 0 means lines = pixels: a square tile)
//   step      = tile_nm (1 - overlap) along x,  H (1 - overlap) along y
//   span      = tile_nm + (tiles_x - 1) step_x,  H + (tiles_y - 1) step_y   (must fit the field)
//   tile (ix, iy), index m = iy * tiles_x + ix, has its lower-left corner at the scanner command
//     o_m = (-span_x / 2 + ix step_x, -span_y / 2 + iy step_y)      (centred on the tip, nm)
//   pixel (c, r) of a tile is centred at o_m + ((c + 1/2), (r + 1/2)) pixel_nm.
//
// Every tip takes every tile of the grid, all tips the same tile at the same time. Where
// neighbouring tips' spans reach further than the pitch, their tiles overlap by span - pitch
// (seamless_pitch_nm() gives the pitch for which that overlap equals the in-field overlap).
// Each line is scanned forward (trace, +x) then backward (retrace, -x) at speed_nm_per_s.
//
// Field names follow the DDS ScanParameters (core/dds/idl/stmarray.idl): tile_nm, pixels, lines,
// speed_nm_per_s, overlap; tiles_per_tip there is tiles_x * tiles_y, the grid shape and the
// settling times travel as JobCommand.values ("tiles_x", "line_settle_s", ...).

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

namespace stmarray::scan {

struct ScanJobSpec {
  std::string job_id = "scan";
  double tile_nm = 24.0;
  int pixels = 256;               // per line
  int lines = 0;                  // per tile; 0 = pixels
  double speed_nm_per_s = 100.0;  // trace and retrace [paper: 100 nm/s]
  double overlap = 0.1;           // fraction of a tile shared with its neighbours, [0, 1)
  int tiles_x = 1;                // tiles per tip along x and y
  int tiles_y = 1;
  // Settling [model]: a dwell before every line (the step to the next line happens in it) and
  // a move plus a dwell before every tile. The loops stay engaged during a move, so it runs at
  // move_speed_nm_per_s() = min(tile_move_speed, speed) along a cosine profile: faster than the
  // loop can follow, a step edge or adsorbate crashes the tip (and on a shared channel the
  // saturated preamp withdraws every tip on it). The di/dz loop at the paper's LPF follows
  // 0.3 nm wide step edges up to ~10-20 nm/s.
  double line_settle_s = 0.005;
  double tile_move_speed_nm_per_s = 20.0;
  double tile_settle_s = 0.05;
  std::vector<int> tips;  // target tips (engine indices); empty = all
  // Tracking check (tracking_limit.hpp): before anything moves, the runner predicts how far each
  // tip's loop will lag the steepest feature on its path at this speed and rejects a job that
  // would clip a current channel or trip the crash detector (at 20-25 nm/s a dangling bond on
  // Si(100)-2x1:H does). false: run anyway (e.g. to study the loss of tracking).
  bool check_tracking = true;
  // The steepest rise of ln(signal) per nm along the fast axis, at a fixed tip height, that the
  // scan must follow. 0 = sample the simulated bank's surface (no check on other banks).
  double feature_ln_slope_per_nm = 0.0;

  int lines_per_tile() const noexcept { return lines > 0 ? lines : pixels; }
  double pixel_nm() const noexcept { return tile_nm / pixels; }
  double tile_height_nm() const noexcept { return lines_per_tile() * pixel_nm(); }
  int n_tiles() const noexcept { return tiles_x * tiles_y; }
  double step_x_nm() const noexcept { return tile_nm * (1.0 - overlap); }
  double step_y_nm() const noexcept { return tile_height_nm() * (1.0 - overlap); }
  Eigen::Vector2d span_nm() const noexcept;
  // Lower-left corner of tile m in the scanner frame (see the header comment).
  Eigen::Vector2d tile_origin_nm(int m) const noexcept;
  int tile_ix(int m) const noexcept { return m % tiles_x; }
  int tile_iy(int m) const noexcept { return m / tiles_x; }
  double seamless_pitch_nm() const noexcept { return tiles_x * step_x_nm(); }
  double move_speed_nm_per_s() const noexcept {
    return tile_move_speed_nm_per_s < speed_nm_per_s ? tile_move_speed_nm_per_s : speed_nm_per_s;
  }

  // Throws std::invalid_argument naming the field, its value and the valid range.
  void validate() const;
  // Also checks the span against a field side (nm) and the pixel timing against the sample rate.
  void validate(double field_nm, double sample_rate_hz) const;
};

}  // namespace stmarray::scan
