#include "core/scan/chip_geometry.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

#include "sim/random.hpp"
#include "sim/units.hpp"

namespace stmarray::scan {

namespace {
std::string num(double v) { return std::to_string(v); }
void require(bool ok, const std::string& what) {
  if (!ok) throw std::invalid_argument("ChipGeometry: " + what);
}
bool finite_nonneg(double v) { return std::isfinite(v) && v >= 0.0; }
}  // namespace

CalibrationErrorSpread CalibrationErrorSpread::none() {
  CalibrationErrorSpread s;
  s.scale_max = s.rotation_max_rad = s.offset_max_nm = s.drift_max_nm_per_s = 0.0;
  s.creep_fraction_max = 0.0;
  return s;
}

void CalibrationErrorSpread::validate() const {
  require(finite_nonneg(scale_max) && scale_max < 0.2,
          "errors.scale_max must be in [0, 0.2) (0.003 = 0.3 %), got " + num(scale_max));
  require(finite_nonneg(rotation_max_rad) && rotation_max_rad < 0.2,
          "errors.rotation_max_rad must be in [0, 0.2) rad, got " + num(rotation_max_rad));
  require(finite_nonneg(offset_max_nm) && offset_max_nm < 1e4,
          "errors.offset_max_nm must be in [0, 1e4) nm, got " + num(offset_max_nm));
  require(finite_nonneg(drift_max_nm_per_s) && drift_max_nm_per_s < 1e3,
          "errors.drift_max_nm_per_s must be in [0, 1e3) nm/s, got " + num(drift_max_nm_per_s));
  require(finite_nonneg(creep_fraction_max) && creep_fraction_max < 0.5,
          "errors.creep_fraction_max must be in [0, 0.5), got " + num(creep_fraction_max));
  require(std::isfinite(creep_tau_s) && creep_tau_s > 0.0,
          "errors.creep_tau_s must be > 0 s, got " + num(creep_tau_s));
}

void ChipGeometryParams::validate() const {
  require(rows >= 1 && cols >= 1 && static_cast<long long>(rows) * cols <= 1 << 20,
          "rows and cols must be >= 1 (at most 2^20 tips), got " + std::to_string(rows) + " x " +
              std::to_string(cols));
  require(finite_nonneg(pitch_nm), "pitch_nm must be finite and >= 0, got " + num(pitch_nm));
  require(std::isfinite(field_nm) && field_nm > 0.0,
          "field_nm must be > 0 (the side of each scanner's square field), got " + num(field_nm));
  require(chip_origin_nm.allFinite(), "chip_origin_nm must be finite");
  errors.validate();
}

ChipGeometry::ChipGeometry(const ChipGeometryParams& params) : params_(params) {
  params_.validate();
  const CalibrationErrorSpread& e = params_.errors;
  const Eigen::Index n = static_cast<Eigen::Index>(params_.rows) * params_.cols;
  calibration_.resize(n);
  for (Eigen::Index k = 0; k < n; ++k) {
    sim::Rng rng(sim::derive_seed(params_.seed, static_cast<std::uint64_t>(k)));
    auto sym = [&](double max) { return max * (2.0 * rng.uniform() - 1.0); };
    TipCalibration& c = calibration_[k];
    // Draw every quantity whatever its spread, so changing one spread leaves the others alone.
    c.lateral.scale = sym(e.scale_max);
    c.lateral.rotation_rad = sym(e.rotation_max_rad);
    c.lateral.offset_x_nm = sym(e.offset_max_nm);
    c.lateral.offset_y_nm = sym(e.offset_max_nm);
    const double speed = e.drift_max_nm_per_s * rng.uniform();
    const double dir = kTwoPi * rng.uniform();
    c.lateral.drift_x_nm_per_s = speed * std::cos(dir);
    c.lateral.drift_y_nm_per_s = speed * std::sin(dir);
    c.creep.fraction = e.creep_fraction_max * rng.uniform();
    c.creep.tau_s = e.creep_tau_s * (0.5 + rng.uniform());
  }
}

ChipGeometry::ChipGeometry(const ChipGeometryParams& params,
                           std::vector<TipCalibration> calibration)
    : params_(params), calibration_(std::move(calibration)) {
  params_.validate();
  const Eigen::Index n = static_cast<Eigen::Index>(params_.rows) * params_.cols;
  require(static_cast<Eigen::Index>(calibration_.size()) == n,
          "calibration must have one entry per tip (" + std::to_string(n) + "), got " +
              std::to_string(calibration_.size()));
  for (const TipCalibration& c : calibration_) {
    const tips::LateralError& l = c.lateral;
    require(std::isfinite(l.scale) && std::abs(l.scale) < 0.2 && std::isfinite(l.rotation_rad) &&
                std::isfinite(l.offset_x_nm) && std::isfinite(l.offset_y_nm) &&
                std::isfinite(l.drift_x_nm_per_s) && std::isfinite(l.drift_y_nm_per_s),
            "calibration entries must be finite with |scale| < 0.2");
    require(finite_nonneg(c.creep.fraction) && c.creep.fraction < 0.5 && c.creep.tau_s > 0.0,
            "creep fraction must be in [0, 0.5) and tau_s > 0");
  }
}

Eigen::Index ChipGeometry::check(Eigen::Index tip) const {
  if (tip < 0 || tip >= n_tips())
    throw std::out_of_range("ChipGeometry: tip " + std::to_string(tip) + " out of range [0, " +
                            std::to_string(n_tips()) + ")");
  return tip;
}

int ChipGeometry::row_of(Eigen::Index tip) const {
  return static_cast<int>(check(tip) / params_.cols);
}
int ChipGeometry::col_of(Eigen::Index tip) const {
  return static_cast<int>(check(tip) % params_.cols);
}

Eigen::Vector2d ChipGeometry::tip_position_nm(Eigen::Index tip) const {
  return params_.chip_origin_nm + params_.pitch_nm * Eigen::Vector2d(col_of(tip), row_of(tip));
}

const TipCalibration& ChipGeometry::calibration(Eigen::Index tip) const {
  return calibration_[check(tip)];
}

Eigen::Vector2d ChipGeometry::true_position_nm(Eigen::Index tip, const Eigen::Vector2d& c,
                                               double t_s) const {
  const tips::LateralError& e = calibration(tip).lateral;
  // Same arithmetic, in the same order, as SimulatedTipBank::step, so truth matches bit for bit.
  const double s = 1.0 + e.scale, co = std::cos(e.rotation_rad), si = std::sin(e.rotation_rad);
  const Eigen::Vector2d p = tip_position_nm(tip);
  const double cx = s * (co * c.x() - si * c.y());
  const double cy = s * (si * c.x() + co * c.y());
  return {p.x() + cx + e.offset_x_nm + e.drift_x_nm_per_s * t_s,
          p.y() + cy + e.offset_y_nm + e.drift_y_nm_per_s * t_s};
}

void ChipGeometry::apply_to(tips::SimulatedTipBankConfig& cfg) const {
  const Eigen::Index first = cfg.first_tip_id;
  require(cfg.n_tips >= 1 && first >= 0 && first + cfg.n_tips <= n_tips(),
          "the bank's tips [" + std::to_string(first) + ", " + std::to_string(first + cfg.n_tips) +
              ") are not all on this " + std::to_string(n_tips()) + "-tip chip");
  cfg.grid_cols = params_.cols;
  cfg.pitch_nm = params_.pitch_nm;
  cfg.origin_nm.resize(cfg.n_tips);
  cfg.lateral_error.resize(cfg.n_tips);
  for (Eigen::Index k = 0; k < cfg.n_tips; ++k) {
    cfg.origin_nm[k] = tip_position_nm(first + k);
    cfg.lateral_error[k] = calibration_[first + k].lateral;
  }
}

}  // namespace stmarray::scan
