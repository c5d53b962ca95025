#include "core/stitch/levelling.hpp"

#include <Eigen/Dense>
#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>
#include <algorithm>
#include <atomic>
#include <cmath>
#include <stdexcept>
#include <thread>

#include "core/stitch/interpolation.hpp"
#include "core/stitch/overlap.hpp"

namespace stmarray::stitch {

namespace {

struct Sample {
  double xi, yi, xj, yj, d;  // tile-frame coordinates (nm) in i and j, difference (nm)
};

std::vector<Sample> overlap_samples(const Tile& a, const TileTransform& ta, const Tile& b,
                                    const TileTransform& tb, int stride, int margin) {
  std::vector<Sample> out;
  const auto rect = overlap_in_a(a, ta, b, tb, margin, Eigen::Vector2d::Constant(margin + 1.0));
  if (!rect) return out;
  const double aci = 0.5 * (a.height_nm.cols() - 1), ari = 0.5 * (a.height_nm.rows() - 1);
  const double bcj = 0.5 * (b.height_nm.cols() - 1), brj = 0.5 * (b.height_nm.rows() - 1);
  out.reserve(static_cast<std::size_t>((rect->cols / stride + 1) * (rect->rows / stride + 1)));
  for (int r = rect->r0; r < rect->r0 + rect->rows; r += stride) {
    for (int c = rect->c0; c < rect->c0 + rect->cols; c += stride) {
      const Eigen::Vector2d ub =
          tb.to_tile(ta.to_mosaic(Eigen::Vector2d(c, r), a.pixel_nm), b.pixel_nm);
      if (!inside_cubic(b.height_nm, ub.x(), ub.y())) continue;
      const double d = a.height_nm(r, c) - sample_cubic(b.height_nm, ub.x(), ub.y());
      if (!std::isfinite(d)) continue;  // no data in a, or in b's cubic support
      out.push_back(Sample{(c - aci) * a.pixel_nm, (r - ari) * a.pixel_nm,
                           (ub.x() - bcj) * b.pixel_nm, (ub.y() - brj) * b.pixel_nm, d});
    }
  }
  return out;
}

double level_of(const TileTransform& t, double x, double y) {
  return t.z_offset_nm + t.slope_x * x + t.slope_y * y;
}

// Huber IRLS weights for a plane fit d ≈ q0 + q1·x + q2·y.
std::vector<double> robust_weights(const std::vector<Sample>& s, double k, int iterations) {
  std::vector<double> w(s.size(), 1.0);
  std::vector<double> absres(s.size());
  for (int it = 0; it < iterations; ++it) {
    Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
    Eigen::Vector3d b = Eigen::Vector3d::Zero();
    for (std::size_t n = 0; n < s.size(); ++n) {
      const Eigen::Vector3d f(1.0, s[n].xi, s[n].yi);
      A += w[n] * f * f.transpose();
      b += w[n] * s[n].d * f;
    }
    const Eigen::Vector3d q = A.ldlt().solve(b);
    for (std::size_t n = 0; n < s.size(); ++n)
      absres[n] = std::abs(s[n].d - q(0) - q(1) * s[n].xi - q(2) * s[n].yi);
    std::vector<double> tmp = absres;
    std::nth_element(tmp.begin(), tmp.begin() + static_cast<std::ptrdiff_t>(tmp.size() / 2),
                     tmp.end());
    const double sigma = std::max(1.4826 * tmp[tmp.size() / 2], 1e-12);
    for (std::size_t n = 0; n < s.size(); ++n)
      w[n] = absres[n] <= k * sigma ? 1.0 : k * sigma / absres[n];
  }
  return w;
}

}  // namespace

LevelResult level_tiles(const std::vector<Tile>& tiles, std::vector<TileTransform>& tr,
                        const std::vector<std::pair<int, int>>& pairs, const LevelOptions& opt) {
  const int n = static_cast<int>(tiles.size());
  if (tr.size() != tiles.size())
    throw std::invalid_argument("level_tiles: need one transform per tile");
  if (opt.stride_px < 1) throw std::invalid_argument("level_tiles: stride_px must be ≥ 1");
  for (const auto& [i, j] : pairs)
    if (i < 0 || j < 0 || i >= n || j >= n || i == j)
      throw std::invalid_argument("level_tiles: pair does not name two different tiles");

  std::vector<std::vector<Sample>> samples(pairs.size());
  std::vector<std::vector<double>> weights(pairs.size());
  std::vector<Eigen::Matrix<double, 6, 6>> A(pairs.size());
  std::vector<Eigen::Matrix<double, 6, 1>> bvec(pairs.size());
  // per pair: samples, robust weights and 6x6 normal equations (independent: two threads)
  auto one_pair = [&](std::size_t q) {
    const auto [i, j] = pairs[q];
    samples[q] =
        overlap_samples(tiles[i], tr[i], tiles[j], tr[j], opt.stride_px, opt.edge_margin_px);
    A[q].setZero();
    bvec[q].setZero();
    if (samples[q].size() < 8) return;
    weights[q] = robust_weights(samples[q], opt.huber_k, opt.irls_iterations);
    for (std::size_t k = 0; k < samples[q].size(); ++k) {
      const Sample& s = samples[q][k];
      Eigen::Matrix<double, 6, 1> f;
      f << 1.0, s.xi, s.yi, -1.0, -s.xj, -s.yj;
      A[q].selfadjointView<Eigen::Upper>().rankUpdate(f, weights[q][k]);
      bvec[q] += weights[q][k] * s.d * f;
    }
    A[q] = A[q].selfadjointView<Eigen::Upper>();
  };
  {
    std::atomic<std::size_t> next{0};
    auto worker = [&] {
      for (std::size_t q = next++; q < pairs.size(); q = next++) one_pair(q);
    };
    const int threads =
        std::max(1, std::min(opt.threads > 0 ? opt.threads : 2,
                             static_cast<int>(std::thread::hardware_concurrency())));
    std::vector<std::thread> pool;
    for (int t = 1; t < threads; ++t) pool.emplace_back(worker);
    worker();
    for (auto& th : pool) th.join();
  }

  const int dim = 3 * n;
  std::vector<Eigen::Triplet<double>> trip;
  Eigen::VectorXd rhs = Eigen::VectorXd::Zero(dim);
  double diag_sum = 0;
  for (std::size_t q = 0; q < pairs.size(); ++q) {
    const int idx[6] = {3 * pairs[q].first,  3 * pairs[q].first + 1,  3 * pairs[q].first + 2,
                        3 * pairs[q].second, 3 * pairs[q].second + 1, 3 * pairs[q].second + 2};
    for (int r = 0; r < 6; ++r) {
      rhs(idx[r]) += bvec[q](r);
      diag_sum += A[q](r, r);
      for (int c = 0; c < 6; ++c) trip.emplace_back(idx[r], idx[c], A[q](r, c));
    }
  }
  const double mean_diag = diag_sum > 0 ? diag_sum / dim : 1.0;
  for (int k = 0; k < dim; ++k) trip.emplace_back(k, k, 1e-9 * mean_diag);
  if (n > 0) trip.emplace_back(0, 0, 1e6 * mean_diag);  // first tile's offset is the reference
  Eigen::SparseMatrix<double> H(dim, dim);
  H.setFromTriplets(trip.begin(), trip.end());
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt(H);
  if (ldlt.info() != Eigen::Success)
    throw std::runtime_error("level_tiles: levelling equations could not be factorised");
  const Eigen::VectorXd x = ldlt.solve(rhs);
  for (int k = 0; k < n; ++k) {
    tr[k].z_offset_nm = x(3 * k);
    tr[k].slope_x = x(3 * k + 1);
    tr[k].slope_y = x(3 * k + 2);
  }

  LevelResult res;
  res.pair_rms_before_nm.assign(pairs.size(), 0.0);
  res.pair_rms_after_nm.assign(pairs.size(), 0.0);
  double total = 0;
  for (std::size_t q = 0; q < pairs.size(); ++q) {
    const auto [i, j] = pairs[q];
    double s0 = 0, s1 = 0;
    for (const Sample& s : samples[q]) {
      const double after = s.d - level_of(tr[i], s.xi, s.yi) + level_of(tr[j], s.xj, s.yj);
      s0 += s.d * s.d;
      s1 += after * after;
    }
    const double m = std::max<std::size_t>(1, samples[q].size());
    res.pair_rms_before_nm[q] = std::sqrt(s0 / m);
    res.pair_rms_after_nm[q] = std::sqrt(s1 / m);
    total += s1;
    res.samples += samples[q].size();
  }
  res.overlap_rms_nm = res.samples ? std::sqrt(total / res.samples) : 0.0;
  return res;
}

double overlap_height_rms_nm(const std::vector<Tile>& tiles, const std::vector<TileTransform>& tr,
                             const std::vector<std::pair<int, int>>& pairs, int stride_px,
                             int edge_margin_px) {
  double total = 0;
  std::size_t count = 0;
  for (const auto& [i, j] : pairs) {
    for (const Sample& s :
         overlap_samples(tiles[i], tr[i], tiles[j], tr[j], stride_px, edge_margin_px)) {
      const double e = s.d - level_of(tr[i], s.xi, s.yi) + level_of(tr[j], s.xj, s.yj);
      total += e * e;
      ++count;
    }
  }
  return count ? std::sqrt(total / count) : 0.0;
}

}  // namespace stmarray::stitch
