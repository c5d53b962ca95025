// Three stmarray-node processes host tips [0, 2), [2, 5) and [5, 6) of one 6-tip simulated
// array; the test process is the orchestrator. Approach, switch-over and a 2 x 2-tile scan per
// tip (40 x 40 px tiles of 10 nm) run over loopback DDS, the tiles are assembled from ScanLines and
// stitched. The mosaic must equal, bit for bit, the mosaic of one in-process engine over the whole
// array with the same seeds (same lines, same stitcher, same options): crosstalk is off, so a tip's
// physics depends only on its own seeded streams, and synchronise() makes every node run the same
// samples.

#include <gtest/gtest.h>

#include <cstdio>

#include "tests/integration/integration_support.hpp"

namespace stmarray::dds {
namespace {

using test::now_s;

SimulatedChipSpec six_tip_chip() {
  SimulatedChipSpec s;
  s.n_tips_total = 6;
  s.grid_cols = 3;
  s.seed = 21;
  s.pitch_nm = 10.0;  // = 2 tiles x step (10 nm tiles, overlap 0.5): seamless
  s.field_nm = 20.0;
  s.initial_gap_nm = 20.0;
  // The corrugated lattice: quick to simulate and always tracked. Being strictly periodic, every
  // overlap is ambiguous by one lattice period and the stitcher flags the pairs instead of
  // guessing; the mosaic then rests on the nominal positions, in both runs alike. (On si100 the
  // dimer-row loop crashes on adsorbates at these speeds.)
  return s;
}

scan::ScanJobSpec two_by_two_scan() {
  scan::ScanJobSpec j;
  j.tile_nm = 10.0;
  j.pixels = 40;
  j.lines = 40;
  j.speed_nm_per_s = 300.0;
  j.overlap = 0.5;
  j.tiles_x = j.tiles_y = 2;
  j.line_settle_s = 0.002;
  j.tile_settle_s = 0.01;
  return j;
}

TEST(MultiProcessScan, ThreeNodeProcessesGiveTheInProcessMosaicBitForBit) {
  const LoopbackOptions loopback = test::test_loopback(0);
  const SimulatedChipSpec spec = six_tip_chip();
  OrchestratorOptions oo;
  oo.loopback = loopback;
  Orchestrator orc(oo);
  auto procs =
      test::start_nodes(loopback, spec, {{"node-a", 0, 2}, {"node-b", 2, 3}, {"node-c", 5, 1}});
  ASSERT_TRUE(orc.wait_for_nodes(3, 20.0));

  const double t0 = now_s();
  test::ReferenceSteps steps;
  steps.settle_s = 0.2;
  steps.average_s = 0.1;
  test::approach_and_switch(orc, steps);
  const scan::ScanJobSpec job = two_by_two_scan();
  const std::string id = orc.submit(scan_request(job));
  const JobRecord r = orc.wait(id, 60.0);
  ASSERT_EQ(r.phase(), JobPhase::done) << r.reason();
  const double distributed_s = now_s() - t0;
  for (const auto& n : r.nodes) EXPECT_EQ(n.status.items_done, n.status.items_total) << n.node_id;

  // Every line exactly once: per tip and tile, 40 forward and 40 backward rows, no duplicates.
  const AssemblyCounts c = orc.scan_counts(id);
  EXPECT_EQ(c.total_tiles, 6 * 4);
  EXPECT_EQ(c.complete_tiles, 24);
  EXPECT_EQ(c.added, 6u * 4u * 40u * 2u);
  EXPECT_EQ(c.lines_expected, c.added);
  EXPECT_EQ(c.duplicates, 0u);
  EXPECT_EQ(c.stale, 0u);
  EXPECT_EQ(c.unexpected, 0u);
  EXPECT_EQ(orc.unexpected_lines(), 0u);
  EXPECT_TRUE(orc.missing_tiles(id).empty());
  for (int tip = 0; tip < 6; ++tip)
    for (int m = 0; m < 4; ++m) {
      const auto t = orc.tile(id, tip, m);
      ASSERT_TRUE(t.has_value());
      EXPECT_EQ(t->forward_lines, 40) << "tip " << tip << " tile " << m;
      EXPECT_EQ(t->backward_lines, 40) << "tip " << tip << " tile " << m;
      EXPECT_EQ(t->duplicates, 0);
    }

  // The in-process run with the same seeds.
  const double t1 = now_s();
  const test::ReferenceRun ref = test::run_reference(spec, 0, 6, steps, job);
  const double reference_s = now_s() - t1;
  int tiles_equal = 0;
  for (int tip = 0; tip < 6; ++tip)
    for (int m = 0; m < 4; ++m) {
      const auto t = orc.tile(id, tip, m);
      const auto& rt = ref.scan.tile(tip, m);
      const bool eq = test::same_bits(t->forward.topography_nm, rt.forward.topography_nm) &&
                      test::same_bits(t->backward.topography_nm, rt.backward.topography_nm) &&
                      test::same_bits(t->forward.current_A, rt.forward.current_A) &&
                      test::same_bits(t->forward.didz_raw_A, rt.forward.didz_raw_A) &&
                      test::same_bits(t->backward.didz_A_per_m, rt.backward.didz_A_per_m) &&
                      test::same_bits(t->forward.barrier_eV, rt.forward.barrier_eV) &&
                      t->nominal_origin_nm == rt.nominal_origin_nm &&
                      t->start_time_s == rt.start_time_s;
      tiles_equal += eq ? 1 : 0;
      EXPECT_TRUE(eq) << "tip " << tip << " tile " << m;
    }

  const auto opts = test::small_tile_stitch_options();
  const stitch::StitchResult dist = stitch::stitch(orc.stitch_tiles(id), opts);
  const stitch::StitchResult local = stitch::stitch(test::reference_tiles(ref.scan), opts);
  ASSERT_GT(dist.mosaic_height_nm.size(), 0);
  EXPECT_TRUE(test::same_bits(dist.mosaic_height_nm, local.mosaic_height_nm));
  EXPECT_TRUE(test::same_bits(dist.weight, local.weight));
  ASSERT_EQ(dist.transforms.size(), local.transforms.size());
  for (std::size_t i = 0; i < dist.transforms.size(); ++i) {
    EXPECT_EQ(dist.transforms[i].translation_nm, local.transforms[i].translation_nm);
    EXPECT_EQ(dist.transforms[i].z_offset_nm, local.transforms[i].z_offset_nm);
  }
  std::printf(
      "[ measure  ] 3 node processes: %.2f s wall (approach..scan), reference %.2f s; %d/24 tiles "
      "bit-identical; mosaic %ldx%ld px, %d pairs (%d ok, %d ambiguous, %d no match, %d low "
      "overlap)\n",
      distributed_s, reference_s, tiles_equal, static_cast<long>(dist.mosaic_height_nm.cols()),
      static_cast<long>(dist.mosaic_height_nm.rows()), dist.summary.pairs, dist.summary.ok,
      dist.summary.ambiguous, dist.summary.no_match, dist.summary.low_overlap);
  // Telemetry from every node, batched over its tips.
  for (const auto& [node, n] : std::vector<std::pair<std::string, std::size_t>>{
           {"node-a", 2}, {"node-b", 3}, {"node-c", 1}}) {
    const auto tel = orc.telemetry(node);
    ASSERT_TRUE(tel.has_value()) << node;
    EXPECT_EQ(tel->z_nm.size(), n);
    EXPECT_GT(orc.telemetry_stats(node).received, 10u);
  }
}

}  // namespace
}  // namespace stmarray::dds
