#include "core/scan/pixel_binner.hpp"

#include <limits>
#include <stdexcept>
#include <string>

#include "tips/simulated_tip_bank.hpp"

namespace stmarray::scan {

namespace {
constexpr int kChannels = 5;
constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();
}  // namespace

PixelBinner::PixelBinner(const RasterSchedule& schedule, std::vector<std::uint8_t> target,
                         std::vector<Eigen::Vector2d> tip_position_nm,
                         const PixelBinnerOptions& options, LineSink& sink)
    : schedule_(schedule),
      target_(std::move(target)),
      tip_pos_(std::move(tip_position_nm)),
      options_(options),
      sink_(sink) {
  const std::size_t n = target_.size();
  if (n == 0 || tip_pos_.size() != n)
    throw std::invalid_argument("pixel binner: target and tip_position_nm need one entry per tip");
  const std::int64_t S = schedule_.samples_per_pixel();
  if (options_.blocks_per_pixel < 1 || S % options_.blocks_per_pixel != 0)
    throw std::invalid_argument("pixel binner: blocks_per_pixel must divide the " +
                                std::to_string(S) + " samples per pixel, got " +
                                std::to_string(options_.blocks_per_pixel));
  const Eigen::Index N = static_cast<Eigen::Index>(n);
  acc_u_ = acc_i_ = acc_a_ = acc_dc_ = acc_gap_ = acc_h_ = blk_gap_ = blk_h_ =
      Eigen::ArrayXd::Zero(N);
  pixel_ok_ = line_ok_ = Eigen::Array<std::uint8_t, Eigen::Dynamic, 1>::Ones(N);
  tip_failed_ = Eigen::Array<std::uint8_t, Eigen::Dynamic, 1>::Zero(N);
  line_.resize(n);
  truth_.resize(n);
  for (std::size_t k = 0; k < n; ++k) {
    if (!target_[k]) continue;
    line_[k].assign(static_cast<std::size_t>(kChannels) * schedule_.pixels(), kNaN);
    if (options_.truth) truth_[k].assign(2 * static_cast<std::size_t>(schedule_.pixels()), kNaN);
  }
}

std::uint32_t PixelBinner::tips_failed() const noexcept {
  std::uint32_t n = 0;
  for (Eigen::Index k = 0; k < tip_failed_.size(); ++k) n += tip_failed_[k] ? 1u : 0u;
  return n;
}

void PixelBinner::on_run_start(engine::ArrayEngine& engine) {
  if (!options_.truth) return;
  sim_bank_ = dynamic_cast<tips::SimulatedTipBank*>(&engine.bank());
  sim_checked_ = true;
  if (!sim_bank_) {
    options_.truth = false;  // hardware: no truth to record
    return;
  }
  sim_bank_->take_block_means(blk_gap_, blk_h_);
}

void PixelBinner::on_block(const engine::ArrayEngine& engine, std::int64_t sample) {
  if (options_.truth && !sim_checked_) {
    // Taking the bank's block means restarts them, hence the const_cast (as TraceRecorder does).
    sim_bank_ =
        dynamic_cast<tips::SimulatedTipBank*>(&const_cast<engine::ArrayEngine&>(engine).bank());
    sim_checked_ = true;
    if (!sim_bank_) options_.truth = false;  // hardware: no truth to record
  }
  if (options_.truth) sim_bank_->take_block_means(blk_gap_, blk_h_);
  const RasterPoint p = schedule_.at(sample - 1);
  if (p.phase != RasterPhase::trace && p.phase != RasterPhase::retrace) return;
  const Eigen::Index n = static_cast<Eigen::Index>(target_.size());
  const Eigen::ArrayXd& u = engine.block_u_V();
  const Eigen::ArrayXd& i = engine.block_current_A();
  const Eigen::ArrayXd& a = engine.block_didz_raw_A();
  const Eigen::ArrayXd& dc = engine.block_matched_current_A();
  const loop::ZLoopBank& loops = engine.loops();
  for (Eigen::Index k = 0; k < n; ++k) {
    if (!target_[k]) continue;
    acc_u_[k] += u[k];
    acc_i_[k] += i[k];
    acc_a_[k] += a[k];
    acc_dc_[k] += dc[k];
    const bool ok = loops.status(k) == loop::TipStatus::tracking ||
                    (options_.accept_hold && loops.mode(k) == loop::ZMode::hold);
    if (!ok) pixel_ok_[k] = 0;
  }
  if (options_.truth) {
    acc_gap_ += blk_gap_;
    acc_h_ += blk_h_;
  }
  if (++in_pixel_ < options_.blocks_per_pixel) return;
  in_pixel_ = 0;
  for (Eigen::Index k = 0; k < n; ++k) {
    if (target_[k]) finish_pixel(engine, k, p.pixel);
  }
  acc_u_.setZero();
  acc_i_.setZero();
  acc_a_.setZero();
  acc_dc_.setZero();
  acc_gap_.setZero();
  acc_h_.setZero();
  pixel_ok_.setOnes();
  const bool line_done =
      p.phase == RasterPhase::trace ? p.pixel == schedule_.pixels() - 1 : p.pixel == 0;
  if (!line_done) return;
  const Direction dir = p.phase == RasterPhase::trace ? Direction::forward : Direction::backward;
  for (Eigen::Index k = 0; k < n; ++k) {
    if (target_[k]) emit_line(k, p, dir);
  }
}

void PixelBinner::finish_pixel(const engine::ArrayEngine& engine, Eigen::Index k, int pixel) {
  const double inv = 1.0 / static_cast<double>(options_.blocks_per_pixel);
  const std::size_t P = static_cast<std::size_t>(schedule_.pixels());
  float* row = line_[k].data();
  if (!pixel_ok_[k]) {
    for (int c = 0; c < kChannels; ++c) row[c * P + pixel] = kNaN;
    line_ok_[k] = 0;
  } else {
    const double u = acc_u_[k] * inv, a = acc_a_[k] * inv;
    row[0 * P + pixel] = static_cast<float>(engine.topography_nm(k, u));
    row[1 * P + pixel] = static_cast<float>(acc_i_[k] * inv);
    row[2 * P + pixel] = static_cast<float>(a);
    row[3 * P + pixel] = static_cast<float>(engine.didz_A_per_m(k, a));
    row[4 * P + pixel] = static_cast<float>(engine.barrier_eV(k, a, acc_dc_[k] * inv));
  }
  if (options_.truth) {
    truth_[k][pixel] = static_cast<float>(acc_gap_[k] * inv);
    truth_[k][P + pixel] = static_cast<float>(acc_h_[k] * inv);
  }
}

void PixelBinner::emit_line(Eigen::Index k, const RasterPoint& p, Direction dir) {
  const std::size_t P = static_cast<std::size_t>(schedule_.pixels());
  const ScanJobSpec& spec = schedule_.spec();
  ScanLineRecord r;
  r.job_id = options_.job_id;
  r.tip = static_cast<std::int32_t>(k);
  r.tip_id = options_.first_tip_id + r.tip;
  r.tile = static_cast<std::uint32_t>(p.tile);
  r.line = static_cast<std::uint32_t>(p.line);
  r.direction = dir;
  r.pixels = static_cast<std::uint32_t>(P);
  const Eigen::Vector2d o = tip_pos_[k] + spec.tile_origin_nm(p.tile);
  r.x_start_nm = o.x() + 0.5 * spec.pixel_nm();
  r.y_start_nm = o.y() + (p.line + 0.5) * spec.pixel_nm();
  r.start_time_s = static_cast<double>(schedule_.line_first_sample(p.tile, p.line, dir)) /
                   schedule_.sample_rate_hz();
  r.valid = line_ok_[k] != 0;
  const float* row = line_[k].data();
  r.topography_nm.assign(row, row + P);
  r.current_A.assign(row + P, row + 2 * P);
  r.didz_raw_A.assign(row + 2 * P, row + 3 * P);
  r.didz_A_per_m.assign(row + 3 * P, row + 4 * P);
  r.barrier_eV.assign(row + 4 * P, row + 5 * P);
  if (!r.valid) tip_failed_[k] = 1;
  line_ok_[k] = 1;
  LineTruth truth;
  if (options_.truth) {
    truth.gap_nm.assign(truth_[k].begin(), truth_[k].begin() + P);
    truth.height_nm.assign(truth_[k].begin() + P, truth_[k].end());
  }
  ++delivered_;
  sink_.on_line(r, options_.truth ? &truth : nullptr);
}

}  // namespace stmarray::scan
