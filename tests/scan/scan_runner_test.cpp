// ScanRunner end to end on a small simulated chip: records, status, validity, ground truth.

#include "core/scan/scan_runner.hpp"

#include <gtest/gtest.h>

#include <chrono>
#include <cstdio>

#include "sim/si100_surface.hpp"
#include "tests/scan/scan_test_support.hpp"

namespace stmarray::scan {
namespace {

using testing::Rig;
using testing::RigOptions;

TEST(ScanRunner, Smoke) {
  sim::Si100Surface::Params sp;
  sp.steps = sim::Si100Surface::Steps::kNone;
  auto surface = std::make_shared<sim::Si100Surface>(sp);
  RigOptions o;
  Rig r = testing::make_rig(surface, o);
  auto t0 = std::chrono::steady_clock::now();
  testing::engage(r, {0});
  auto t1 = std::chrono::steady_clock::now();
  ScanJobSpec job;
  job.tile_nm = 2.0;
  job.pixels = 16;
  job.lines = 8;
  job.speed_nm_per_s = 10.0;
  ScanRunner runner(*r.engine, *r.geometry);
  int lines = 0;
  ScanRunOptions opt;
  opt.on_line = [&](const ScanLineRecord&) { ++lines; };
  ScanResult res = runner.run(job, opt);
  auto t2 = std::chrono::steady_clock::now();
  std::printf("engage %.2f s wall (%.3f s sim); scan %.2f s wall for %.3f s sim; %d lines\n",
              std::chrono::duration<double>(t1 - t0).count(), res.start_time_s,
              std::chrono::duration<double>(t2 - t1).count(), res.end_time_s - res.start_time_s, lines);
  EXPECT_EQ(lines, 16);
  const ScanTile& t = res.tiles[0];
  std::printf("corr %.3f\n", testing::correlation(t.forward.topography_nm, t.truth_forward.height_nm));
}

}  // namespace
}  // namespace stmarray::scan
