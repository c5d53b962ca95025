#pragma once
// The chip: tips on a rows x cols grid with one pitch, each reaching a square field around its
// position, and each with its own (seeded, recorded) lateral calibration error.
//
//   tip k = row * cols + col sits at  p_k = chip_origin + (col * pitch, row * pitch)   (nm)
//   its scanner commands c = (x, y) in [-field/2, field/2]^2 around p_k; the tip truly is at
//
//     r_k(c, t) = p_k + (1 + s_k) R(theta_k) (c + creep_k(t)) + o_k + d_k t               (1)
//
//   s_k scale error, theta_k rotation, o_k offset, d_k drift velocity (t: bank time, s since the
//   bank started), creep_k the scanner's creep after tile moves (below). (1) without creep is
//   the SimulatedTipBank's own model (tips::LateralError), which apply_to() configures; creep is
//   not in the bank, so RasterTrajectory adds it to the command it sends (documented there).
//
// Creep [model]: after a commanded move of Delta at time t_m the scanner keeps moving along the
// move, settling exponentially:  creep(t) = sum_m f_k Delta_m (1 - exp(-(t - t_m) / tau_k)).
//
// Error draws (uniform, per tip from derive_seed(seed, tip)): |s| <= scale_max (0.3 %),
// |theta| <= rotation_max (0.2 deg), each offset axis within +-offset_max_nm, drift speed in
// [0, drift_max] in a uniform direction, f in [0, creep_fraction_max], tau in [0.5, 1.5] x
// creep_tau_s [PHYSICS.md "Array, crosstalk, drift"]. The same seed gives the same chip; a tip's
// errors do not depend on the chip size.

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "tips/simulated_tip_bank.hpp"

namespace stmarray::scan {

struct CreepError {
  double fraction = 0.0;  // f: extra travel after a move, as a fraction of the move
  double tau_s = 1.0;     // settling time constant
};

// Ground truth of one tip's scanner.
struct TipCalibration {
  tips::LateralError lateral;
  CreepError creep;
};

struct CalibrationErrorSpread {
  double scale_max = 0.003;                                        // [PHYSICS.md] +-0.3 %
  double rotation_max_rad = 0.2 * 3.14159265358979323846 / 180.0;  // +-0.2 deg
  double offset_max_nm = 3.0;                                      // "a few nm"
  double drift_max_nm_per_s = 0.05;                                // slow thermal drift [model]
  double creep_fraction_max = 0.01;                                // [model]
  double creep_tau_s = 1.0;                                        // [model]
  static CalibrationErrorSpread none();                            // all zero: perfect scanners
  void validate() const;
};

struct ChipGeometryParams {
  int rows = 1;
  int cols = 1;
  double pitch_nm = 0.0;                     // 0 = every tip over the same spot
  double field_nm = 100.0;                   // side of the square field each scanner reaches
  Eigen::Vector2d chip_origin_nm{0.0, 0.0};  // position of tip 0
  std::uint64_t seed = 1;
  CalibrationErrorSpread errors = CalibrationErrorSpread::none();
  void validate() const;
};

class ChipGeometry {
 public:
  // Draws every tip's calibration error from params.seed and params.errors.
  explicit ChipGeometry(const ChipGeometryParams& params);
  // Explicit ground truth (one entry per tip; e.g. read back from a recorded run).
  ChipGeometry(const ChipGeometryParams& params, std::vector<TipCalibration> calibration);

  const ChipGeometryParams& params() const noexcept { return params_; }
  Eigen::Index n_tips() const noexcept { return static_cast<Eigen::Index>(calibration_.size()); }
  int rows() const noexcept { return params_.rows; }
  int cols() const noexcept { return params_.cols; }
  double pitch_nm() const noexcept { return params_.pitch_nm; }
  double field_nm() const noexcept { return params_.field_nm; }
  int row_of(Eigen::Index tip) const;
  int col_of(Eigen::Index tip) const;
  // Nominal (designed) position p_k of the tip's field centre on the sample (nm).
  Eigen::Vector2d tip_position_nm(Eigen::Index tip) const;
  const TipCalibration& calibration(Eigen::Index tip) const;
  // (1) for a command that already includes creep, at bank time t_s.
  Eigen::Vector2d true_position_nm(Eigen::Index tip, const Eigen::Vector2d& command_nm,
                                   double t_s) const;
  // Configures a simulated bank hosting tips [first_tip_id, first_tip_id + cfg.n_tips) of this
  // chip: origins, grid, pitch and lateral errors (the bank's ground truth). Throws
  // std::invalid_argument if those tips are not all on the chip.
  void apply_to(tips::SimulatedTipBankConfig& cfg) const;

 private:
  Eigen::Index check(Eigen::Index tip) const;
  ChipGeometryParams params_;
  std::vector<TipCalibration> calibration_;
};

}  // namespace stmarray::scan
