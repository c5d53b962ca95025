#include "sim/surface_cache.hpp"

#include <stdexcept>
#include <string>

namespace stmarray::sim {

Si100SurfaceCache::Si100SurfaceCache(const Si100Surface& surface, const Params& params)
    : surface_(surface), params_(params) {
  if (!(params.window_half_width_nm > 0 && params.window_half_width_nm <= 3))
    throw std::invalid_argument("Si100SurfaceCache: window_half_width_nm must be in (0, 3], got " +
                                std::to_string(params.window_half_width_nm));
  if (params.max_tips < 0 || params.max_tips > (1 << 20))
    throw std::invalid_argument("Si100SurfaceCache: max_tips must be in [0, 2^20], got " +
                                std::to_string(params.max_tips));
  windows_.resize(static_cast<std::size_t>(params.max_tips));
}

SurfaceSample Si100SurfaceCache::sample(double x_nm, double y_nm) const noexcept {
  return surface_.sample(x_nm, y_nm);
}

void Si100SurfaceCache::invalidate() noexcept {
  for (auto& w : windows_) {
    w.x_lo_nm = 0.0;
    w.x_hi_nm = -1.0;
  }
}

void Si100SurfaceCache::sample_many(const Eigen::ArrayXd& x_nm, const Eigen::ArrayXd& y_nm,
                                    Eigen::ArrayXd& height_nm, Eigen::ArrayXd& barrier_eV,
                                    Eigen::ArrayXd& conductance_S) const noexcept {
  sample_range(x_nm, y_nm, height_nm, barrier_eV, conductance_S, 0, x_nm.size());
}

void Si100SurfaceCache::sample_range(const Eigen::ArrayXd& x_nm, const Eigen::ArrayXd& y_nm,
                                     Eigen::ArrayXd& height_nm, Eigen::ArrayXd& barrier_eV,
                                     Eigen::ArrayXd& conductance_S, Eigen::Index begin,
                                     Eigen::Index end) const noexcept {
  const std::uint64_t generation = surface_.occupancy_generation();
  const auto n_cached = static_cast<Eigen::Index>(windows_.size());
  std::uint64_t cached = 0, direct = 0, rebuilds = 0;
  for (Eigen::Index k = begin; k < end; ++k) {
    const double x = x_nm[k], y = y_nm[k];
    SurfaceSample s;
    if (k < n_cached) {
      Si100Surface::Neighbourhood& w = windows_[static_cast<std::size_t>(k)];
      if (w.generation != generation || !w.contains(x, y)) {
        surface_.build_neighbourhood(x, y, params_.window_half_width_nm, w);
        ++rebuilds;
      }
      if (w.usable) {
        s = surface_.sample_in(w, x, y);
        ++cached;
      } else {
        s = surface_.sample(x, y);
        ++direct;
      }
    } else {
      s = surface_.sample(x, y);
      ++direct;
    }
    height_nm[k] = s.height_nm;
    barrier_eV[k] = s.barrier_eV;
    conductance_S[k] = s.conductance_S;
  }
  stats_.cached.fetch_add(cached, std::memory_order_relaxed);
  stats_.direct.fetch_add(direct, std::memory_order_relaxed);
  stats_.rebuilds.fetch_add(rebuilds, std::memory_order_relaxed);
}

Si100SurfaceCache::Stats Si100SurfaceCache::stats() const noexcept {
  Stats s;
  s.cached_samples = stats_.cached.load(std::memory_order_relaxed);
  s.direct_samples = stats_.direct.load(std::memory_order_relaxed);
  s.rebuilds = stats_.rebuilds.load(std::memory_order_relaxed);
  return s;
}

}  // namespace stmarray::sim
