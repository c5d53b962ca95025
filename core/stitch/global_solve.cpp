#include "core/stitch/global_solve.hpp"

#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace stmarray::stitch {

namespace {

using Block8 = Eigen::Matrix<double, 8, 8>;
using Vector8 = Eigen::Matrix<double, 8, 1>;
using Jacobian = Eigen::Matrix<double, 2, 8>;

// A(v) of (1): multiplication by the complex number v.x + i·v.y.
Eigen::Matrix2d complex_mul(const Eigen::Vector2d& v) {
  Eigen::Matrix2d m;
  m << v.x(), -v.y(), v.y(), v.x();
  return m;
}

// Residual (2) of one window, px of tile j, and (if J is given) its Jacobian in
// (T_i, T_j, a_i, a_j).
Eigen::Vector2d window_residual(const SolveWindow& w, const SolveTile& ti, const SolveTile& tj,
                                const Eigen::Vector2d& Ti, const Eigen::Vector2d& Tj,
                                const Eigen::Vector2d& ai, const Eigen::Vector2d& aj, Jacobian* J) {
  const Eigen::Vector2d q = Ti - Tj + ti.pixel_nm * complex_mul(ai) * w.u_i;  // nm from T_j
  const Eigen::Matrix2d inv_aj = complex_mul(Eigen::Vector2d(aj.x(), -aj.y()) / aj.squaredNorm());
  const Eigen::Vector2d predicted = inv_aj * q / tj.pixel_nm;  // u_i's place in tile j, px
  if (J) {
    // d(q/a_j)/da_j = −(q/a_j)/a_j: the prediction enters, never the measured (noisy) u_j
    const Eigen::Matrix2d d_q = inv_aj / tj.pixel_nm;
    *J << d_q, -d_q, ti.pixel_nm * d_q * complex_mul(w.u_i), -inv_aj * complex_mul(predicted);
  }
  return predicted - w.u_j;
}

double median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  const std::size_t mid = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(mid), v.end());
  return v[mid];
}

}  // namespace

SolveResult solve_global(const std::vector<SolveTile>& tiles, int n_tips,
                         const std::vector<SolvePair>& pairs, const SolveOptions& opt) {
  const int n = static_cast<int>(tiles.size());
  if (n_tips <= 0) throw std::invalid_argument("solve_global: n_tips must be ≥ 1");
  if (!(opt.prior_sigma_nm > 0) || !(opt.scale_prior_sigma > 0))
    throw std::invalid_argument("solve_global: prior sigmas must be > 0");
  if (opt.max_gauss_newton_steps < 1)
    throw std::invalid_argument("solve_global: max_gauss_newton_steps must be ≥ 1");
  for (const SolveTile& t : tiles)
    if (t.tip_index < 0 || t.tip_index >= n_tips || !(t.pixel_nm > 0))
      throw std::invalid_argument("solve_global: tile tip_index outside [0, n_tips) or pixel ≤ 0");
  for (const SolvePair& p : pairs)
    if (p.i < 0 || p.i >= n || p.j < 0 || p.j >= n || p.i == p.j)
      throw std::invalid_argument("solve_global: pair (" + std::to_string(p.i) + ", " +
                                  std::to_string(p.j) + ") does not name two different tiles");

  const int dim = 2 * n + 2 * n_tips;
  auto tip_col = [&](int tip) { return 2 * n + 2 * tip; };
  std::vector<std::array<int, 8>> cols(pairs.size());
  for (std::size_t q = 0; q < pairs.size(); ++q) {
    const SolvePair& p = pairs[q];
    const int ci = tip_col(tiles[p.i].tip_index), cj = tip_col(tiles[p.j].tip_index);
    cols[q] = {2 * p.i, 2 * p.i + 1, 2 * p.j, 2 * p.j + 1, ci, ci + 1, cj, cj + 1};
  }

  const double wt = 1.0 / (opt.prior_sigma_nm * opt.prior_sigma_nm);
  const double ws = 1.0 / (opt.scale_prior_sigma * opt.scale_prior_sigma);
  Eigen::VectorXd prior(dim);
  for (int k = 0; k < n; ++k) prior.segment<2>(2 * k) = tiles[k].nominal_nm;
  for (int t = 0; t < n_tips; ++t) prior.segment<2>(tip_col(t)) = Eigen::Vector2d(1.0, 0.0);
  // Pinned similarity: a = (1, 0) is known; the tip unknowns keep only their prior, with which
  // they start and stay, and (2) is linear in the translations.
  const bool pinned = !opt.estimate_similarity;
  // A step below this moves no tile by more than ~1e-6 px (scale × a 1000 px lever).
  constexpr double kStepTolerancePx = 1e-6, kStepToleranceScale = 1e-9;

  SolveResult res;
  res.pair_outlier.assign(pairs.size(), false);
  res.pair_residual_px.assign(pairs.size(), 0.0);
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt;
  std::vector<Eigen::Triplet<double>> trip;
  trip.reserve(pairs.size() * 64 + static_cast<std::size_t>(dim));
  Eigen::VectorXd x = prior;  // each round starts from the previous round's solution
  Eigen::VectorXd grad(dim);
  Eigen::SparseMatrix<double> H(dim, dim);
  bool analysed = false;

  for (int round = 0; round < std::max(1, opt.max_rounds); ++round) {
    res.rounds = round + 1;
    // Gauss–Newton. The factorisation dominates the cost (the tips' columns fill it in), so it
    // is kept while the steps contract fast: the Jacobian moves with a by ~|a − 1| per unit, and
    // the gradient, evaluated afresh every step, still decides where the iteration stops.
    bool factorised = false;
    double last_move_px = std::numeric_limits<double>::infinity();
    for (int step = 0; step < opt.max_gauss_newton_steps; ++step) {
      ++res.gauss_newton_steps;
      const bool refactor = !factorised;
      trip.clear();
      for (int k = 0; k < dim; ++k) {  // the priors
        const double w = k < 2 * n ? wt : ws;
        if (refactor) trip.emplace_back(k, k, w);
        grad(k) = w * (x(k) - prior(k));
      }
      for (std::size_t q = 0; q < pairs.size(); ++q) {
        const SolvePair& p = pairs[q];
        Block8 block = Block8::Zero();
        Vector8 g = Vector8::Zero();
        if (p.active && !res.pair_outlier[q]) {
          const SolveTile& ti = tiles[p.i];
          const SolveTile& tj = tiles[p.j];
          Jacobian J;
          for (const SolveWindow& w : p.windows) {
            const Eigen::Vector2d r =
                window_residual(w, ti, tj, x.segment<2>(2 * p.i), x.segment<2>(2 * p.j),
                                x.segment<2>(cols[q][4]), x.segment<2>(cols[q][6]), &J);
            const Eigen::Matrix<double, 8, 2> JtW = J.transpose() * w.information;
            if (refactor) block += JtW * J;
            g += JtW * r;
          }
          if (pinned) {
            block.rightCols<4>().setZero();
            block.bottomRows<4>().setZero();
            g.tail<4>().setZero();
          }
        }
        for (int r = 0; r < 8; ++r) {
          grad(cols[q][r]) += g(r);
          if (refactor)
            for (int c = 0; c < 8; ++c)  // zeros kept so the sparsity pattern never changes
              trip.emplace_back(cols[q][r], cols[q][c], block(r, c));
        }
      }
      if (refactor) {
        H.setFromTriplets(trip.begin(), trip.end());
        if (!analysed) {
          ldlt.analyzePattern(H);
          analysed = true;
        }
        ldlt.factorize(H);
        if (ldlt.info() != Eigen::Success)
          throw std::runtime_error("solve_global: normal equations could not be factorised");
        factorised = true;
      }
      const Eigen::VectorXd dx = ldlt.solve(grad);
      x -= dx;
      if (!x.allFinite())
        throw std::runtime_error("solve_global: Gauss–Newton diverged (non-finite solution)");
      double move_px = 0;
      for (int k = 0; k < n; ++k)
        move_px = std::max(move_px, dx.segment<2>(2 * k).norm() / tiles[k].pixel_nm);
      const double move_scale = dx.tail(2 * n_tips).cwiseAbs().maxCoeff();
      if (pinned || (move_px < kStepTolerancePx && move_scale < kStepToleranceScale)) break;
      if (move_px > 0.25 * last_move_px) factorised = false;  // slow: a fresh Jacobian next
      last_move_px = move_px;
    }

    // residuals
    std::vector<double> accepted;
    double sum2 = 0;
    std::size_t n_windows = 0;
    for (std::size_t q = 0; q < pairs.size(); ++q) {
      const SolvePair& p = pairs[q];
      double s2 = 0;
      for (const SolveWindow& w : p.windows)
        s2 +=
            window_residual(w, tiles[p.i], tiles[p.j], x.segment<2>(2 * p.i), x.segment<2>(2 * p.j),
                            x.segment<2>(cols[q][4]), x.segment<2>(cols[q][6]), nullptr)
                .squaredNorm();
      res.pair_residual_px[q] = p.windows.empty() ? 0.0 : std::sqrt(s2 / p.windows.size());
      if (p.active && !res.pair_outlier[q] && !p.windows.empty()) {
        accepted.push_back(res.pair_residual_px[q]);
        sum2 += s2;
        n_windows += p.windows.size();
      }
    }
    res.residual_rms_px = n_windows ? std::sqrt(sum2 / n_windows) : 0.0;
    if (accepted.size() < 3) break;
    const double med = median(accepted);
    std::vector<double> dev(accepted.size());
    for (std::size_t k = 0; k < accepted.size(); ++k) dev[k] = std::abs(accepted[k] - med);
    const double tau = std::max(med + opt.outlier_k * 1.4826 * median(dev), opt.min_outlier_px);
    std::vector<std::size_t> cand;
    for (std::size_t q = 0; q < pairs.size(); ++q)
      if (pairs[q].active && !res.pair_outlier[q] && res.pair_residual_px[q] > tau)
        cand.push_back(q);
    if (cand.empty()) break;
    std::sort(cand.begin(), cand.end(), [&](std::size_t a, std::size_t b) {
      return res.pair_residual_px[a] > res.pair_residual_px[b];
    });
    std::vector<bool> touched(static_cast<std::size_t>(n), false);
    for (std::size_t q : cand) {
      if (touched[pairs[q].i] || touched[pairs[q].j]) continue;
      res.pair_outlier[q] = true;
      touched[pairs[q].i] = touched[pairs[q].j] = true;
    }
  }

  res.translation_nm.resize(n);
  for (int k = 0; k < n; ++k) res.translation_nm[k] = x.segment<2>(2 * k);
  res.scale.resize(n_tips);
  res.rotation_rad.resize(n_tips);
  for (int t = 0; t < n_tips; ++t) {
    const double a = x(tip_col(t)), b = x(tip_col(t) + 1);
    res.scale[t] = std::hypot(a, b);
    res.rotation_rad[t] = std::atan2(b, a);
  }
  res.tile_connected.assign(static_cast<std::size_t>(n), false);
  for (std::size_t q = 0; q < pairs.size(); ++q)
    if (pairs[q].active && !res.pair_outlier[q] && !pairs[q].windows.empty())
      res.tile_connected[pairs[q].i] = res.tile_connected[pairs[q].j] = true;
  return res;
}

}  // namespace stmarray::stitch
