// A node process killed with SIGKILL in the middle of a scan: the orchestrator must report it
// lost within its liveliness lease (1 s; detection asserted <= 2 s), fail its part of the job
// with the reason, keep its unfinished tiles missing, and let the other nodes finish. A node
// restarted under the same id then re-runs only the missing tiles, and the tile set ends complete
// with every line exactly once. A node frozen past its lease (SIGSTOP) is lost, and alive again
// once it runs.

#include <gtest/gtest.h>
#include <signal.h>

#include <cstdio>
#include <thread>

#include "tests/integration/integration_support.hpp"

namespace stmarray::dds {
namespace {

using test::now_s;

SimulatedChipSpec chip() {
  SimulatedChipSpec s;
  s.n_tips_total = 6;
  s.grid_cols = 3;
  s.seed = 33;
  s.pitch_nm = 6.0;  // 2 tiles x 3 nm step: seamless
  s.field_nm = 20.0;
  s.initial_gap_nm = 20.0;
  return s;
}

scan::ScanJobSpec slow_scan() {
  scan::ScanJobSpec j;
  j.tile_nm = 6.0;
  j.pixels = 24;
  j.lines = 24;
  j.speed_nm_per_s = 25.0;  // ~47 s of engine time for the 4 tiles: seconds of wall time
  j.overlap = 0.5;
  j.tiles_x = j.tiles_y = 2;
  j.line_settle_s = 0.002;
  j.tile_settle_s = 0.01;
  return j;
}

bool tile_complete(const Orchestrator& orc, const std::string& id, int tip, int m) {
  const auto t = orc.tile(id, tip, m);
  return t && t->complete(24);
}

TEST(NodeLoss, KilledNodeIsLostWithinTheLeaseAndOnlyItsMissingTilesAreRerun) {
  const LoopbackOptions loopback = test::test_loopback(0);
  const SimulatedChipSpec spec = chip();
  OrchestratorOptions oo;
  oo.loopback = loopback;  // liveliness lease: QosOptions default, 1 s
  Orchestrator orc(oo);
  const std::vector<test::NodeSlice> slices = {
      {"node-a", 0, 2}, {"node-b", 2, 2}, {"node-c", 4, 2}};
  auto procs = test::start_nodes(loopback, spec, slices);
  ASSERT_TRUE(orc.wait_for_nodes(3, 20.0));
  test::ReferenceSteps steps;
  steps.settle_s = 0.2;
  steps.average_s = 0.1;
  test::approach_and_switch(orc, steps);

  const scan::ScanJobSpec job = slow_scan();
  const std::string id = orc.submit(scan_request(job));
  // Kill node-b once its tips finished tile 0 and are inside tile 1.
  const double wait_from = now_s();
  while (!(tile_complete(orc, id, 2, 0) && tile_complete(orc, id, 3, 0)) &&
         now_s() - wait_from < 60.0)
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  ASSERT_TRUE(tile_complete(orc, id, 2, 0));
  ASSERT_FALSE(tile_complete(orc, id, 2, 1)) << "node-b finished tile 1 before the kill";
  const double t_kill = now_s();
  procs[1]->signal(SIGKILL);
  EXPECT_EQ(procs[1]->wait_exit(5.0), 128 + SIGKILL);

  ASSERT_TRUE(orc.wait_for_node("node-b", NodeState::lost, 10.0));
  const double detect_s = orc.node("node-b")->changed_at_s - t_kill;
  const JobRecord r = orc.wait(id, 60.0);
  const double finished_s = now_s() - t_kill;
  ASSERT_TRUE(r.finished()) << "the scan hangs on the lost node";
  EXPECT_GT(detect_s, 0.2) << "faster than a lease expiry";
  EXPECT_LE(detect_s, 2.0);
  for (const auto& n : r.nodes) {
    if (n.node_id == "node-b") {
      EXPECT_EQ(n.phase, JobPhase::failed);
      EXPECT_NE(n.reason.find("lost"), std::string::npos) << n.reason;
      EXPECT_NE(n.reason.find("liveliness lease (1 s)"), std::string::npos) << n.reason;
    } else {
      EXPECT_EQ(n.phase, JobPhase::done) << n.node_id << ": " << n.reason;
    }
  }
  const std::vector<TileKey> missing = orc.missing_tiles(id);
  const std::vector<TileKey> expect_missing = {{2, 1}, {2, 2}, {2, 3}, {3, 1}, {3, 2}, {3, 3}};
  EXPECT_EQ(missing, expect_missing);
  EXPECT_THROW(orc.rescan_missing(id), std::runtime_error);  // node-b is not back yet

  // A scan of every tip while node-b is lost: its tips' tiles are laid out, missing, and its
  // part fails with the reason; it had covered the alive tips only, silently.
  {
    scan::ScanJobSpec quick = slow_scan();
    quick.pixels = quick.lines = 8;
    quick.tiles_x = quick.tiles_y = 1;
    quick.speed_nm_per_s = 600.0;
    const JobRecord q = orc.wait(orc.submit(scan_request(quick)), 60.0);
    ASSERT_TRUE(q.finished());
    EXPECT_EQ(q.phase(), JobPhase::failed);
    ASSERT_EQ(q.nodes.size(), 3u);
    for (const auto& n : q.nodes) {
      if (n.node_id == "node-b") {
        EXPECT_EQ(n.phase, JobPhase::failed);
        EXPECT_NE(n.reason.find("not sent"), std::string::npos) << n.reason;
        EXPECT_NE(n.reason.find("lost"), std::string::npos) << n.reason;
      } else {
        EXPECT_EQ(n.phase, JobPhase::done) << n.node_id << ": " << n.reason;
      }
    }
    EXPECT_EQ(orc.missing_tiles(q.job_id), (std::vector<TileKey>{{2, 0}, {3, 0}}));
  }

  // Restart node-b: same id, same tips, a fresh engine; approach it and re-run what is missing.
  const double t_restart = now_s();
  procs[1] = std::make_unique<test::NodeProcess>(test::node_args(loopback, "node-b", spec, 2, 2));
  ASSERT_TRUE(procs[1]->wait_ready(20.0));
  ASSERT_TRUE(orc.wait_for_node("node-b", NodeState::alive, 20.0));
  EXPECT_EQ(orc.node("node-b")->incarnations, 2);
  test::approach_and_switch(orc, steps, {"node-b"});
  const std::string rerun = orc.rescan_missing(id);
  ASSERT_FALSE(rerun.empty());
  const JobRecord rr = orc.wait(rerun, 60.0);
  ASSERT_EQ(rr.phase(), JobPhase::done) << rr.reason();
  ASSERT_EQ(rr.nodes.size(), 1u);
  EXPECT_EQ(rr.nodes[0].node_id, "node-b");
  // Only the 3 missing tiles of the 2 tips: 2 x 3 x 24 lines x 2 directions.
  EXPECT_EQ(rr.nodes[0].status.items_total, 2u * 3u * 24u * 2u);
  EXPECT_EQ(rr.nodes[0].status.items_done, rr.nodes[0].status.items_total);
  const double rerun_s = now_s() - t_restart;

  EXPECT_TRUE(orc.missing_tiles(id).empty());
  const AssemblyCounts c = orc.scan_counts(id);
  EXPECT_EQ(c.complete_tiles, 24);
  EXPECT_EQ(c.duplicates, 0u);
  EXPECT_EQ(c.stale, 0u);
  EXPECT_EQ(c.unexpected, 0u);
  scan::ScanJobSpec check = job;
  for (int tip = 0; tip < 6; ++tip)
    for (int m = 0; m < 4; ++m) {
      const auto t = orc.tile(id, tip, m);
      ASSERT_TRUE(t.has_value());
      EXPECT_EQ(t->forward_lines, 24);
      EXPECT_EQ(t->backward_lines, 24);
      EXPECT_EQ(t->duplicates, 0);
      const bool rerun_tile = (tip == 2 || tip == 3) && m > 0;
      EXPECT_EQ(t->owner_job, rerun_tile ? rerun : id) << "tip " << tip << " tile " << m;
      // Re-run tiles sit where the full grid puts them.
      const Eigen::Vector2d expect =
          Eigen::Vector2d(spec.pitch_nm * (tip % 3), spec.pitch_nm * (tip / 3)) +
          check.tile_origin_nm(m) + Eigen::Vector2d::Constant(0.5 * check.pixel_nm());
      EXPECT_LT((t->nominal_origin_nm - expect).norm(), 1e-9) << "tip " << tip << " tile " << m;
      EXPECT_TRUE(t->forward.topography_nm.allFinite());
    }
  const auto mosaic = stitch::stitch(orc.stitch_tiles(id), test::small_tile_stitch_options());
  EXPECT_GT(mosaic.mosaic_height_nm.size(), 0);
  EXPECT_EQ(mosaic.transforms.size(), 24u);
  std::printf(
      "[ measure  ] lease 1 s: node-b lost %.3f s after SIGKILL; scan job finished %.3f s after "
      "it; restart + approach + re-run of 6 tiles %.2f s\n",
      detect_s, finished_s, rerun_s);
  RecordProperty("detect_ms", static_cast<int>(1e3 * detect_s));
}

TEST(NodeLoss, ANodeFrozenPastItsLeaseIsLostAndAliveAgainOnceItRuns) {
  // SIGSTOP stands for a debugger, a VM pause or an overloaded host. Regaining liveliness
  // brings no new sample, so the node had stayed lost for good while it ran on.
  const LoopbackOptions loopback = test::test_loopback(0);
  OrchestratorOptions oo;
  oo.loopback = loopback;
  Orchestrator orc(oo);
  auto procs = test::start_nodes(loopback, chip(), {{"node-f", 0, 2}});
  ASSERT_TRUE(orc.wait_for_node("node-f", NodeState::alive, 20.0));
  procs[0]->signal(SIGSTOP);
  ASSERT_TRUE(orc.wait_for_node("node-f", NodeState::lost, 10.0));
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  procs[0]->signal(SIGCONT);
  ASSERT_TRUE(orc.wait_for_node("node-f", NodeState::alive, 5.0)) << "it runs, but stays lost";
  const auto rec = orc.node("node-f");
  EXPECT_EQ(rec->incarnations, 1);  // the same node, not a restart
  const JobRecord r = orc.run(run_request(0.01), 20.0);
  EXPECT_EQ(r.phase(), JobPhase::done) << r.reason();
}

}  // namespace
}  // namespace stmarray::dds
