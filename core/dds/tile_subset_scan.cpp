#include "core/dds/tile_subset_scan.hpp"

#include <algorithm>
#include <stdexcept>
#include <string>

#include "core/scan/pixel_binner.hpp"
#include "core/scan/raster_schedule.hpp"
#include "core/scan/raster_trajectory.hpp"

namespace stmarray::dds {
namespace {

// The 1 x 1 raster moved by a constant offset for every tip (targets and resting tips alike:
// resting tips were given rest - offset, so they hold their command).
class ShiftedTrajectory final : public engine::LateralTrajectory {
 public:
  ShiftedTrajectory(scan::RasterTrajectory& inner, const Eigen::Vector2d& offset_nm)
      : inner_(inner), dx_(offset_nm.x()), dy_(offset_nm.y()) {}
  void positions(std::int64_t sample, Eigen::Index begin, Eigen::Index end, Eigen::ArrayXd& x_nm,
                 Eigen::ArrayXd& y_nm) noexcept override {
    inner_.positions(sample, begin, end, x_nm, y_nm);
    x_nm.segment(begin, end - begin) += dx_;
    y_nm.segment(begin, end - begin) += dy_;
  }

 private:
  scan::RasterTrajectory& inner_;
  double dx_, dy_;
};

class ChainObserver final : public engine::Observer {
 public:
  ChainObserver(engine::Observer& a, engine::Observer* b) : a_(a), b_(b) {}
  void on_block(const engine::ArrayEngine& e, std::int64_t sample) override {
    a_.on_block(e, sample);
    if (b_) b_->on_block(e, sample);
  }

 private:
  engine::Observer& a_;
  engine::Observer* b_;
};

// Renumbers the 1 x 1 tile as tile m and forwards the line.
class RenumberSink final : public scan::LineSink {
 public:
  RenumberSink(const TileSubsetScanOptions& options, std::vector<std::uint8_t>& failed)
      : options_(options), failed_(failed) {}
  int tile = 0;
  std::uint32_t delivered = 0;
  void on_line(const scan::ScanLineRecord& record, const scan::LineTruth*) override {
    scan::ScanLineRecord r = record;
    r.tile = static_cast<std::uint32_t>(tile);
    if (!r.valid) failed_[static_cast<std::size_t>(r.tip)] = 1;
    ++delivered;
    if (options_.on_line) options_.on_line(r);
  }

 private:
  const TileSubsetScanOptions& options_;
  std::vector<std::uint8_t>& failed_;
};

}  // namespace

TileSubsetScanResult run_tile_subset(engine::ArrayEngine& engine,
                                     const scan::ChipGeometry& geometry,
                                     const scan::ScanJobSpec& spec, const std::vector<int>& tiles,
                                     const TileSubsetScanOptions& options) {
  const Eigen::Index n = engine.n_tips();
  for (int m : tiles)
    if (m < 0 || m >= spec.n_tiles())
      throw std::invalid_argument("tile subset scan: tile " + std::to_string(m) +
                                  " is not in [0, " + std::to_string(spec.n_tiles()) + ")");
  std::vector<std::uint8_t> target(static_cast<std::size_t>(n), 0);
  std::vector<int> tips = spec.tips;
  if (tips.empty())
    for (Eigen::Index k = 0; k < n; ++k) tips.push_back(static_cast<int>(k));
  for (int k : tips) {
    if (k < 0 || k >= n)
      throw std::invalid_argument("tile subset scan: tip " + std::to_string(k) +
                                  " does not exist (the engine has " + std::to_string(n) + ")");
    target[static_cast<std::size_t>(k)] = 1;
  }
  if (options.first_tip_id < 0 || options.first_tip_id + n > geometry.n_tips())
    throw std::invalid_argument("tile subset scan: the engine's tips are not all on the chip");

  scan::ScanJobSpec one = spec;
  one.tiles_x = one.tiles_y = 1;
  one.tips = tips;
  std::vector<scan::CreepError> creep(static_cast<std::size_t>(n));
  std::vector<Eigen::Vector2d> tip_pos(static_cast<std::size_t>(n));
  for (Eigen::Index k = 0; k < n; ++k) {
    creep[k] = geometry.calibration(options.first_tip_id + k).creep;
    tip_pos[k] = geometry.tip_position_nm(options.first_tip_id + k);
  }

  TileSubsetScanResult result;
  result.start_time_s = engine.time_s();
  result.items_total = static_cast<std::uint32_t>(
      tips.size() * tiles.size() * static_cast<std::size_t>(spec.lines_per_tile()) * 2);
  std::vector<std::uint8_t> failed(static_cast<std::size_t>(n), 0);
  RenumberSink sink(options, failed);
  for (std::size_t i = 0; i < tiles.size() && !result.cancelled; ++i) {
    const int m = tiles[i];
    const Eigen::Vector2d offset = spec.tile_origin_nm(m) - one.tile_origin_nm(0);
    std::vector<Eigen::Vector2d> rest(static_cast<std::size_t>(n));
    double rest_extent = 0.0;
    for (Eigen::Index k = 0; k < n; ++k) {
      rest[k] = Eigen::Vector2d(engine.lateral_x_nm()[k], engine.lateral_y_nm()[k]) - offset;
      if (target[k]) rest_extent = std::max(rest_extent, rest[k].norm());
    }
    const scan::RasterSchedule schedule(one, engine.sample_rate_hz(), engine.sample(), rest_extent);
    scan::RasterTrajectory raster(schedule, rest, target, creep);
    ShiftedTrajectory shifted(raster, offset);
    std::vector<Eigen::Vector2d> shifted_pos = tip_pos;
    for (auto& p : shifted_pos) p += offset;
    scan::PixelBinnerOptions bo;
    bo.job_id = spec.job_id;
    bo.blocks_per_pixel = options.blocks_per_pixel;
    bo.first_tip_id = options.first_tip_id;
    sink.tile = m;
    scan::PixelBinner binner(schedule, target, shifted_pos, bo, sink);
    ChainObserver chain(binner, options.observer);
    engine::RunControl ctl;
    ctl.decimation = binner.decimation();
    ctl.observer = &chain;
    ctl.trajectory = &shifted;
    ctl.cancel = options.cancel;
    const double done_before = static_cast<double>(i);
    ctl.progress = [&](double f) {
      if (options.on_progress)
        options.on_progress((done_before + f) / static_cast<double>(tiles.size()), sink.delivered);
    };
    const engine::RunResult rr = engine.run(schedule.total_samples(), ctl);
    result.cancelled = rr.cancelled;
  }
  result.lines = sink.delivered;
  for (auto f : failed) result.tips_failed += f;
  result.end_time_s = engine.time_s();
  return result;
}

}  // namespace stmarray::dds
