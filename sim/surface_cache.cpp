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
  const std::uint64_t generation = surface_.occupancy_generation();
  const Eigen::Index n = x_nm.size();
  const auto n_cached = static_cast<Eigen::Index>(windows_.size());
  for (Eigen::Index k = 0; k < n; ++k) {
    const double x = x_nm[k], y = y_nm[k];
    SurfaceSample s;
    if (k < n_cached) {
      Si100Surface::Neighbourhood& w = windows_[static_cast<std::size_t>(k)];
      if (w.generation != generation || !w.contains(x, y)) {
        surface_.build_neighbourhood(x, y, params_.window_half_width_nm, w);
        ++stats_.rebuilds;
      }
      if (w.usable) {
        s = surface_.sample_in(w, x, y);
        ++stats_.cached_samples;
      } else {
        s = surface_.sample(x, y);
        ++stats_.direct_samples;
      }
    } else {
      s = surface_.sample(x, y);
      ++stats_.direct_samples;
    }
    height_nm[k] = s.height_nm;
    barrier_eV[k] = s.barrier_eV;
    conductance_S[k] = s.conductance_S;
  }
}

}  // namespace stmarray::sim
