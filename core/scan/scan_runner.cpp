#include "core/scan/scan_runner.hpp"

#include <cmath>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>

#include "core/scan/pixel_binner.hpp"
#include "core/scan/raster_schedule.hpp"
#include "core/scan/raster_trajectory.hpp"
#include "core/scan/scan_truth.hpp"
#include "core/scan/tracking_limit.hpp"
#include "tips/simulated_tip_bank.hpp"

namespace stmarray::scan {

const char* to_string(JobState s) noexcept {
  switch (s) {
    case JobState::accepted:
      return "accepted";
    case JobState::rejected:
      return "rejected";
    case JobState::running:
      return "running";
    case JobState::progress:
      return "progress";
    case JobState::done:
      return "done";
    case JobState::failed:
      return "failed";
  }
  return "unknown";
}

bool ScanTile::valid() const noexcept {
  for (auto v : forward.line_valid)
    if (!v) return false;
  for (auto v : backward.line_valid)
    if (!v) return false;
  return true;
}

const ScanTile& ScanResult::tile(int tip, int m) const {
  for (std::size_t i = 0; i < tips.size(); ++i) {
    if (tips[i] != tip) continue;
    if (m < 0 || m >= spec.n_tiles())
      throw std::out_of_range("scan result: tile " + std::to_string(m) + " out of range [0, " +
                              std::to_string(spec.n_tiles()) + ")");
    return tiles[i * spec.n_tiles() + m];
  }
  throw std::out_of_range("scan result: tip " + std::to_string(tip) + " was not scanned");
}

namespace {

// Writes finished lines into the result's images and forwards them.
class Collector final : public LineSink {
 public:
  Collector(ScanResult& result, std::vector<int> slot_of_tip, const ScanRunOptions& options)
      : result_(result), slot_(std::move(slot_of_tip)), options_(options) {}

  void on_line(const ScanLineRecord& rec, const LineTruth* truth) override {
    const int T = result_.spec.n_tiles();
    ScanTile& t = result_.tiles[static_cast<std::size_t>(slot_[rec.tip]) * T + rec.tile];
    ScanChannels& ch = rec.direction == Direction::forward ? t.forward : t.backward;
    const Eigen::Index r = rec.line, P = rec.pixels;
    auto put = [&](io::Image& img, const std::vector<float>& v) {
      img.row(r) = Eigen::Map<const Eigen::Array<float, 1, Eigen::Dynamic>>(v.data(), P);
    };
    put(ch.topography_nm, rec.topography_nm);
    put(ch.current_A, rec.current_A);
    put(ch.didz_raw_A, rec.didz_raw_A);
    put(ch.didz_A_per_m, rec.didz_A_per_m);
    put(ch.barrier_eV, rec.barrier_eV);
    ch.line_valid[rec.line] = rec.valid ? 1 : 0;
    if (truth) {
      ScanTruth& tr = rec.direction == Direction::forward ? t.truth_forward : t.truth_backward;
      put(tr.sampled_gap_nm, truth->gap_nm);
      put(tr.sampled_height_nm, truth->height_nm);
    }
    if (options_.on_line) options_.on_line(rec);
  }

 private:
  ScanResult& result_;
  std::vector<int> slot_;
  const ScanRunOptions& options_;
};

class ChainObserver final : public engine::Observer {
 public:
  ChainObserver(engine::Observer& a, engine::Observer* b) : a_(a), b_(b) {}
  void on_run_start(engine::ArrayEngine& e) override {
    a_.on_run_start(e);
    if (b_) b_->on_run_start(e);
  }
  void on_block(const engine::ArrayEngine& e, std::int64_t sample) override {
    a_.on_block(e, sample);
    if (b_) b_->on_block(e, sample);
  }

 private:
  engine::Observer& a_;
  engine::Observer* b_;
};

io::Image nan_image(int rows, int cols) {
  return io::Image::Constant(rows, cols, std::numeric_limits<float>::quiet_NaN());
}

void init_channels(ScanChannels& c, int L, int P) {
  c.topography_nm = c.current_A = c.didz_raw_A = c.didz_A_per_m = c.barrier_eV = nan_image(L, P);
  c.line_valid.assign(static_cast<std::size_t>(L), 0);
}

}  // namespace

ScanRunner::ScanRunner(engine::ArrayEngine& engine, const ChipGeometry& geometry)
    : engine_(engine), geometry_(geometry) {}

ScanResult ScanRunner::run(const ScanJobSpec& spec_in, const ScanRunOptions& options) {
  ScanStatus status;
  status.job_id = spec_in.job_id;
  auto emit = [&](JobState state, const std::string& reason = {}) {
    status.state = state;
    status.reason = reason;
    status.engine_time_s = engine_.time_s();
    if (options.on_status) options.on_status(status);
  };

  const Eigen::Index n = engine_.n_tips();
  const auto* sim_bank = dynamic_cast<const tips::SimulatedTipBank*>(&engine_.bank());
  const std::int32_t first_id =
      options.first_tip_id >= 0
          ? options.first_tip_id
          : (sim_bank ? static_cast<std::int32_t>(sim_bank->config().first_tip_id) : 0);
  ScanJobSpec spec = spec_in;
  try {
    spec.validate(geometry_.field_nm(), engine_.sample_rate_hz());
    if (first_id + n > geometry_.n_tips())
      throw std::invalid_argument("scan job: the engine's tips [" + std::to_string(first_id) +
                                  ", " + std::to_string(first_id + n) + ") are not all on the " +
                                  std::to_string(geometry_.n_tips()) + "-tip chip geometry");
    if (spec.tips.empty())
      for (Eigen::Index k = 0; k < n; ++k) spec.tips.push_back(static_cast<int>(k));
    for (int k : spec.tips)
      if (k >= n)
        throw std::invalid_argument("scan job: tip " + std::to_string(k) +
                                    " does not exist (the engine has " + std::to_string(n) +
                                    " tips)");
    if (options.blocks_per_pixel < 1)
      throw std::invalid_argument("scan job: blocks_per_pixel must be >= 1");
  } catch (const std::invalid_argument& e) {
    emit(JobState::rejected, e.what());
    throw;
  }

  // Rest positions and the schedule.
  std::vector<Eigen::Vector2d> rest(n);
  double rest_extent = 0.0;
  for (Eigen::Index k = 0; k < n; ++k) {
    rest[k] = {engine_.lateral_x_nm()[k], engine_.lateral_y_nm()[k]};
    rest_extent = std::max(rest_extent, rest[k].norm());
  }
  const std::int64_t start = engine_.sample();
  RasterSchedule schedule(spec, engine_.sample_rate_hz(), start, rest_extent);
  const int bpp = options.blocks_per_pixel;
  if (schedule.samples_per_pixel() % bpp != 0) {
    const std::string why = "scan job: blocks_per_pixel " + std::to_string(bpp) +
                            " does not divide the " + std::to_string(schedule.samples_per_pixel()) +
                            " samples per pixel";
    emit(JobState::rejected, why);
    throw std::invalid_argument(why);
  }

  // Tracking check: refuse a speed at which a tip's loop would lag the steepest feature on its
  // path far enough to be withdrawn (tracking_limit.hpp).
  TrackingAssessment tracking;
  if (spec.check_tracking) {
    tracking = assess_tracking(spec, schedule, engine_, geometry_, first_id);
    if (tracking.exceeded()) {
      const std::string why = "scan job: " + tracking.describe() +
                              " (or set check_tracking = false to run it anyway)";
      emit(JobState::rejected, why);
      throw std::invalid_argument(why);
    }
  }

  std::vector<std::uint8_t> target(n, 0);
  std::vector<int> slot(n, -1);
  for (std::size_t i = 0; i < spec.tips.size(); ++i) {
    target[spec.tips[i]] = 1;
    slot[spec.tips[i]] = static_cast<int>(i);
  }
  std::vector<CreepError> creep(n);
  std::vector<Eigen::Vector2d> tip_pos(n);
  for (Eigen::Index k = 0; k < n; ++k) {
    creep[k] = geometry_.calibration(first_id + k).creep;
    tip_pos[k] = geometry_.tip_position_nm(first_id + k);
  }
  RasterTrajectory trajectory(schedule, rest, target, creep);

  // Result skeleton.
  ScanResult result;
  result.job_id = spec.job_id;
  result.spec = spec;
  result.samples_per_pixel = schedule.samples_per_pixel();
  result.effective_speed_nm_per_s = schedule.effective_speed_nm_per_s();
  result.start_time_s = engine_.time_s();
  result.tips = spec.tips;
  result.tracking_limit_nm_per_s = tracking.max_speed_nm_per_s;
  if (spec.check_tracking && tracking.marginal())
    result.tracking_note = "marginal: " + tracking.describe();
  const int T = spec.n_tiles(), L = spec.lines_per_tile(), P = spec.pixels;
  result.tiles.resize(spec.tips.size() * static_cast<std::size_t>(T));
  for (std::size_t i = 0; i < spec.tips.size(); ++i) {
    const int k = spec.tips[i];
    result.calibration.push_back(geometry_.calibration(first_id + k));
    if (sim_bank) {
      const auto& le = sim_bank->config().lateral_error;
      result.calibration.back().lateral = le.empty() ? tips::LateralError{} : le[k];
    }
    for (int m = 0; m < T; ++m) {
      ScanTile& t = result.tiles[i * T + m];
      t.tip = k;
      t.tip_id = first_id + k;
      t.tile = m;
      t.tile_x = spec.tile_ix(m);
      t.tile_y = spec.tile_iy(m);
      t.pixels = P;
      t.lines = L;
      t.pixel_nm = spec.pixel_nm();
      t.nominal_origin_nm =
          tip_pos[k] + spec.tile_origin_nm(m) + Eigen::Vector2d::Constant(0.5 * spec.pixel_nm());
      t.start_time_s = static_cast<double>(schedule.line_first_sample(m, 0, Direction::forward)) /
                       engine_.sample_rate_hz();
      init_channels(t.forward, L, P);
      init_channels(t.backward, L, P);
      if (options.sampled_truth && sim_bank) {
        for (ScanTruth* tr : {&t.truth_forward, &t.truth_backward})
          tr->sampled_gap_nm = tr->sampled_height_nm = nan_image(L, P);
      }
    }
  }

  PixelBinnerOptions bo;
  bo.job_id = spec.job_id;
  bo.blocks_per_pixel = bpp;
  bo.accept_hold = options.accept_hold;
  bo.truth = options.sampled_truth && sim_bank != nullptr;
  bo.first_tip_id = first_id;
  Collector collector(result, slot, options);
  PixelBinner binner(schedule, target, tip_pos, bo, collector);
  ChainObserver chain(binner, options.observer);

  status.items_total = static_cast<std::uint32_t>(spec.tips.size() * T * L * 2);
  emit(JobState::accepted);
  emit(JobState::running);

  engine::RunControl ctl;
  ctl.decimation = binner.decimation();
  ctl.observer = &chain;
  ctl.trajectory = &trajectory;
  ctl.cancel = options.cancel;
  ctl.progress = [&](double f) {
    status.progress = f;
    status.items_done = binner.lines_delivered();
    status.tips_failed = binner.tips_failed();
    emit(JobState::progress);
  };
  const engine::RunResult rr = engine_.run(schedule.total_samples(), ctl);
  result.end_time_s = engine_.time_s();
  result.cancelled = rr.cancelled;

  // A cancelled job stops now: its truth (tens of seconds for a large Si(100) job) would be
  // computed for pixels never scanned.
  if (options.truth && sim_bank && !rr.cancelled) {
    const ScanTruthModel model(*sim_bank, engine_.sample());
    for (std::size_t i = 0; i < spec.tips.size(); ++i)
      for (int m = 0; m < T; ++m)
        model.fill(trajectory, spec.tips[i], m, options.truth_heights, result.tiles[i * T + m]);
  }

  status.items_done = binner.lines_delivered();
  status.tips_failed = binner.tips_failed();
  status.progress = rr.cancelled ? static_cast<double>(rr.samples) /
                                       std::max<std::int64_t>(1, schedule.total_samples())
                                 : 1.0;
  if (rr.cancelled) {
    emit(JobState::failed, "cancelled");
  } else if (status.tips_failed >= spec.tips.size()) {
    emit(JobState::failed, "no target tip delivered a fully valid scan (" +
                               std::to_string(status.tips_failed) + " of " +
                               std::to_string(spec.tips.size()) + " tips not tracking)" +
                               (result.tracking_note.empty() ? "" : "; " + result.tracking_note));
  } else {
    std::string reason =
        status.tips_failed ? std::to_string(status.tips_failed) + " tips not tracking" : "";
    if (!result.tracking_note.empty()) reason += (reason.empty() ? "" : "; ") + result.tracking_note;
    emit(JobState::done, reason);
  }
  result.status = status;
  return result;
}

}  // namespace stmarray::scan
