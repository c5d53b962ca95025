// A stmarray-node process answers malformed commands with a rejection that says why, and they
// change nothing: the node's engine time stays where it was (every rejection reports it), the
// tips stay engaged (telemetry), and the next valid job runs from exactly that time. SIGTERM
// stops a node cleanly in the middle of a scan: the scan fails with the reason, every tip is
// withdrawn, the node says goodbye and the orchestrator sees it leave (not lost).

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
  s.n_tips_total = 4;
  s.grid_cols = 2;
  s.seed = 44;
  s.pitch_nm = 4.0;
  s.field_nm = 20.0;
  s.initial_gap_nm = 20.0;
  return s;
}

JobCommandMsg command(const std::string& id, JobKind kind) {
  JobCommandMsg c;
  c.job_id = id;
  c.kind = kind;
  c.target_node_id = "node-x";
  return c;
}

TEST(NodeProcessCommands, MalformedCommandsAreRejectedWithAReasonAndChangeNothing) {
  const LoopbackOptions loopback = test::test_loopback(0);
  OrchestratorOptions oo;
  oo.loopback = loopback;
  Orchestrator orc(oo);
  auto procs = test::start_nodes(loopback, chip(), {{"node-x", 2, 2}});
  ASSERT_TRUE(orc.wait_for_nodes(1, 20.0));
  const JobRecord a = orc.run(approach_request(), 60.0);
  ASSERT_EQ(a.phase(), JobPhase::done) << a.reason();
  const double t_before = a.nodes[0].status.engine_time_s;
  ASSERT_GT(t_before, 0.0);

  struct Case {
    JobCommandMsg c;
    const char* why;
  };
  std::vector<Case> cases;
  cases.push_back({command("litho", JobKind::litho), "litho is not supported"});
  {
    auto c = command("speed", JobKind::scan);
    c.scan = ScanParameters{4.0, 16, 8, 2e5, 0.1, 1, 0};
    cases.push_back({c, "speed_nm_per_s = 200000 is out of range, valid (0, 1e5] nm/s"});
  }
  {
    auto c = command("pixels", JobKind::scan);
    c.scan = ScanParameters{4.0, static_cast<std::uint32_t>(-64), 8, 100.0, 0.1, 1, 0};
    cases.push_back({c, "pixels = -64 is out of range, valid [2, 16384]"});
  }
  {
    auto c = command("tips", JobKind::withdraw);
    c.target_tips = {3, 4};
    cases.push_back({c, "tip 4 does not exist on node 'node-x' (it hosts tips [2, 4))"});
  }
  {
    auto c = command("run", JobKind::run);
    c.values = {{"duration_s", 1.0}, {"until_sample", 5.0}};
    cases.push_back({c, "give exactly one of duration_s or until_sample"});
  }
  {
    auto c = command("setpoint", JobKind::set_parameters);
    c.values = {{"cc_setpoint_A", 1e-9}, {"bias_V", 25.0}};  // beyond the bank's +-20 V
    cases.push_back({c, "bias_V = 25 is out of range"});
  }
  const double t_send = now_s();
  for (const auto& k : cases) orc.publish_raw(k.c);
  double worst_answer_s = 0.0;
  for (const auto& k : cases) {
    const auto st = orc.wait_status(k.c.job_id, "node-x", 10.0);
    ASSERT_TRUE(st.has_value()) << k.c.job_id;
    worst_answer_s = std::max(worst_answer_s, now_s() - t_send);
    EXPECT_EQ(st->state, JobState::rejected) << k.c.job_id;
    EXPECT_NE(st->reason.find(k.why), std::string::npos)
        << k.c.job_id << ": '" << st->reason << "'";
    EXPECT_EQ(st->engine_time_s, t_before) << k.c.job_id << " moved the engine";
  }
  // Tips still engaged, engine where it was: the next job starts from exactly t_before.
  const auto tel = orc.telemetry("node-x");
  ASSERT_TRUE(tel.has_value());
  for (auto m : tel->mode) EXPECT_EQ(m, static_cast<std::uint8_t>(loop::ZMode::constant_current));
  const JobRecord r = orc.run(run_request(0.25), 20.0);
  ASSERT_EQ(r.phase(), JobPhase::done) << r.reason();
  EXPECT_EQ(std::llround(r.nodes[0].status.engine_time_s * 1e5),
            std::llround(t_before * 1e5) + 25000);
  std::printf("[ measure  ] %zu malformed commands, all rejected within %.2f ms\n", cases.size(),
              1e3 * worst_answer_s);
}

TEST(NodeProcessCommands, SigtermDuringAScanWithdrawsTipsAndLeavesCleanly) {
  const LoopbackOptions loopback = test::test_loopback(0);
  OrchestratorOptions oo;
  oo.loopback = loopback;
  Orchestrator orc(oo);
  auto procs = test::start_nodes(loopback, chip(), {{"node-x", 0, 2}});
  ASSERT_TRUE(orc.wait_for_nodes(1, 20.0));
  ASSERT_EQ(orc.run(approach_request(), 60.0).phase(), JobPhase::done);
  scan::ScanJobSpec j;
  j.tile_nm = 4.0;
  j.pixels = 16;
  j.lines = 16;
  j.speed_nm_per_s = 5.0;  // minutes of engine time: it will be interrupted
  const std::string id = orc.submit(scan_request(j));
  const double t0 = now_s();
  while (orc.scan_counts(id).added < 2 && now_s() - t0 < 30.0)
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  ASSERT_GE(orc.scan_counts(id).added, 2u);
  const double t_term = now_s();
  procs[0]->signal(SIGTERM);
  EXPECT_EQ(procs[0]->wait_exit(10.0), 0);
  const double exit_s = now_s() - t_term;
  ASSERT_TRUE(orc.wait_for_node("node-x", NodeState::left, 5.0));
  const JobRecord r = orc.wait(id, 5.0);
  ASSERT_TRUE(r.finished());
  EXPECT_EQ(r.phase(), JobPhase::failed);
  EXPECT_NE(r.reason().find("cancelled: node shutting down"), std::string::npos) << r.reason();
  const auto bye = orc.status(kShutdownJobId, "node-x");
  ASSERT_TRUE(bye.has_value());
  EXPECT_EQ(bye->state, JobState::done);
  EXPECT_NE(bye->reason.find("every tip withdrawn"), std::string::npos);
  const auto tel = orc.telemetry("node-x");
  ASSERT_TRUE(tel.has_value());
  for (auto m : tel->mode) EXPECT_EQ(m, static_cast<std::uint8_t>(loop::ZMode::withdrawn));
  EXPECT_NE(orc.node("node-x")->reason.find("clean shutdown"), std::string::npos);
  std::printf("[ measure  ] SIGTERM to exit %.3f s; node left, scan failed with the reason\n",
              exit_s);
}

}  // namespace
}  // namespace stmarray::dds
