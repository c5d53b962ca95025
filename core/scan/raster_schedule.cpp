#include "core/scan/raster_schedule.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>
#include <string>

#include "sim/units.hpp"

namespace stmarray::scan {

namespace {
// ~3 years at 100 kHz: sample counts stay exact in doubles and far from int64's end.
constexpr double kMaxJobSamples = 1e13;
std::string num(double x) {
  std::ostringstream o;
  o << x;
  return o.str();
}
std::int64_t ceil_to(double samples, std::int64_t unit) {
  const auto n = static_cast<std::int64_t>(std::ceil(samples / static_cast<double>(unit) - 1e-9));
  return std::max<std::int64_t>(0, n) * unit;
}
}  // namespace

RasterSchedule::RasterSchedule(const ScanJobSpec& spec, double fs, std::int64_t start,
                               double rest_extent_nm)
    : spec_(spec), fs_(fs), start_(start) {
  spec_.validate();
  if (!(fs > 0.0) || !std::isfinite(fs))
    throw std::invalid_argument("raster schedule: sample_rate_hz must be > 0");
  if (!(rest_extent_nm >= 0.0) || !std::isfinite(rest_extent_nm))
    throw std::invalid_argument("raster schedule: rest_extent_nm must be finite and >= 0");
  const double spp = fs * spec_.pixel_nm() / spec_.speed_nm_per_s;
  if (spp < 0.5)
    throw std::invalid_argument("raster schedule: a pixel lasts " + std::to_string(spp) +
                                " samples; scan slower or use larger pixels");
  // The whole job's samples, counted before any integer holds them: a speed near zero made
  // llround overflow and the scan ran at one sample a pixel, ~1e5 nm/s.
  const double job_samples = spp * 2.0 * static_cast<double>(spec_.pixels) *
                             static_cast<double>(spec_.lines_per_tile()) *
                             static_cast<double>(spec_.n_tiles());
  if (!(job_samples <= kMaxJobSamples))
    throw std::invalid_argument("raster schedule: at " + num(spec_.speed_nm_per_s) +
                                " nm/s the scan lines alone would take ~" + num(job_samples / fs) +
                                " s simulated (" + num(job_samples) + " samples, more than " +
                                num(kMaxJobSamples) + "); scan faster");
  spp_ = std::max<std::int64_t>(1, std::llround(spp));
  x_rest_nm_ = 0.5 * spec_.pixel_nm() / static_cast<double>(spp_);
  const std::int64_t P = spec_.pixels;
  settle_ = ceil_to(spec_.line_settle_s * fs, spp_);
  line_ = settle_ + 2 * P * spp_;

  // Longest move: between consecutive tiles, or from a rest position to tile 0.
  double d_max = (tile_start_nm(0)).norm() + rest_extent_nm;
  for (int m = 1; m < spec_.n_tiles(); ++m)
    d_max = std::max(d_max, (tile_start_nm(m) - tile_end_nm(m - 1)).norm());
  const double ramp_s = kPi * d_max / (2.0 * spec_.move_speed_nm_per_s());
  move_ramp_ = static_cast<std::int64_t>(std::ceil(ramp_s * fs));
  move_total_ = ceil_to(static_cast<double>(move_ramp_) + spec_.tile_settle_s * fs, spp_);
  tile_ = move_total_ + spec_.lines_per_tile() * line_;
}

Eigen::Vector2d RasterSchedule::tile_start_nm(int m) const noexcept {
  return spec_.tile_origin_nm(m) + Eigen::Vector2d(x_rest_nm_, 0.5 * spec_.pixel_nm());
}

Eigen::Vector2d RasterSchedule::tile_end_nm(int m) const noexcept {
  return spec_.tile_origin_nm(m) +
         Eigen::Vector2d(x_rest_nm_, (spec_.lines_per_tile() - 0.5) * spec_.pixel_nm());
}

RasterPoint RasterSchedule::at(std::int64_t sample) const noexcept {
  RasterPoint p;
  const std::int64_t j = sample - start_;
  if (j < 0) return p;
  if (j >= total_samples()) {
    p.phase = RasterPhase::done;
    p.tile = n_tiles() - 1;
    p.line = lines() - 1;
    p.in_segment = j - total_samples();
    return p;
  }
  p.tile = static_cast<int>(j / tile_);
  std::int64_t r = j % tile_;
  if (r < move_total_) {
    p.phase = RasterPhase::tile_move;
    p.in_segment = r;
    return p;
  }
  r -= move_total_;
  p.line = static_cast<int>(r / line_);
  std::int64_t q = r % line_;
  if (q < settle_) {
    p.phase = RasterPhase::line_settle;
    p.in_segment = q;
    return p;
  }
  q -= settle_;
  const std::int64_t PS = static_cast<std::int64_t>(spec_.pixels) * spp_;
  if (q < PS) {
    p.phase = RasterPhase::trace;
    p.in_segment = q;
    p.pixel = static_cast<int>(q / spp_);
  } else {
    q -= PS;
    p.phase = RasterPhase::retrace;
    p.in_segment = q;
    p.pixel = spec_.pixels - 1 - static_cast<int>(q / spp_);
  }
  return p;
}

std::int64_t RasterSchedule::pixel_first_sample(int tile, int line, Direction dir,
                                                int pixel) const noexcept {
  const std::int64_t base = start_ + tile * tile_ + move_total_ + line * line_ + settle_;
  if (dir == Direction::forward) return base + pixel * spp_;
  return base + static_cast<std::int64_t>(spec_.pixels) * spp_ +
         static_cast<std::int64_t>(spec_.pixels - 1 - pixel) * spp_;
}

Eigen::Vector2d RasterSchedule::command_nm(std::int64_t sample,
                                           const Eigen::Vector2d& rest_nm) const noexcept {
  const RasterPoint p = at(sample);
  const double D = spec_.pixel_nm();
  switch (p.phase) {
    case RasterPhase::before:
      return rest_nm;
    case RasterPhase::done:
      return tile_end_nm(n_tiles() - 1);
    case RasterPhase::tile_move: {
      const Eigen::Vector2d from = p.tile == 0 ? rest_nm : tile_end_nm(p.tile - 1);
      const Eigen::Vector2d to = tile_start_nm(p.tile);
      if (p.in_segment >= move_ramp_) return to;
      const double u = (static_cast<double>(p.in_segment) + 0.5) / static_cast<double>(move_ramp_);
      const double s = 0.5 * (1.0 - std::cos(kPi * u));
      return from + s * (to - from);
    }
    case RasterPhase::line_settle: {
      const Eigen::Vector2d o = spec_.tile_origin_nm(p.tile);
      const double y_to = (p.line + 0.5) * D;
      double y = y_to;
      if (p.line > 0) {
        const double half = 0.5 * static_cast<double>(settle_);
        const double u = std::min(1.0, (static_cast<double>(p.in_segment) + 0.5) / half);
        y = y_to - D * (1.0 - u);
      }
      return {o.x() + x_rest_nm_, o.y() + y};
    }
    case RasterPhase::trace:
    case RasterPhase::retrace: {
      const Eigen::Vector2d o = spec_.tile_origin_nm(p.tile);
      const double along =
          (static_cast<double>(p.in_segment) + 0.5) * D / static_cast<double>(spp_);
      const double x = p.phase == RasterPhase::trace ? along : spec_.pixels * D - along;
      return {o.x() + x, o.y() + (p.line + 0.5) * D};
    }
  }
  return rest_nm;
}

}  // namespace stmarray::scan
