#include "core/stitch/global_solve.hpp"

#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>
#include <algorithm>
#include <array>
#include <cmath>
#include <stdexcept>
#include <string>

namespace stmarray::stitch {

namespace {

using Block8 = Eigen::Matrix<double, 8, 8>;

Eigen::Matrix2d sim_jacobian(const Eigen::Vector2d& u) {
  Eigen::Matrix2d m;
  m << u.x(), -u.y(), u.y(), u.x();
  return m;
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
  for (const SolveTile& t : tiles)
    if (t.tip_index < 0 || t.tip_index >= n_tips || !(t.pixel_nm > 0))
      throw std::invalid_argument("solve_global: tile tip_index outside [0, n_tips) or pixel ≤ 0");
  for (const SolvePair& p : pairs)
    if (p.i < 0 || p.i >= n || p.j < 0 || p.j >= n || p.i == p.j)
      throw std::invalid_argument("solve_global: pair (" + std::to_string(p.i) + ", " +
                                  std::to_string(p.j) + ") does not name two different tiles");

  const int dim = 2 * n + 2 * n_tips;
  auto tip_col = [&](int tip) { return 2 * n + 2 * tip; };

  // Per-pair normal-equation blocks; the system is homogeneous in the measurements (1).
  std::vector<Block8> blocks(pairs.size(), Block8::Zero());
  std::vector<std::array<int, 8>> cols(pairs.size());
  for (std::size_t q = 0; q < pairs.size(); ++q) {
    const SolvePair& p = pairs[q];
    const SolveTile& ti = tiles[p.i];
    const SolveTile& tj = tiles[p.j];
    const double px = 0.5 * (ti.pixel_nm + tj.pixel_nm);
    for (const SolveWindow& w : p.windows) {
      Eigen::Matrix<double, 2, 8> J;
      J << Eigen::Matrix2d::Identity(), -Eigen::Matrix2d::Identity(),
          ti.pixel_nm * sim_jacobian(w.u_i), -tj.pixel_nm * sim_jacobian(w.u_j);
      blocks[q] += J.transpose() * (w.information / (px * px)) * J;
    }
    const int ci = tip_col(ti.tip_index), cj = tip_col(tj.tip_index);
    cols[q] = {2 * p.i, 2 * p.i + 1, 2 * p.j, 2 * p.j + 1, ci, ci + 1, cj, cj + 1};
  }

  const double wt = 1.0 / (opt.prior_sigma_nm * opt.prior_sigma_nm);
  const double ws = 1.0 / (opt.scale_prior_sigma * opt.scale_prior_sigma);
  Eigen::VectorXd rhs0 = Eigen::VectorXd::Zero(dim);
  for (int k = 0; k < n; ++k) rhs0.segment<2>(2 * k) = wt * tiles[k].nominal_nm;
  for (int t = 0; t < n_tips; ++t) rhs0(tip_col(t)) = ws;  // prior (α, β) = (1, 0)
  // Pinned similarity: (α, β) = (1, 0) is known, its columns move to the right-hand side and the
  // tip unknowns keep only their prior (so they solve to exactly (1, 0)).
  const bool pinned = !opt.estimate_similarity;
  const Eigen::Matrix<double, 4, 1> theta0(1.0, 0.0, 1.0, 0.0);
  Eigen::VectorXd rhs = rhs0;

  SolveResult res;
  res.pair_outlier.assign(pairs.size(), false);
  res.pair_residual_px.assign(pairs.size(), 0.0);
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt;
  std::vector<Eigen::Triplet<double>> trip;
  trip.reserve(pairs.size() * 64 + static_cast<std::size_t>(dim));
  Eigen::VectorXd x = Eigen::VectorXd::Zero(dim);
  Eigen::SparseMatrix<double> H(dim, dim);

  for (int round = 0; round < std::max(1, opt.max_rounds); ++round) {
    res.rounds = round + 1;
    trip.clear();
    rhs = rhs0;
    for (int k = 0; k < dim; ++k) trip.emplace_back(k, k, k < 2 * n ? wt : ws);
    for (std::size_t q = 0; q < pairs.size(); ++q) {
      const double on = (pairs[q].active && !res.pair_outlier[q]) ? 1.0 : 0.0;
      if (pinned && on > 0) {
        const Eigen::Matrix<double, 4, 1> f = blocks[q].topRightCorner<4, 4>() * theta0;
        for (int r = 0; r < 4; ++r) rhs(cols[q][r]) -= f(r);
      }
      for (int r = 0; r < 8; ++r)
        for (int c = 0; c < 8; ++c) {  // zeros kept so the sparsity pattern never changes
          const bool tip_part = r >= 4 || c >= 4;
          trip.emplace_back(cols[q][r], cols[q][c],
                            (pinned && tip_part ? 0.0 : on) * blocks[q](r, c));
        }
    }
    H.setFromTriplets(trip.begin(), trip.end());
    if (round == 0) ldlt.analyzePattern(H);
    ldlt.factorize(H);
    if (ldlt.info() != Eigen::Success)
      throw std::runtime_error("solve_global: normal equations could not be factorised");
    x = ldlt.solve(rhs);

    // residuals
    std::vector<double> accepted;
    double sum2 = 0;
    std::size_t n_windows = 0;
    for (std::size_t q = 0; q < pairs.size(); ++q) {
      const SolvePair& p = pairs[q];
      const SolveTile& ti = tiles[p.i];
      const SolveTile& tj = tiles[p.j];
      const double px = 0.5 * (ti.pixel_nm + tj.pixel_nm);
      const Eigen::Vector2d Ti = x.segment<2>(2 * p.i), Tj = x.segment<2>(2 * p.j);
      const Eigen::Vector2d ai = x.segment<2>(tip_col(ti.tip_index));
      const Eigen::Vector2d aj = x.segment<2>(tip_col(tj.tip_index));
      double s2 = 0;
      for (const SolveWindow& w : p.windows) {
        const Eigen::Vector2d r = Ti + ti.pixel_nm * sim_jacobian(w.u_i) * ai - Tj -
                                  tj.pixel_nm * sim_jacobian(w.u_j) * aj;
        s2 += (r / px).squaredNorm();
      }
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
