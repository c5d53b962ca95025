#pragma once
// Per-tip cache of the sparse features of a Si100Surface around where each tip actually is.
//
//   sample_many(x, y) per engine sample, tip k = array index k:
//     tip k inside its window and occupancy unchanged  ->  Si100Surface::sample_in(window_k, ...)
//                                                         (lattice + cached DB/defect list)
//     otherwise                                        ->  rebuild window_k centred on the tip
//     window near a step edge or over capacity         ->  Si100Surface::sample (direct)
//
// Results equal Si100Surface::sample() bit for bit; the cache only skips the per-sample hashing
// of dangling-bond blocks and defect cells, the block-map lookups and the step-edge (meander)
// evaluation. Memory is ~4.4 kB per tip, independent of the scanned area, so a 1024-tip chip
// with tips 100 um apart costs ~4.5 MB. A window is rebuilt when its tip leaves it (a 1 nm
// half-width window at 100 nm/s lasts >= 1000 samples at 100 kHz) or when lithography changes
// the surface's occupancy_generation().
//
// Why not a dense field grid: refilling a grid window costs (points per window) x (direct cost),
// which exceeds the direct cost of all the samples a scanning tip takes inside the window unless
// the tip dwells; and a bilinear grid fine enough for pm accuracy on a 0.384 nm lattice is
// ~0.01 nm, i.e. 10^4 points per nm^2 per field.
//
// sample_many() and sample_range() mutate the windows (mutable state behind a const interface,
// as the Surface contract requires), tip k's window only: concurrent sample_range() calls on
// disjoint tip ranges are safe (the statistics are atomic), anything else on one cache is not.
// sample() is stateless and forwards to the surface.

#include <atomic>
#include <cstdint>
#include <vector>

#include "sim/si100_surface.hpp"
#include "sim/surface.hpp"

namespace stmarray::sim {

class Si100SurfaceCache final : public Surface {
 public:
  struct Params {
    double window_half_width_nm = 1.0;  // (0, 3]
    int max_tips = 1024;                // tips beyond this index are sampled directly
  };
  struct Stats {
    std::uint64_t cached_samples = 0;
    std::uint64_t direct_samples = 0;
    std::uint64_t rebuilds = 0;
  };

  // The surface must outlive the cache.
  Si100SurfaceCache(const Si100Surface& surface, const Params& params);

  SurfaceSample sample(double x_nm, double y_nm) const noexcept override;
  void sample_many(const Eigen::ArrayXd& x_nm, const Eigen::ArrayXd& y_nm,
                   Eigen::ArrayXd& height_nm, Eigen::ArrayXd& barrier_eV,
                   Eigen::ArrayXd& conductance_S) const noexcept override;

  void sample_range(const Eigen::ArrayXd& x_nm, const Eigen::ArrayXd& y_nm,
                    Eigen::ArrayXd& height_nm, Eigen::ArrayXd& barrier_eV,
                    Eigen::ArrayXd& conductance_S, Eigen::Index begin,
                    Eigen::Index end) const noexcept override;

  void invalidate() noexcept;
  Stats stats() const noexcept;
  const Params& params() const noexcept { return params_; }

 private:
  const Si100Surface& surface_;
  Params params_;
  mutable std::vector<Si100Surface::Neighbourhood> windows_;
  struct AtomicStats {
    std::atomic<std::uint64_t> cached{0}, direct{0}, rebuilds{0};
  };
  mutable AtomicStats stats_;
};

}  // namespace stmarray::sim
