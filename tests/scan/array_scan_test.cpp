// Validation, end to end: a simulated 2 x 2 array with seeded calibration errors (scale,
// rotation, offset, drift, creep) scans two tiles per tip at once. Every tile must agree with
// the surface's ground truth at its true pixel positions, the recorded truth must be the bank's,
// and the job must report its lines and status as the DDS shapes describe.

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <map>
#include <string>
#include <tuple>
#include <vector>

#include "core/scan/scan_runner.hpp"
#include "multiplexer/frequency_planner.hpp"
#include "sim/si100_surface.hpp"
#include "tests/scan/scan_test_support.hpp"

namespace stmarray::scan {
namespace {

using testing::Rig;
using testing::RigOptions;

// Records the bank's true position of every tip at the last sample of every block.
class TruthProbe final : public engine::Observer {
 public:
  explicit TruthProbe(const tips::SimulatedTipBank& bank) : bank_(bank) {}
  void on_block(const engine::ArrayEngine&, std::int64_t sample) override {
    for (Eigen::Index k = 0; k < bank_.n_tips(); ++k)
      last[{sample - 1, k}] = Eigen::Vector2d(bank_.true_x_nm()[k], bank_.true_y_nm()[k]);
  }
  std::map<std::pair<std::int64_t, Eigen::Index>, Eigen::Vector2d> last;  // (sample, tip)

 private:
  const tips::SimulatedTipBank& bank_;
};

sim::Si100Surface::Params staircase() {
  sim::Si100Surface::Params sp;
  sp.seed = 31;
  sp.steps = sim::Si100Surface::Steps::kVicinal;
  sp.terrace_width_nm = 6.0;  // a step or two in every 4 nm tile: positions matter at the nm scale
  sp.sb_meander_nm = 1.0;
  sp.sa_meander_nm = 0.4;
  sp.staircase_direction_rad = 0.5;
  // No dangling bonds or defects: their electronic contrast (half the barrier) would make the
  // di/dz image differ from h by more than the positions do; this test is about positions.
  sp.natural_db_fraction = 0.0;
  sp.defect_density_per_nm2 = 0.0;
  return sp;
}

void run_array(bool shared) {
  auto surface = std::make_shared<sim::Si100Surface>(staircase());
  ScanJobSpec job;
  job.job_id = shared ? "array-shared" : "array-dedicated";
  job.tile_nm = 4.0;
  job.pixels = 32;
  job.lines = 32;
  job.speed_nm_per_s = 10.0;  // step edges (0.3 nm wide) pass at 33 Hz, under the 40 Hz di/dz loop
  job.overlap = 0.15;
  job.tiles_x = 2;
  RigOptions o;
  o.chip.rows = o.chip.cols = 2;
  o.chip.pitch_nm = job.seamless_pitch_nm();  // neighbouring tips' tiles overlap like a tip's own
  o.chip.field_nm = 10.0;
  o.chip.seed = 77;
  o.chip.errors = CalibrationErrorSpread{};  // 0.3 %, 0.2 deg, 3 nm, 0.05 nm/s, 1 % creep
  if (shared) o.topology = mux::ChannelTopology::shared(4, 4);
  Rig r = testing::make_rig(surface, o);
  if (shared) {
    mux::FrequencyPlanRequest req = r.engine->frequency_plan_request();
    req.band_lo_hz = 2000.0;
    req.band_hi_hz = 9000.0;
    r.engine->apply_frequency_plan(mux::plan_frequencies(req));
  }
  testing::engage(r, shared ? std::vector<int>{} : std::vector<int>{0, 1, 2, 3});
  for (Eigen::Index k = 0; k < 4; ++k)
    ASSERT_EQ(r.engine->loops().mode(k), loop::ZMode::constant_didz);

  std::vector<ScanStatus> statuses;
  std::map<std::tuple<int, int, int, int>, int> seen;  // (tip, tile, line, direction)
  ScanRunOptions opt;
  opt.on_status = [&](const ScanStatus& s) { statuses.push_back(s); };
  opt.on_line = [&](const ScanLineRecord& l) {
    ++seen[{l.tip, static_cast<int>(l.tile), static_cast<int>(l.line),
            static_cast<int>(l.direction)}];
    EXPECT_EQ(l.job_id, job.job_id);
    EXPECT_EQ(l.pixels, 32u);
    EXPECT_EQ(l.topography_nm.size(), 32u);
    EXPECT_TRUE(l.valid);
  };
  TruthProbe probe(*r.bank);
  opt.observer = &probe;
  ScanRunner runner(*r.engine, *r.geometry);
  const ScanResult res = runner.run(job, opt);

  // Records and status: one record per tip, tile, line and direction; status as JobStatus.
  EXPECT_EQ(seen.size(), 4u * 2 * 32 * 2);
  for (const auto& [key, n] : seen) EXPECT_EQ(n, 1);
  ASSERT_GE(statuses.size(), 4u);
  EXPECT_EQ(statuses.front().state, JobState::accepted);
  EXPECT_EQ(statuses[1].state, JobState::running);
  EXPECT_EQ(statuses.back().state, JobState::done) << statuses.back().reason;
  EXPECT_EQ(statuses.back().items_done, statuses.back().items_total);
  EXPECT_EQ(statuses.back().items_total, 4u * 2 * 32 * 2);
  EXPECT_EQ(statuses.back().tips_failed, 0u);
  for (std::size_t i = 1; i < statuses.size(); ++i)
    EXPECT_GE(statuses[i].progress, statuses[i - 1].progress);

  // Truth: the recorded pixel positions are the bank's own. A forward pixel's mean position is
  // the midpoint of its first and last samples (the motion is linear over a pixel to ~1e-6 nm),
  // and its first sample lies one scan step past the previous pixel's last one.
  const std::int64_t S = res.samples_per_pixel;
  const double D = job.pixel_nm();
  int checked = 0;
  double worst = 0;
  RasterSchedule sch(res.spec, r.engine->sample_rate_hz(), 0);
  for (const ScanTile& t : res.tiles) {
    const tips::LateralError& e = res.calibration[t.tip].lateral;
    const Eigen::Vector2d step =
        (1.0 + e.scale) * D / S *
        Eigen::Vector2d(std::cos(e.rotation_rad), std::sin(e.rotation_rad));
    for (int line = 0; line < t.lines; line += 7)
      for (int px = 1; px < t.pixels; ++px) {
        const std::int64_t n0 = std::llround(t.start_time_s * r.engine->sample_rate_hz()) +
                                line * sch.line_samples() + px * S;
        const Eigen::Vector2d mid =
            0.5 * (probe.last.at({n0 - 1, t.tip}) + step + probe.last.at({n0 + S - 1, t.tip}));
        worst = std::max(worst, std::hypot(mid.x() - t.truth_forward.x_nm(line, px),
                                           mid.y() - t.truth_forward.y_nm(line, px)));
        ++checked;
      }
  }
  std::printf("%s: %d pixels checked against the bank's true positions; worst distance %.2e nm\n",
              job.job_id.c_str(), checked, worst);
  EXPECT_GT(checked, 1000);
  EXPECT_LT(worst, 1e-5);

  // Images against the surface at the true pixel positions, and at the nominal ones.
  double worst_corr = 1.0, best_nominal = -1.0;
  for (const ScanTile& t : res.tiles) {
    ASSERT_TRUE(t.valid());
    io::Image nominal(t.lines, t.pixels);
    for (int i = 0; i < t.lines; ++i)
      for (int j = 0; j < t.pixels; ++j)
        nominal(i, j) = static_cast<float>(surface
                                               ->sample(t.nominal_origin_nm.x() + j * t.pixel_nm,
                                                        t.nominal_origin_nm.y() + i * t.pixel_nm)
                                               .height_nm);
    for (int d = 0; d < 2; ++d) {
      const io::Image& img = d ? t.backward.topography_nm : t.forward.topography_nm;
      const ScanTruth& tr = d ? t.truth_backward : t.truth_forward;
      const double c_true = testing::correlation(img, tr.height_nm);
      const double c_nominal = testing::correlation(img, nominal);
      const Eigen::Vector2d off = t.true_origin_nm - t.nominal_origin_nm;
      std::printf(
          "%s tip %d tile %d %s: corr with h at true positions %.4f, at nominal %.4f; true - "
          "nominal "
          "origin (%.3f, %.3f) nm\n",
          job.job_id.c_str(), t.tip, t.tile, d ? "bwd" : "fwd", c_true, c_nominal, off.x(),
          off.y());
      worst_corr = std::min(worst_corr, c_true);
      best_nominal = std::max(best_nominal, c_nominal);
      EXPECT_GT(c_true, 0.9);
      EXPECT_GT(c_true, c_nominal);
    }
  }
  ::testing::Test::RecordProperty("worst_true_corr", std::to_string(worst_corr));
  ::testing::Test::RecordProperty("best_nominal_corr", std::to_string(best_nominal));

  // Neighbouring tips' tiles overlap across the pitch: tip 0's right tile and tip 1's left tile.
  const ScanTile &a = res.tile(0, 1), &b = res.tile(1, 0);
  const double nominal_overlap = a.nominal_origin_nm.x() + job.tile_nm - b.nominal_origin_nm.x();
  const double true_overlap =
      a.truth_forward.x_nm(0, 31) + 0.5 * D - (b.truth_forward.x_nm(0, 0) - 0.5 * D);
  std::printf("%s: overlap between tips 0 and 1: nominal %.3f nm, true %.3f nm\n",
              job.job_id.c_str(), nominal_overlap, true_overlap);
  EXPECT_NEAR(nominal_overlap, job.overlap * job.tile_nm, 1e-9);
  EXPECT_NEAR(true_overlap, nominal_overlap, 2 * 3.0 * std::sqrt(2.0) + 0.5);
}

TEST(ArrayScan, DedicatedChannelsTilesMatchTheSurfaceAtTheirTruePositions) { run_array(false); }

TEST(ArrayScan, SharedChannelTilesMatchTheSurfaceAtTheirTruePositions) { run_array(true); }

}  // namespace
}  // namespace stmarray::scan
