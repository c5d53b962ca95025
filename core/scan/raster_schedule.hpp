#pragma once
// The raster's clock: which tile, line, direction and pixel every engine sample belongs to, and
// the nominal scanner command there. Common to all tips (they scan in lock-step).
//
// With S = round(fs * pixel_nm / speed) samples per pixel (>= 1; the effective speed is
// fs * pixel_nm / S) and P pixels, L lines, every segment lasts a whole number of pixels, so an
// engine run with decimation S (or S / B) started at start_sample has every block inside one
// segment:
//
//   tile m:   [ move + settle : M ] then L x [ line settle : G | trace : P S | retrace : P S ]
//   M = S * ceil((pi d_max / (2 v_move) + tile_settle) fs / S),  G = S * ceil(line_settle fs / S)
//
// d_max is the longest tile-to-tile move (or first move from a rest position, bounded by
// rest_extent_nm); a move follows a cosine profile, so its peak speed is pi d / (2 t) <= v_move
// (= ScanJobSpec::move_speed_nm_per_s()).
//
// Command in the tile frame (origin o_m, nm), q = sample within the segment, D = pixel_nm:
//   trace    x = (q + 1/2) D / S                 (pixel p = floor(q / S), centre (p + 1/2) D)
//   retrace  x = P D - (q + 1/2) D / S           (pixel p = P - 1 - floor(q / S), same centres)
//   y = (r + 1/2) D on line r; during a line settle the y step to line r is a linear ramp over
//   the first half of G, x rests at D / (2 S); after the last tile the command holds.

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "core/scan/scan_job.hpp"

namespace stmarray::scan {

enum class Direction : std::uint8_t { forward = 0, backward = 1 };  // DDS ScanDirection
enum class RasterPhase : std::uint8_t { before, tile_move, line_settle, trace, retrace, done };

struct RasterPoint {
  RasterPhase phase = RasterPhase::before;
  int tile = 0;
  int line = 0;
  int pixel = 0;                // spatial pixel index (0 = smallest x) in trace and retrace
  std::int64_t in_segment = 0;  // samples since the segment began
};

class RasterSchedule {
 public:
  // rest_extent_nm: the largest distance of any tip's rest command from its field centre before
  // the scan (bounds the first move).
  RasterSchedule(const ScanJobSpec& spec, double sample_rate_hz, std::int64_t start_sample,
                 double rest_extent_nm = 0.0);

  const ScanJobSpec& spec() const noexcept { return spec_; }
  double sample_rate_hz() const noexcept { return fs_; }
  std::int64_t start_sample() const noexcept { return start_; }
  std::int64_t samples_per_pixel() const noexcept { return spp_; }
  std::int64_t tile_move_samples() const noexcept { return move_total_; }
  std::int64_t move_ramp_samples() const noexcept { return move_ramp_; }
  std::int64_t line_settle_samples() const noexcept { return settle_; }
  std::int64_t line_samples() const noexcept { return line_; }  // G + 2 P S
  std::int64_t tile_samples() const noexcept { return tile_; }
  std::int64_t total_samples() const noexcept { return tile_ * spec_.n_tiles(); }
  std::int64_t end_sample() const noexcept { return start_ + total_samples(); }
  double effective_speed_nm_per_s() const noexcept { return fs_ * spec_.pixel_nm() / spp_; }
  int pixels() const noexcept { return spec_.pixels; }
  int lines() const noexcept { return spec_.lines_per_tile(); }
  int n_tiles() const noexcept { return spec_.n_tiles(); }

  RasterPoint at(std::int64_t sample) const noexcept;
  // First engine sample of a pixel (time order within its line and direction).
  std::int64_t pixel_first_sample(int tile, int line, Direction dir, int pixel) const noexcept;
  std::int64_t line_first_sample(int tile, int line, Direction dir) const noexcept {
    return pixel_first_sample(tile, line, dir, dir == Direction::forward ? 0 : pixels() - 1);
  }
  std::int64_t tile_first_sample(int tile) const noexcept { return start_ + tile * tile_; }

  // Nominal scanner command (no creep) for a tip that rested at rest_nm before the scan.
  Eigen::Vector2d command_nm(std::int64_t sample, const Eigen::Vector2d& rest_nm) const noexcept;
  // Where a tile's first trace begins, and where its last retrace ends (scanner frame).
  Eigen::Vector2d tile_start_nm(int tile) const noexcept;
  Eigen::Vector2d tile_end_nm(int tile) const noexcept;

 private:
  ScanJobSpec spec_;
  double fs_;
  std::int64_t start_;
  std::int64_t spp_, move_ramp_, move_total_, settle_, line_, tile_;
  double x_rest_nm_;  // D / (2 S): x of the first and last command of a line
};

}  // namespace stmarray::scan
