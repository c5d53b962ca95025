// ChipGeometry: grid positions, seeded calibration errors within their spreads, and the ground
// truth model equal to what the simulated bank does with it.

#include "core/scan/chip_geometry.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <memory>

#include "sim/surface.hpp"
#include "tips/simulated_tip_bank.hpp"

namespace stmarray::scan {
namespace {

ChipGeometryParams chip(int rows, int cols, std::uint64_t seed = 3) {
  ChipGeometryParams p;
  p.rows = rows;
  p.cols = cols;
  p.pitch_nm = 1000.0;
  p.field_nm = 1200.0;
  p.chip_origin_nm = {50.0, -20.0};
  p.seed = seed;
  p.errors = CalibrationErrorSpread{};
  return p;
}

TEST(ChipGeometry, TipsSitOnTheGridRowMajor) {
  ChipGeometry g(chip(3, 4));
  ASSERT_EQ(g.n_tips(), 12);
  EXPECT_EQ(g.row_of(6), 1);
  EXPECT_EQ(g.col_of(6), 2);
  const Eigen::Vector2d p = g.tip_position_nm(6);
  EXPECT_DOUBLE_EQ(p.x(), 50.0 + 2 * 1000.0);
  EXPECT_DOUBLE_EQ(p.y(), -20.0 + 1 * 1000.0);
  EXPECT_THROW(g.tip_position_nm(12), std::out_of_range);
}

TEST(ChipGeometry, SeededErrorsFillTheirSpreadsAndRepeat) {
  ChipGeometryParams p = chip(20, 20);
  ChipGeometry g(p), again(p);
  p.seed = 4;
  ChipGeometry other(p);
  const CalibrationErrorSpread& e = p.errors;
  double max_scale = 0, max_rot = 0, max_off = 0, max_drift = 0, max_creep = 0, sum_scale = 0;
  double tau_lo = 1e9, tau_hi = 0;
  int same_as_other = 0;
  for (Eigen::Index k = 0; k < g.n_tips(); ++k) {
    const TipCalibration& c = g.calibration(k);
    max_scale = std::max(max_scale, std::abs(c.lateral.scale));
    sum_scale += c.lateral.scale;
    max_rot = std::max(max_rot, std::abs(c.lateral.rotation_rad));
    max_off = std::max({max_off, std::abs(c.lateral.offset_x_nm), std::abs(c.lateral.offset_y_nm)});
    max_drift =
        std::max(max_drift, std::hypot(c.lateral.drift_x_nm_per_s, c.lateral.drift_y_nm_per_s));
    max_creep = std::max(max_creep, c.creep.fraction);
    tau_lo = std::min(tau_lo, c.creep.tau_s);
    tau_hi = std::max(tau_hi, c.creep.tau_s);
    EXPECT_EQ(c.lateral.scale, again.calibration(k).lateral.scale);
    EXPECT_EQ(c.lateral.offset_y_nm, again.calibration(k).lateral.offset_y_nm);
    same_as_other += c.lateral.scale == other.calibration(k).lateral.scale;
  }
  // 400 uniform draws: the extremes reach within 2 % of each bound and never beyond it.
  EXPECT_LE(max_scale, e.scale_max);
  EXPECT_GT(max_scale, 0.98 * e.scale_max);
  EXPECT_LE(max_rot, e.rotation_max_rad);
  EXPECT_GT(max_rot, 0.98 * e.rotation_max_rad);
  EXPECT_LE(max_off, e.offset_max_nm);
  EXPECT_GT(max_off, 0.98 * e.offset_max_nm);
  EXPECT_LE(max_drift, e.drift_max_nm_per_s);
  EXPECT_GT(max_drift, 0.98 * e.drift_max_nm_per_s);
  EXPECT_LE(max_creep, e.creep_fraction_max);
  EXPECT_GE(tau_lo, 0.5 * e.creep_tau_s);
  EXPECT_LE(tau_hi, 1.5 * e.creep_tau_s);
  EXPECT_LT(std::abs(sum_scale / 400), 0.15 * e.scale_max);  // centred (sd of mean 0.029 max)
  EXPECT_EQ(same_as_other, 0);
}

TEST(ChipGeometry, ATipsErrorsDoNotDependOnTheChipSize) {
  ChipGeometry small(chip(1, 2)), big(chip(8, 8));
  for (Eigen::Index k = 0; k < 2; ++k) {
    EXPECT_EQ(small.calibration(k).lateral.rotation_rad, big.calibration(k).lateral.rotation_rad);
    EXPECT_EQ(small.calibration(k).creep.tau_s, big.calibration(k).creep.tau_s);
  }
}

TEST(ChipGeometry, NoSpreadMeansPerfectScanners) {
  ChipGeometryParams p = chip(2, 2);
  p.errors = CalibrationErrorSpread::none();
  ChipGeometry g(p);
  const Eigen::Vector2d q = g.true_position_nm(3, {12.5, -7.25}, 100.0);
  EXPECT_DOUBLE_EQ(q.x(), g.tip_position_nm(3).x() + 12.5);
  EXPECT_DOUBLE_EQ(q.y(), g.tip_position_nm(3).y() - 7.25);
}

// The bank configured by apply_to() puts its tips exactly where true_position_nm() says.
TEST(ChipGeometry, GroundTruthMatchesTheSimulatedBank) {
  ChipGeometryParams p = chip(2, 3);
  p.errors.drift_max_nm_per_s = 5.0;  // large, so time matters visibly
  ChipGeometry g(p);
  tips::SimulatedTipBankConfig cfg;
  cfg.n_tips = 4;
  cfg.first_tip_id = 2;
  g.apply_to(cfg);
  auto bank = std::make_shared<tips::SimulatedTipBank>(
      cfg, std::make_shared<sim::CorrugatedSurface>(sim::CorrugatedSurface::Params{}));
  Eigen::ArrayXd u = Eigen::ArrayXd::Constant(4, -10.0), x(4), y(4), ch(4);
  for (int n = 0; n < 2000; ++n) {
    for (int k = 0; k < 4; ++k) {
      x[k] = 30.0 * std::sin(0.01 * n + k);
      y[k] = -20.0 + 0.02 * n;
    }
    const double t = bank->time_s();
    bank->step(u, x, y, ch);
    if (n % 500 != 499) continue;
    for (int k = 0; k < 4; ++k) {
      const Eigen::Vector2d q = g.true_position_nm(2 + k, {x[k], y[k]}, t);
      // Same formula; Eigen's fixed-size kernels may fuse multiply-adds on FMA machines
      // (-march=native), so allow the last bits (1e-12 nm).
      EXPECT_NEAR(q.x(), bank->true_x_nm()[k], 1e-12);
      EXPECT_NEAR(q.y(), bank->true_y_nm()[k], 1e-12);
    }
  }
  EXPECT_NE(cfg.lateral_error[0].drift_x_nm_per_s, 0.0);
  tips::SimulatedTipBankConfig too_many;
  too_many.n_tips = 5;
  too_many.first_tip_id = 2;
  EXPECT_THROW(g.apply_to(too_many), std::invalid_argument);
}

TEST(ChipGeometry, RejectsBadParameters) {
  ChipGeometryParams p = chip(2, 2);
  p.rows = 0;
  EXPECT_THROW(ChipGeometry{p}, std::invalid_argument);
  p = chip(2, 2);
  p.field_nm = 0;
  EXPECT_THROW(ChipGeometry{p}, std::invalid_argument);
  p = chip(2, 2);
  p.errors.scale_max = 0.5;
  EXPECT_THROW(ChipGeometry{p}, std::invalid_argument);
  p = chip(2, 2);
  p.errors.creep_tau_s = 0;
  EXPECT_THROW(ChipGeometry{p}, std::invalid_argument);
  EXPECT_THROW(ChipGeometry(chip(2, 2), std::vector<TipCalibration>(3)), std::invalid_argument);
  try {
    p = chip(2, 2);
    p.pitch_nm = -1;
    ChipGeometry g(p);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("pitch_nm"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace stmarray::scan
