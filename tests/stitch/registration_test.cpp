// Tests for core/stitch/registration: sub-pixel accuracy against known shifts, the restricted
// window, ambiguity flags, and input checks.
#include "core/stitch/registration.hpp"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <cstdio>
#include <opencv2/imgproc.hpp>

#include "core/stitch/overlap.hpp"
#include "core/stitch/synthetic_lattice.hpp"

namespace stmarray::stitch {
namespace {

void blur(Image& im, double sigma) {
  cv::Mat m(static_cast<int>(im.rows()), static_cast<int>(im.cols()), CV_32F, im.data());
  cv::GaussianBlur(m, m, cv::Size(0, 0), sigma, sigma, cv::BORDER_REFLECT);
}

struct Case {
  SyntheticTiles syn;
  Image a, b;
  std::vector<PixelRect> wins;
  std::vector<Eigen::Vector2d> pred, truth_b;
};

// Two horizontally neighbouring tiles, three windows along their overlap, prior = nominal.
Case make_case(std::uint64_t seed, const Eigen::Vector2d& radius_px, double blur_px = 1.0,
               double dangling = 0.05) {
  Case c;
  SyntheticLatticeParams p;
  p.tips_x = 2;
  p.tips_y = p.tiles_per_tip_x = p.tiles_per_tip_y = 1;
  p.seed = seed;
  p.dangling_bond_fraction = dangling;
  if (dangling == 0) p.vacancy_fraction = 0;  // a perfectly periodic lattice
  p.prior_error_nm = Eigen::Vector2d(0.05, 0.1);
  c.syn = make_synthetic_tiles(p);
  c.a = c.syn.tiles[0].height_nm;
  c.b = c.syn.tiles[1].height_nm;
  if (blur_px > 0) {
    blur(c.a, blur_px);
    blur(c.b, blur_px);
  }
  TileTransform ta, tb;
  ta.translation_nm = c.syn.tiles[0].nominal_origin_nm;
  tb.translation_nm = c.syn.tiles[1].nominal_origin_nm;
  const Eigen::Vector2i M = registration_margin_px(radius_px);
  const auto rect = overlap_in_a(c.syn.tiles[0], ta, c.syn.tiles[1], tb, 1.0,
                                 Eigen::Vector2d(M.x() + 3, M.y() + 3));
  for (int w = 0; w < 3; ++w) {
    PixelRect win = *rect;
    win.r0 = rect->r0 + rect->rows * w / 3;
    win.rows = rect->rows / 3;
    const Eigen::Vector2d ua(win.c0 + 0.5 * (win.cols - 1), win.r0 + 0.5 * (win.rows - 1));
    c.wins.push_back(win);
    c.pred.push_back(tb.to_tile(ta.to_mosaic(ua, p.pixel_nm), p.pixel_nm) - ua);
    c.truth_b.push_back(
        c.syn.truth[1].to_tile(c.syn.truth[0].to_mosaic(ua, p.pixel_nm), p.pixel_nm));
  }
  return c;
}

TEST(Registration, SubPixelAccuracyOnNoisyLattice) {
  RegistrationOptions o;
  o.search_radius_px = Eigen::Vector2d(2.8, 5.7);  // 0.45 periods at 0.06 nm/px
  double e2 = 0, e2_raw = 0;
  int n = 0, n_raw = 0;
  for (std::uint64_t seed = 1; seed <= 8; ++seed) {
    for (double blur_px : {1.0, 0.0}) {
      const Case c = make_case(seed, o.search_radius_px, blur_px);
      const auto m = register_windows(c.a, c.b, c.wins, c.pred, o);
      for (std::size_t w = 0; w < m.size(); ++w) {
        if (m[w].status != WindowStatus::kOk) continue;
        const double e = (m[w].u_b - c.truth_b[w]).squaredNorm();
        if (blur_px > 0) {
          e2 += e;
          ++n;
        } else {
          e2_raw += e;
          ++n_raw;
        }
        EXPECT_GT(m[w].information.determinant(), 0.0);
      }
    }
  }
  const double rms = std::sqrt(e2 / n), rms_raw = std::sqrt(e2_raw / n_raw);
  std::printf(
      "[registration] per-window RMS error %.4f px with 1 px smoothing (%d windows), "
      "%.4f px without (%d)\n",
      rms, n, rms_raw, n_raw);
  EXPECT_GE(n, 20);
  EXPECT_LT(rms, 0.07);
  EXPECT_GT(rms_raw, 1.5 * rms);  // the noise-interpolation bias the smoothing removes
}

TEST(Registration, NoiseFreeShiftIsExact) {
  RegistrationOptions o;
  o.search_radius_px = Eigen::Vector2d(2.8, 5.7);
  Case c = make_case(3, o.search_radius_px, 0.0);
  // regenerate without noise
  {
    SyntheticLatticeParams q;
    q.tips_x = 2;
    q.tips_y = q.tiles_per_tip_x = q.tiles_per_tip_y = 1;
    q.seed = 3;
    q.prior_error_nm = Eigen::Vector2d(0.05, 0.1);
    q.noise_nm = 0;
    const SyntheticTiles s = make_synthetic_tiles(q);
    c.a = s.tiles[0].height_nm;
    c.b = s.tiles[1].height_nm;
  }
  const auto m = register_windows(c.a, c.b, c.wins, c.pred, o);
  for (std::size_t w = 0; w < m.size(); ++w) {
    ASSERT_EQ(m[w].status, WindowStatus::kOk);
    EXPECT_LT((m[w].u_b - c.truth_b[w]).norm(), 0.02);  // cubic-interpolation limited
    EXPECT_GT(m[w].peak_ncc, 0.9);
  }
}

TEST(Registration, LostScanLinesCarryNoWeight) {
  // Lines without data (NaN) in both tiles' windows: the NCC takes them as the plane, Lucas–
  // Kanade leaves their residuals out, and the shifts stay those of the full images.
  RegistrationOptions o;
  o.search_radius_px = Eigen::Vector2d(2.8, 5.7);
  Case c = make_case(5, o.search_radius_px);
  const auto full = register_windows(c.a, c.b, c.wins, c.pred, o);
  for (const PixelRect& w : c.wins) {
    c.a.row(w.r0 + w.rows / 2).setConstant(std::nanf(""));
    c.b.row(w.r0 + w.rows / 3).setConstant(std::nanf(""));
  }
  const auto lost = register_windows(c.a, c.b, c.wins, c.pred, o);
  for (std::size_t w = 0; w < lost.size(); ++w) {
    ASSERT_EQ(full[w].status, WindowStatus::kOk);
    ASSERT_EQ(lost[w].status, WindowStatus::kOk);
    EXPECT_LT((lost[w].u_b - full[w].u_b).norm(), 0.02);
    EXPECT_LT((lost[w].u_b - c.truth_b[w]).norm(), 0.1);
    EXPECT_TRUE(lost[w].information.allFinite());
  }
  // a window that is mostly without data is given up, not guessed
  for (int r = c.wins[0].r0; r < c.wins[0].r0 + 3 * c.wins[0].rows / 4; ++r)
    c.a.row(r).setConstant(std::nanf(""));
  EXPECT_NE(register_windows(c.a, c.b, c.wins, c.pred, o)[0].status, WindowStatus::kOk);
}

TEST(Registration, WindowWiderThanAPeriodIsFlaggedWhenDefectsAreTooFew) {
  // With no defects at all (no vacancies, no dangling bonds), lattice-equivalent matches are
  // indistinguishable: a window that contains more than one period must be flagged ambiguous, never
  // resolved.
  RegistrationOptions o;
  o.search_radius_px = Eigen::Vector2d(8.0, 14.0);  // > one period on both axes
  int ambiguous = 0, total = 0;
  for (std::uint64_t seed = 1; seed <= 4; ++seed) {
    const Case c = make_case(seed, o.search_radius_px, 1.0, 0.0);
    const auto m = register_windows(c.a, c.b, c.wins, c.pred, o);
    ++total;
    ambiguous += m[0].status == WindowStatus::kAmbiguous;
    if (m[0].status == WindowStatus::kOk) {
      for (std::size_t w = 0; w < m.size(); ++w) EXPECT_LT((m[w].u_b - c.truth_b[w]).norm(), 1.0);
    }
  }
  std::printf("[registration] defect-free lattice, window > 1 period: %d of %d pairs ambiguous\n",
              ambiguous, total);
  EXPECT_GE(ambiguous, 3);
}

TEST(Registration, RestrictedWindowIgnoresLatticeEquivalentPeaks) {
  // Defect-free lattice again, but with the window at 0.45 period around a prior that is right
  // to a quarter period: the one lattice peak inside the window is the true one. Windows where a
  // lattice-equivalent peak just outside the window happens (by noise) to beat it are flagged —
  // the safety net against a prior that is wrong — so only some are accepted, all correctly.
  RegistrationOptions o;
  o.search_radius_px = Eigen::Vector2d(2.8, 5.7);
  int ok = 0;
  for (std::uint64_t seed = 1; seed <= 4; ++seed) {
    const Case c = make_case(seed, o.search_radius_px, 1.0, 0.0);
    const auto m = register_windows(c.a, c.b, c.wins, c.pred, o);
    for (std::size_t w = 0; w < m.size(); ++w) {
      if (m[w].status != WindowStatus::kOk) continue;
      ++ok;
      EXPECT_LT((m[w].u_b - c.truth_b[w]).norm(), 0.2);
    }
  }
  std::printf(
      "[registration] defect-free lattice, window 0.45 period: %d of 12 windows accepted, all "
      "true\n",
      ok);
  EXPECT_GE(ok, 1);
}

TEST(Registration, RejectsBadArguments) {
  const Image a = Image::Zero(32, 32);
  RegistrationOptions o;
  o.search_radius_px = Eigen::Vector2d(0, 2);
  EXPECT_THROW(register_window(a, a, PixelRect{0, 0, 8, 8}, {0, 0}, o), std::invalid_argument);
  o.search_radius_px = Eigen::Vector2d(2, 2);
  EXPECT_THROW(register_window(a, a, PixelRect{30, 0, 8, 8}, {0, 0}, o), std::invalid_argument);
  // searched region leaves b
  EXPECT_EQ(register_window(a, a, PixelRect{0, 0, 8, 8}, {0, 0}, o).status,
            WindowStatus::kOutOfBounds);
}

}  // namespace
}  // namespace stmarray::stitch
