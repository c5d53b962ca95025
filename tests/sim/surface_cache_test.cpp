// Si100SurfaceCache: per-tip windows return exactly what direct evaluation returns, follow
// lithography, and fall back to direct sampling near step edges.

#include "sim/surface_cache.hpp"

#include <gtest/gtest.h>

#include <cstdio>
#include <limits>
#include <stdexcept>

#include "sim/lattice_hash.hpp"

namespace stmarray::sim {
namespace {

TEST(Si100SurfaceCache, BitIdenticalToDirectSamplingAlsoAfterLithography) {
  Si100Surface::Params p;
  p.long_wave_fraction = 0.3;
  p.natural_db_fraction = 0.05;
  p.defect_density_per_nm2 = 0.02;
  p.seed = 1234;
  Si100Surface a(p);
  // The per-tip cache returns the same bits as direct evaluation, also after lithography, for
  // tips scanning small rasters across terraces, edges, DBs and defects.
  const int tips = 64;
  Si100SurfaceCache cache(a, {1.0, tips});
  Eigen::ArrayXd x(tips), y(tips), h(tips), phi(tips), sig(tips), h2(tips), phi2(tips), sig2(tips);
  std::uint64_t compared = 0;
  for (int step = 0; step < 6000; ++step) {
    if (step == 3000)
      for (int k = 0; k < tips; ++k) {
        const SiteId id = a.nearest_site(k * 37.0 + 0.3 * 2, -k * 11.0 + 0.2);
        if (a.site_exists(id)) a.depassivate(id);
      }
    for (int k = 0; k < tips; ++k) {
      const double fast = 0.01 * (step % 600), slow = 0.05 * (step / 600);
      x[k] = k * 37.0 + (step / 600 % 2 ? 6.0 - fast : fast);
      y[k] = -k * 11.0 + slow;
    }
    cache.sample_many(x, y, h, phi, sig);
    a.sample_many(x, y, h2, phi2, sig2);
    for (int k = 0; k < tips; ++k) {
      ASSERT_EQ(h[k], h2[k]) << "tip " << k << " step " << step;
      ASSERT_EQ(phi[k], phi2[k]);
      ASSERT_EQ(sig[k], sig2[k]);
      ++compared;
    }
  }
  std::printf("cache: %llu samples compared bit-exact; cached %llu, direct %llu, rebuilds %llu\n",
              static_cast<unsigned long long>(compared),
              static_cast<unsigned long long>(cache.stats().cached_samples),
              static_cast<unsigned long long>(cache.stats().direct_samples),
              static_cast<unsigned long long>(cache.stats().rebuilds));
  EXPECT_GT(cache.stats().cached_samples, compared / 2);
}

TEST(Si100SurfaceCache, RejectsInvalidParameters) {
  const Si100Surface s(Si100Surface::Params{});
  EXPECT_THROW(Si100SurfaceCache(s, {0.0, 4}), std::invalid_argument);
  EXPECT_THROW(Si100SurfaceCache(s, {4.0, 4}), std::invalid_argument);
  EXPECT_THROW(Si100SurfaceCache(s, {1.0, -1}), std::invalid_argument);
}

TEST(Si100SurfaceCache, TipsBeyondCapacityAndNonFiniteCoordinatesAreSampledDirectly) {
  const Si100Surface s(Si100Surface::Params{});
  Si100SurfaceCache cache(s, {1.0, 2});
  Eigen::ArrayXd x(4), y(4), h(4), phi(4), sig(4);
  x << 20.0, 21.0, 22.0, std::numeric_limits<double>::quiet_NaN();  // mid-terrace
  y << 1.0, 2.0, 3.0, 4.0;
  cache.sample_many(x, y, h, phi, sig);
  for (int k = 0; k < 3; ++k) EXPECT_EQ(h[k], s.sample(x[k], y[k]).height_nm);
  EXPECT_EQ(h[3], 0.0);  // outside the domain: the flat base values
  EXPECT_EQ(phi[3], 2.0);
  EXPECT_EQ(cache.stats().cached_samples, 2u);
  EXPECT_EQ(cache.stats().direct_samples, 2u);
}

}  // namespace
}  // namespace stmarray::sim
