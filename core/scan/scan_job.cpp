#include "core/scan/scan_job.hpp"

#include <cmath>
#include <concepts>
#include <cstdio>
#include <stdexcept>
#include <string>

namespace stmarray::scan {

namespace {
std::string num(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}
// Counts and indices in full: "%.6g" would print pixels = 2147483647 as 2.14748e+09.
template <std::integral T>
std::string num(T v) {
  return std::to_string(v);
}
void require(bool ok, const std::string& what) {
  if (!ok) throw std::invalid_argument("scan job: " + what);
}
}  // namespace

Eigen::Vector2d ScanJobSpec::span_nm() const noexcept {
  return {tile_nm + (tiles_x - 1) * step_x_nm(), tile_height_nm() + (tiles_y - 1) * step_y_nm()};
}

Eigen::Vector2d ScanJobSpec::tile_origin_nm(int m) const noexcept {
  const Eigen::Vector2d span = span_nm();
  return {-0.5 * span.x() + tile_ix(m) * step_x_nm(), -0.5 * span.y() + tile_iy(m) * step_y_nm()};
}

void ScanJobSpec::validate() const {
  require(!job_id.empty(), "job_id must not be empty");
  require(std::isfinite(tile_nm) && tile_nm > 0.0 && tile_nm <= 1e5,
          "tile_nm must be in (0, 1e5] nm, got " + num(tile_nm));
  require(pixels >= 2 && pixels <= 16384, "pixels must be in [2, 16384], got " + num(pixels));
  require(lines >= 0 && lines <= 16384,
          "lines must be in [0, 16384] (0 = as many lines as pixels), got " + num(lines));
  require(std::isfinite(speed_nm_per_s) && speed_nm_per_s > 0.0 && speed_nm_per_s <= 1e5,
          "speed_nm_per_s must be in (0, 1e5] nm/s, got " + num(speed_nm_per_s));
  require(std::isfinite(overlap) && overlap >= 0.0 && overlap < 1.0,
          "overlap must be a fraction in [0, 1), got " + num(overlap));
  require(tiles_x >= 1 && tiles_y >= 1 && tiles_x * static_cast<long long>(tiles_y) <= 65536,
          "tiles_x and tiles_y must be >= 1 (at most 65536 tiles per tip), got " + num(tiles_x) +
              " x " + num(tiles_y));
  require(std::isfinite(line_settle_s) && line_settle_s >= 0.0 && line_settle_s <= 60.0,
          "line_settle_s must be in [0, 60] s, got " + num(line_settle_s));
  require(std::isfinite(tile_move_speed_nm_per_s) && tile_move_speed_nm_per_s > 0.0,
          "tile_move_speed_nm_per_s must be > 0, got " + num(tile_move_speed_nm_per_s));
  require(std::isfinite(tile_settle_s) && tile_settle_s >= 0.0 && tile_settle_s <= 600.0,
          "tile_settle_s must be in [0, 600] s, got " + num(tile_settle_s));
  require(std::isfinite(feature_ln_slope_per_nm) && feature_ln_slope_per_nm >= 0.0,
          "feature_ln_slope_per_nm must be >= 0 per nm (0 = from the simulated surface), got " +
              num(feature_ln_slope_per_nm));
  for (std::size_t i = 0; i < tips.size(); ++i) {
    require(tips[i] >= 0, "tips must be engine tip indices >= 0, got " + num(tips[i]));
    for (std::size_t j = 0; j < i; ++j)
      require(tips[i] != tips[j], "tip " + num(tips[i]) + " is listed twice in tips");
  }
}

void ScanJobSpec::validate(double field_nm, double sample_rate_hz) const {
  validate();
  const Eigen::Vector2d span = span_nm();
  require(span.x() <= field_nm * (1 + 1e-12) && span.y() <= field_nm * (1 + 1e-12),
          "the tiles span " + num(span.x()) + " x " + num(span.y()) +
              " nm but each tip reaches a field of " + num(field_nm) +
              " nm: use fewer or smaller tiles, more overlap, or a larger field");
  const double spp = sample_rate_hz * pixel_nm() / speed_nm_per_s;
  require(spp >= 0.5, "a pixel of " + num(pixel_nm()) + " nm at " + num(speed_nm_per_s) +
                          " nm/s lasts " + num(spp) + " samples at " + num(sample_rate_hz) +
                          " Hz; it must last at least one: scan slower or use larger pixels");
}

}  // namespace stmarray::scan
