#include "core/stitch/registration.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <stdexcept>
#include <vector>

#include "core/stitch/interpolation.hpp"

namespace stmarray::stitch {

const char* to_string(WindowStatus s) noexcept {
  switch (s) {
    case WindowStatus::kOk:
      return "ok";
    case WindowStatus::kAmbiguous:
      return "ambiguous";
    case WindowStatus::kNoPeak:
      return "no_peak";
    case WindowStatus::kLowQuality:
      return "low_quality";
    case WindowStatus::kRefineFailed:
      return "refine_failed";
    case WindowStatus::kOutOfBounds:
      return "out_of_bounds";
  }
  return "?";
}

Eigen::Vector2i registration_margin_px(const Eigen::Vector2d& r,
                                       const Eigen::Vector2d& guard) noexcept {
  const double gx = guard.x() < 0 ? 0.5 * r.x() : guard.x();
  const double gy = guard.y() < 0 ? 0.5 * r.y() : guard.y();
  return Eigen::Vector2i(static_cast<int>(std::ceil(r.x() + gx + 2.0)),
                         static_cast<int>(std::ceil(r.y() + gy + 2.0)));
}

namespace {

cv::Mat view(const Image& im, int c0, int r0, int cols, int rows) {
  // Eigen row-major storage is exactly a CV_32F matrix with step = cols·4 bytes.
  return cv::Mat(rows, cols, CV_32F,
                 const_cast<float*>(im.data()) + static_cast<Eigen::Index>(r0) * im.cols() + c0,
                 static_cast<std::size_t>(im.cols()) * sizeof(float));
}

struct Peak {
  int m, n;  // row, column in the NCC map
  float v;
};

bool is_local_max(const cv::Mat& map, int m, int n) {
  const float v = map.at<float>(m, n);
  for (int dm = -1; dm <= 1; ++dm)
    for (int dn = -1; dn <= 1; ++dn)
      if ((dm || dn) && map.at<float>(m + dm, n + dn) > v) return false;
  return true;
}

// Step 2's two candidates among the local maxima inside the window: the highest, and the
// highest at least 2 px (per axis) from it. v = −2 where there is none (NCC ≥ −1).
struct BestPeaks {
  Peak best{0, 0, -2}, second{0, 0, -2};
};

BestPeaks best_and_second(const std::vector<Peak>& peaks) {
  BestPeaks r;
  for (const Peak& q : peaks)
    if (q.v > r.best.v) r.best = q;
  for (const Peak& q : peaks)
    if (std::max(std::abs(q.m - r.best.m), std::abs(q.n - r.best.n)) >= 2 && q.v > r.second.v)
      r.second = q;
  return r;
}

// Lucas–Kanade refinement of the shift s with photometric gain, offset and plane.
// Returns false if it diverges (moves more than `max_move` px from s0 or singular).
bool refine_shift(const Image& a, const Image& b, const PixelRect& w, Eigen::Vector2d& s,
                  const Eigen::Vector2d& s0, double max_move, const RegistrationOptions& opt,
                  Eigen::Matrix2d& information, int& iterations) {
  const int W = w.cols, H = w.rows;
  const double xc = 0.5 * (W - 1), yc = 0.5 * (H - 1);
  const double xs = 1.0 / std::max(1.0, xc), ys = 1.0 / std::max(1.0, yc);
  std::vector<float> hv(static_cast<std::size_t>((H + 3) * W)), hd(hv.size());
  Eigen::Matrix<double, 6, 1> p;
  p << s.x(), s.y(), 1.0, 0.0, 0.0, 0.0;  // shift, gain, offset, plane x, plane y
  Eigen::Matrix<double, 6, 6> JtJ;
  Eigen::Matrix<double, 6, 1> Jte;
  double sse = 0;
  long used = 0;  // residuals with data (a pixel without data in a or b leaves its own out)
  iterations = 0;
  for (int it = 0; it < opt.lk_max_iterations; ++it) {
    ++iterations;
    const double fx = std::floor(p(0)), fy = std::floor(p(1));
    const int ix = static_cast<int>(fx), iy = static_cast<int>(fy);
    const CubicWeights wx = cubic_weights(p(0) - fx), wy = cubic_weights(p(1) - fy);
    // horizontal pass over rows r0+iy−1 … r0+iy+H+1 of b
    for (int rr = 0; rr < H + 3; ++rr) {
      const float* src =
          b.data() + static_cast<Eigen::Index>(w.r0 + iy - 1 + rr) * b.cols() + (w.c0 + ix - 1);
      float* dv = hv.data() + static_cast<std::size_t>(rr * W);
      float* dd = hd.data() + static_cast<std::size_t>(rr * W);
      for (int c = 0; c < W; ++c) {
        const float* q = src + c;
        dv[c] = wx.w[0] * q[0] + wx.w[1] * q[1] + wx.w[2] * q[2] + wx.w[3] * q[3];
        dd[c] = wx.dw[0] * q[0] + wx.dw[1] * q[1] + wx.dw[2] * q[2] + wx.dw[3] * q[3];
      }
    }
    JtJ.setZero();
    Jte.setZero();
    sse = 0;
    used = 0;
    const double g = p(2), c0 = p(3), cx = p(4), cy = p(5);
    for (int r = 0; r < H; ++r) {
      const float* t = a.data() + static_cast<Eigen::Index>(w.r0 + r) * a.cols() + w.c0;
      const float* v0 = hv.data() + static_cast<std::size_t>(r * W);
      const float* d0 = hd.data() + static_cast<std::size_t>(r * W);
      const double y = (r - yc) * ys;
      // accumulate per row in a local 6x6 to keep the inner loop simple
      Eigen::Matrix<double, 6, 6> Jr = Eigen::Matrix<double, 6, 6>::Zero();
      Eigen::Matrix<double, 6, 1> er = Eigen::Matrix<double, 6, 1>::Zero();
      for (int c = 0; c < W; ++c) {
        const float val = wy.w[0] * v0[c] + wy.w[1] * v0[c + W] + wy.w[2] * v0[c + 2 * W] +
                          wy.w[3] * v0[c + 3 * W];
        const float gx = wy.w[0] * d0[c] + wy.w[1] * d0[c + W] + wy.w[2] * d0[c + 2 * W] +
                         wy.w[3] * d0[c + 3 * W];
        const float gy = wy.dw[0] * v0[c] + wy.dw[1] * v0[c + W] + wy.dw[2] * v0[c + 2 * W] +
                         wy.dw[3] * v0[c + 3 * W];
        const double x = (c - xc) * xs;
        const double e = val - g * t[c] - c0 - cx * x - cy * y;
        if (!std::isfinite(e) || !std::isfinite(gx) || !std::isfinite(gy)) continue;  // no data
        Eigen::Matrix<double, 6, 1> j;
        j << gx, gy, -t[c], -1.0, -x, -y;
        Jr.selfadjointView<Eigen::Upper>().rankUpdate(j);
        er += j * e;
        sse += e * e;
        ++used;
      }
      JtJ += Jr.selfadjointView<Eigen::Upper>();
      Jte += er;
    }
    if (2 * used < static_cast<long>(W) * H) return false;  // most of the window has no data
    const Eigen::LDLT<Eigen::Matrix<double, 6, 6>> ldlt(JtJ);
    if (ldlt.info() != Eigen::Success || !(ldlt.vectorD().array() > 0).all()) return false;
    const Eigen::Matrix<double, 6, 1> step = -ldlt.solve(Jte);
    if (!step.allFinite()) return false;
    p += step;
    if ((p.head<2>() - s0).cwiseAbs().maxCoeff() > max_move) return false;
    if (step.head<2>().cwiseAbs().maxCoeff() < opt.lk_tolerance_px) break;
  }
  s = p.head<2>();
  const double dof = std::max(1.0, static_cast<double>(used) - 6.0);
  const double sigma2 = std::max(sse / dof, 1e-30);
  // covariance of the shift = σ²·[(JᵀJ)⁻¹]₂ₓ₂ (marginal over the photometric terms)
  const Eigen::Matrix<double, 6, 6> cov = sigma2 * JtJ.inverse();
  information = (cov.topLeftCorner<2, 2>() +
                 opt.min_sigma_px * opt.min_sigma_px * Eigen::Matrix2d::Identity())
                    .inverse();
  return information.allFinite();
}

}  // namespace

namespace {

struct Correlation {
  cv::Mat ncc;
  Eigen::Vector2i k0{0, 0};
  bool in_bounds = false;
};

Correlation correlate(const Image& a, const Image& b, const PixelRect& win,
                      const Eigen::Vector2d& s_pred, const Eigen::Vector2i& M) {
  Correlation c;
  c.k0 = Eigen::Vector2i(static_cast<int>(std::lround(s_pred.x())),
                         static_cast<int>(std::lround(s_pred.y())));
  // searched region of b, plus the cubic support (−1 … +2) used by the refinement
  const int bc0 = win.c0 + c.k0.x() - M.x(), br0 = win.r0 + c.k0.y() - M.y();
  const int bcols = win.cols + 2 * M.x(), brows = win.rows + 2 * M.y();
  if (bc0 - 1 < 0 || br0 - 1 < 0 || bc0 + bcols + 2 > b.cols() || br0 + brows + 2 > b.rows())
    return c;
  // Pixels without data (NaN) correlate as the plane they were removed from (0): a copy only
  // where there are any.
  auto without_nan = [](cv::Mat m) {
    if (cv::checkRange(m, true)) return m;
    cv::Mat filled = m.clone();
    cv::patchNaNs(filled, 0.0);
    return filled;
  };
  cv::matchTemplate(without_nan(view(b, bc0, br0, bcols, brows)),
                    without_nan(view(a, win.c0, win.r0, win.cols, win.rows)), c.ncc,
                    cv::TM_CCOEFF_NORMED);  // (2My+1) x (2Mx+1)
  cv::patchNaNs(c.ncc, -1.0);
  c.in_bounds = true;
  return c;
}

double parabola(double vm, double v0, double vp) {
  const double den = vm - 2 * v0 + vp;
  return den < 0 ? std::clamp(0.5 * (vm - vp) / den, -0.5, 0.5) : 0.0;
}

}  // namespace

std::vector<WindowMatch> register_windows(const Image& a, const Image& b,
                                          const std::vector<PixelRect>& wins,
                                          const std::vector<Eigen::Vector2d>& s_pred,
                                          const RegistrationOptions& opt) {
  if (!(opt.search_radius_px.x() > 0 && opt.search_radius_px.y() > 0))
    throw std::invalid_argument("register_window: search radius must be > 0 px in x and y");
  if (!(opt.ambiguity_ratio >= 1.0))
    throw std::invalid_argument("register_window: ambiguity_ratio must be ≥ 1");
  if (!(opt.min_peak_margin >= 0.0))
    throw std::invalid_argument("register_window: min_peak_margin must be ≥ 0 (NCC units)");
  if (!(opt.min_peak_ncc >= -1.0 && opt.min_peak_ncc <= 1.0))
    throw std::invalid_argument("register_window: min_peak_ncc must be in [-1, 1] (an NCC)");
  if (wins.size() != s_pred.size())
    throw std::invalid_argument("register_windows: one prediction per window");
  for (const PixelRect& win : wins)
    if (win.cols < 4 || win.rows < 4 || win.c0 < 0 || win.r0 < 0 || win.c0 + win.cols > a.cols() ||
        win.r0 + win.rows > a.rows())
      throw std::invalid_argument("register_window: window must be at least 4x4 and inside tile a");

  std::vector<WindowMatch> out(wins.size());
  const Eigen::Vector2i M = registration_margin_px(opt.search_radius_px, opt.guard_px);
  std::vector<Correlation> corr(wins.size());
  cv::Mat sum;
  double total_w = 0;
  Eigen::Vector2d mean_frac(0, 0);  // mean (k0 − s_pred): where integer shifts sit vs the prior
  for (std::size_t w = 0; w < wins.size(); ++w) {
    out[w].u_a = Eigen::Vector2d(wins[w].c0 + 0.5 * (wins[w].cols - 1),
                                 wins[w].r0 + 0.5 * (wins[w].rows - 1));
    corr[w] = correlate(a, b, wins[w], s_pred[w], M);
    if (!corr[w].in_bounds) {
      out[w].status = WindowStatus::kOutOfBounds;
      continue;
    }
    const double wt = static_cast<double>(wins[w].cols) * wins[w].rows;
    if (sum.empty()) sum = cv::Mat::zeros(corr[w].ncc.size(), CV_32F);
    cv::scaleAdd(corr[w].ncc, wt, sum, sum);
    total_w += wt;
    mean_frac += wt * (corr[w].k0.cast<double>() - s_pred[w]);
  }
  if (total_w == 0) return out;
  sum /= total_w;
  mean_frac /= total_w;

  auto offset_of = [&](int m, int n) {  // shift relative to the prediction
    return Eigen::Vector2d(mean_frac.x() + (n - M.x()), mean_frac.y() + (m - M.y()));
  };
  auto in_window = [&](int m, int n) {
    const Eigen::Vector2d d = offset_of(m, n);
    return std::abs(d.x()) <= opt.search_radius_px.x() + 0.5 &&
           std::abs(d.y()) <= opt.search_radius_px.y() + 0.5;
  };
  // x is clearly a better match than y: by the ratio of their misfits and by an absolute
  // margin (on a lattice, 1 − NCC at lattice-equivalent shifts varies by tens of % with the
  // noise and the content at the window's edges, so a ratio alone is not significant).
  auto clearly_better = [&](double x, double y) {
    return (1.0 - y) >= opt.ambiguity_ratio * (1.0 - x) && x - y >= opt.min_peak_margin;
  };
  // local maxima of an NCC map, inside the window and (if asked) outside it
  auto local_maxima = [&](const cv::Mat& map, std::vector<Peak>& inside,
                          std::vector<Peak>* outside) {
    for (int m = 1; m < map.rows - 1; ++m)
      for (int n = 1; n < map.cols - 1; ++n) {
        if (!is_local_max(map, m, n)) continue;
        const bool in = in_window(m, n);
        if (in || outside) (in ? inside : *outside).push_back(Peak{m, n, map.at<float>(m, n)});
      }
  };
  std::vector<Peak> inside, outside;
  local_maxima(sum, inside, &outside);
  WindowStatus status = WindowStatus::kOk;
  double best_v = -1, second_v = -1, ratio = 0;
  Peak best{0, 0, -1};
  if (inside.empty()) {
    status = WindowStatus::kNoPeak;
  } else {
    const BestPeaks bp = best_and_second(inside);
    best = bp.best;
    best_v = best.v;
    if (bp.second.v > -2) second_v = bp.second.v;
    ratio = second_v > -1 ? (1.0 - second_v) / std::max(1e-9, 1.0 - best_v) : 0.0;
    // Outside the window, lattice-equivalent peaks about as high as the best one are what a
    // periodic surface always shows; the prior excludes them. Only one that is clearly better
    // says the prior does not contain the true match.
    bool beaten_outside = false;
    for (const Peak& q : outside) beaten_outside = beaten_outside || clearly_better(q.v, best.v);
    if (beaten_outside || (second_v > -1 && !clearly_better(best_v, second_v)))
      status = WindowStatus::kAmbiguous;
    else if (best_v < opt.min_peak_ncc)
      status = WindowStatus::kLowQuality;
  }
  // Each window's own peak inside the window, and whether it clearly beats the window's other
  // local maxima: the stitcher compares windows with each other (a relative drift of the two
  // tips during the scan gives windows along the slow axis different shifts, which the summed
  // map would blur into an ambiguous or an averaged peak).
  for (std::size_t w = 0; w < wins.size(); ++w) {
    if (!corr[w].in_bounds) continue;
    std::vector<Peak> peaks;
    local_maxima(corr[w].ncc, peaks, nullptr);
    const auto [own, second] = best_and_second(peaks);
    if (own.v > -2) {
      out[w].own_shift_px =
          Eigen::Vector2d(corr[w].k0.x() + own.n - M.x(), corr[w].k0.y() + own.m - M.y());
      out[w].own_unique =
          own.v >= opt.min_peak_ncc && (second.v <= -2 || clearly_better(own.v, second.v));
    }
  }
  for (std::size_t w = 0; w < wins.size(); ++w) {
    WindowMatch& o = out[w];
    if (!corr[w].in_bounds) continue;
    o.peak_ncc = best_v;
    o.second_ncc = second_v;
    o.peak_ratio = ratio;
    o.status = status;
    if (status != WindowStatus::kOk) continue;
    // this window's own peak next to the common one, then parabola and Lucas–Kanade
    const cv::Mat& nc = corr[w].ncc;
    int bm = best.m, bn = best.n;
    for (int dm = -1; dm <= 1; ++dm)
      for (int dn = -1; dn <= 1; ++dn) {
        const int m = best.m + dm, n = best.n + dn;
        if (m >= 1 && n >= 1 && m < nc.rows - 1 && n < nc.cols - 1 &&
            nc.at<float>(m, n) > nc.at<float>(bm, bn)) {
          bm = m;
          bn = n;
        }
      }
    const Eigen::Vector2d s_int(corr[w].k0.x() + bn - M.x(), corr[w].k0.y() + bm - M.y());
    Eigen::Vector2d s =
        s_int +
        Eigen::Vector2d(
            parabola(nc.at<float>(bm, bn - 1), nc.at<float>(bm, bn), nc.at<float>(bm, bn + 1)),
            parabola(nc.at<float>(bm - 1, bn), nc.at<float>(bm, bn), nc.at<float>(bm + 1, bn)));
    if (!refine_shift(a, b, wins[w], s, s_int, 1.5, opt, o.information, o.lk_iterations)) {
      o.status = WindowStatus::kRefineFailed;
      continue;
    }
    const Eigen::Vector2d d = s - s_pred[w];
    if (std::abs(d.x()) > opt.search_radius_px.x() + 1.0 ||
        std::abs(d.y()) > opt.search_radius_px.y() + 1.0) {
      o.status = WindowStatus::kNoPeak;  // the refined optimum left the allowed window
      continue;
    }
    o.u_b = o.u_a + s;
  }
  return out;
}

WindowMatch register_window(const Image& a, const Image& b, const PixelRect& win,
                            const Eigen::Vector2d& s_pred, const RegistrationOptions& opt) {
  return register_windows(a, b, {win}, {s_pred}, opt).front();
}

}  // namespace stmarray::stitch
