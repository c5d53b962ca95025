// An in-process node (its own thread, its own DDS participant) driven by an orchestrator over a
// loopback domain: announcement, the job sequence, bit-identity with an in-process engine over
// the same tips, rejection of malformed commands with nothing changed, withdraw cancelling a
// scan, duplicate commands, clean stop.

#include "core/dds/node.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <memory>
#include <thread>

#include "core/dds/dds_error.hpp"
#include "core/dds/job_requests.hpp"
#include "core/dds/orchestrator.hpp"
#include "tests/dds/dds_test_support.hpp"
#include "tests/dds/reference_run.hpp"

namespace stmarray::dds {
namespace {

using test::now_s;
using test::test_loopback;

SimulatedChipSpec small_chip() {
  SimulatedChipSpec s;
  s.n_tips_total = 4;
  s.seed = 11;
  s.grid_cols = 2;
  s.pitch_nm = 3.0;
  s.field_nm = 20.0;
  s.initial_gap_nm = 20.0;
  return s;
}

scan::ScanJobSpec small_scan() {
  scan::ScanJobSpec j;
  j.tile_nm = 4.0;
  j.pixels = 16;
  j.lines = 8;
  j.speed_nm_per_s = 200.0;
  j.overlap = 0.25;
  j.line_settle_s = 0.002;
  j.tile_settle_s = 0.01;
  return j;
}

struct Rig {
  explicit Rig(int first, int count, SimulatedChipSpec spec = small_chip()) {
    OrchestratorOptions o;
    o.loopback = test_loopback(0);
    orchestrator = std::make_unique<Orchestrator>(o);
    NodeConfig c;
    c.node_id = "node-a";
    c.chip = spec;
    c.first_tip = first;
    c.n_tips = count;
    c.loopback = test_loopback(1);
    node = std::make_unique<Node>(c);
    node->start();
  }
  std::unique_ptr<Orchestrator> orchestrator;
  std::unique_ptr<Node> node;
};

TEST(Node, AnnouncesItsTipsAndGeometry) {
  Rig rig(2, 2);
  ASSERT_TRUE(rig.orchestrator->wait_for_nodes(1, 10.0));
  const auto rec = rig.orchestrator->node("node-a");
  ASSERT_TRUE(rec.has_value());
  EXPECT_EQ(rec->state, NodeState::alive);
  EXPECT_EQ(rec->info.tip_ids, (std::vector<std::int32_t>{2, 3}));
  ASSERT_EQ(rec->info.tip_positions.size(), 2u);
  // Tips 2 and 3 of a 2-column grid at 3 nm pitch: row 1, columns 0 and 1.
  EXPECT_DOUBLE_EQ(rec->info.tip_positions[0].x_nm, 0.0);
  EXPECT_DOUBLE_EQ(rec->info.tip_positions[0].y_nm, 3.0);
  EXPECT_DOUBLE_EQ(rec->info.tip_positions[1].x_nm, 3.0);
  EXPECT_EQ(rec->info.grid_cols, 2u);
  EXPECT_EQ(rec->info.grid_rows, 2u);
  EXPECT_DOUBLE_EQ(rec->info.sample_rate_hz, 1e5);
  EXPECT_NE(rec->info.software_version.find(" pid "), std::string::npos);
}

// The node hosting tips [2, 4) of a 4-tip array gives the same lines, bit for bit, as one engine
// over tips [2, 4) driven directly, and the same as those tips of a whole-array engine.
TEST(Node, LinesAreBitIdenticalToAnInProcessEngine) {
  Rig rig(2, 2);
  auto& orc = *rig.orchestrator;
  ASSERT_TRUE(orc.wait_for_nodes(1, 10.0));
  const double t0 = now_s();
  auto a = orc.run(approach_request(0.5e-9, 0.0, 60.0), 60.0);
  ASSERT_EQ(a.phase(), JobPhase::done) << a.reason();
  orc.synchronise(30.0);
  auto s = orc.run(switch_over_request(0.2, 0.1, 10.0), 60.0);
  ASSERT_EQ(s.phase(), JobPhase::done) << s.reason();
  orc.synchronise(30.0);
  const scan::ScanJobSpec job = small_scan();
  const std::string id = orc.submit(scan_request(job));
  auto r = orc.wait(id, 60.0);
  ASSERT_EQ(r.phase(), JobPhase::done) << r.reason();
  const double node_s = now_s() - t0;

  const double t1 = now_s();
  test::ReferenceSteps steps;
  steps.settle_s = 0.2;
  steps.average_s = 0.1;
  const auto part = test::run_reference(small_chip(), 2, 2, steps, job);
  const double ref_s = now_s() - t1;
  const auto whole = test::run_reference(small_chip(), 0, 4, steps, job);
  std::printf(
      "[ measure  ] node run %.2f s wall, in-process reference %.2f s; scan %.3f s engine\n",
      node_s, ref_s, part.scan.end_time_s - part.scan.start_time_s);

  const AssemblyCounts c = orc.scan_counts(id);
  EXPECT_EQ(c.added, 2u * 8u * 2u);
  EXPECT_EQ(c.duplicates, 0u);
  EXPECT_EQ(c.complete_tiles, 2);
  for (int k = 0; k < 2; ++k) {
    const auto t = orc.tile(id, 2 + k, 0);
    ASSERT_TRUE(t.has_value());
    const auto& ref = part.scan.tile(k, 0);
    const auto& ref_whole = whole.scan.tile(2 + k, 0);
    EXPECT_EQ(std::memcmp(t->forward.topography_nm.data(), ref.forward.topography_nm.data(),
                          sizeof(float) * ref.forward.topography_nm.size()),
              0)
        << "tip " << 2 + k;
    EXPECT_EQ(std::memcmp(t->backward.didz_A_per_m.data(), ref.backward.didz_A_per_m.data(),
                          sizeof(float) * ref.backward.didz_A_per_m.size()),
              0);
    EXPECT_EQ(std::memcmp(ref_whole.forward.topography_nm.data(), ref.forward.topography_nm.data(),
                          sizeof(float) * ref.forward.topography_nm.size()),
              0);
    EXPECT_EQ(t->nominal_origin_nm, ref.nominal_origin_nm);
    EXPECT_TRUE(ref.valid());
  }
  const auto tel = orc.telemetry("node-a");
  ASSERT_TRUE(tel.has_value());
  EXPECT_EQ(tel->z_nm.size(), 2u);
  EXPECT_EQ(tel->mode[0], static_cast<std::uint8_t>(loop::ZMode::constant_didz));
  EXPECT_GT(orc.telemetry_stats("node-a").received, 10u);
}

// Snapshot of everything a rejected command could have touched.
struct ChipState {
  std::int64_t sample = 0;
  std::vector<int> modes;
  std::vector<double> bias_V, cc_setpoint_A, didz_setpoint_A, ki, frequency_hz, modulation_nm;
  bool operator==(const ChipState&) const = default;
};

ChipState snapshot(Node& node) {
  ChipState s;
  node.inspect([&](const SimulatedChip& chip) {
    const auto& e = chip.engine();
    s.sample = e.sample();
    for (Eigen::Index k = 0; k < e.n_tips(); ++k) {
      s.modes.push_back(static_cast<int>(e.loops().mode(k)));
      s.bias_V.push_back(e.bank().bias_V(k));
      s.cc_setpoint_A.push_back(e.loops().cc_setpoint_A(k));
      s.didz_setpoint_A.push_back(e.loops().didz_setpoint_A(k));
      s.ki.push_back(e.loops().gains(k).didz_ki_V_per_s);
      s.frequency_hz.push_back(e.modulation_frequency_hz(k));
      s.modulation_nm.push_back(e.tip_modulation_nm(k));
    }
  });
  return s;
}

JobCommandMsg raw(const std::string& id, JobKind kind) {
  JobCommandMsg c;
  c.job_id = id;
  c.kind = kind;
  c.target_node_id = "node-a";
  return c;
}

TEST(Node, MalformedCommandsAreRejectedWithAReasonAndChangeNothing) {
  Rig rig(0, 2);
  auto& orc = *rig.orchestrator;
  ASSERT_TRUE(orc.wait_for_nodes(1, 10.0));
  ASSERT_EQ(orc.run(approach_request(), 60.0).phase(), JobPhase::done);
  const ChipState before = snapshot(*rig.node);

  struct Case {
    JobCommandMsg command;
    const char* reason_has;
  };
  std::vector<Case> cases;
  cases.push_back({raw("bad-litho", JobKind::litho), "litho is not supported"});
  {
    JobCommandMsg c = raw("bad-speed", JobKind::scan);
    c.scan = ScanParameters{4.0, 16, 8, -50.0, 0.1, 1, 0};
    cases.push_back({c, "speed_nm_per_s = -50 is out of range"});
  }
  {
    JobCommandMsg c = raw("bad-speed-high", JobKind::scan);
    c.scan = ScanParameters{4.0, 16, 8, 1e9, 0.1, 1, 0};
    cases.push_back({c, "speed_nm_per_s = 1e+09 is out of range"});
  }
  {
    JobCommandMsg c = raw("bad-pixels", JobKind::scan);
    c.scan = ScanParameters{4.0, static_cast<std::uint32_t>(-5), 8, 100.0, 0.1, 1, 0};
    cases.push_back({c, "pixels = -5 is out of range"});
  }
  {
    JobCommandMsg c = raw("bad-tip", JobKind::approach);
    c.target_tips = {1, 99};
    cases.push_back({c, "tip 99 does not exist on node 'node-a'"});
  }
  {
    JobCommandMsg c = raw("bad-key", JobKind::approach);
    c.values = {{"setpoint_A", 1e-9}, {"sped_nm_per_s", 5.0}};
    cases.push_back({c, "unknown parameter 'sped_nm_per_s'"});
  }
  {
    // One bad value among good ones: none of them may be applied.
    JobCommandMsg c = raw("bad-params", JobKind::set_parameters);
    c.values = {{"bias_V", -1.0}, {"didz_ki_V_per_s", 2.0}, {"cc_setpoint_A", 5.0}};
    cases.push_back({c, "cc_setpoint_A = 5 is out of range"});
  }
  {
    JobCommandMsg c = raw("bad-modulation", JobKind::set_parameters);
    c.values = {{"modulation_nm", 3.0}};
    cases.push_back({c, "modulation_nm = 3 is out of range"});
  }
  {
    JobCommandMsg c = raw("bad-field", JobKind::scan);
    c.scan = ScanParameters{50.0, 16, 8, 100.0, 0.1, 1, 0};
    cases.push_back({c, "each tip reaches a field of 20 nm"});
  }
  for (const auto& c : cases) orc.publish_raw(c.command);
  // A job kind outside the IDL enum cannot even be sent: Cyclone refuses to serialise it (the
  // node would reject it too, see NodeJob.UnknownKindIsRejected).
  EXPECT_THROW(orc.publish_raw(raw("bad-kind", static_cast<JobKind>(42))), DdsError);
  for (const auto& c : cases) {
    const auto st = orc.wait_status(c.command.job_id, "node-a", 10.0);
    ASSERT_TRUE(st.has_value()) << c.command.job_id << ": no answer";
    EXPECT_EQ(st->state, JobState::rejected) << c.command.job_id;
    EXPECT_NE(st->reason.find(c.reason_has), std::string::npos)
        << c.command.job_id << ": reason was '" << st->reason << "'";
    EXPECT_DOUBLE_EQ(st->engine_time_s, static_cast<double>(before.sample) / 1e5);
  }
  EXPECT_EQ(snapshot(*rig.node), before);
  EXPECT_EQ(rig.node->counters().jobs_rejected, cases.size());

  // A valid set_parameters does change the node (so the comparison above could fail).
  auto ok = orc.run(set_parameters_request({{"bias_V", -1.0}, {"didz_ki_V_per_s", 0.45}, {"modulation_nm", 0.03}}), 10.0);
  ASSERT_EQ(ok.phase(), JobPhase::done) << ok.reason();
  const ChipState after = snapshot(*rig.node);
  EXPECT_EQ(after.bias_V, (std::vector<double>{-1.0, -1.0}));
  EXPECT_EQ(after.ki, (std::vector<double>{0.45, 0.45}));  // stable: 1.26x the designed gain
  for (double a : after.modulation_nm) EXPECT_NEAR(a, 0.03, 1e-12);
  EXPECT_EQ(after.sample, before.sample);
}

// A set_parameters job whose retune the engine refuses (the tips hold constant current) fails
// with nothing applied: the bias applied before the refusal is put back.
TEST(Node, ARefusedRetuneInSetParametersChangesNothing) {
  Rig rig(0, 2);
  auto& orc = *rig.orchestrator;
  ASSERT_TRUE(orc.wait_for_nodes(1, 10.0));
  ASSERT_EQ(orc.run(approach_request(), 60.0).phase(), JobPhase::done);
  const ChipState before = snapshot(*rig.node);
  auto r = orc.run(set_parameters_request({{"bias_V", -1.0}, {"modulation_frequency_hz", 2500.0}}), 10.0);
  EXPECT_EQ(r.phase(), JobPhase::failed) << r.reason();
  EXPECT_NE(r.reason().find("cannot change its modulation"), std::string::npos) << r.reason();
  const ChipState after = snapshot(*rig.node);
  EXPECT_EQ(after.bias_V, before.bias_V);
  EXPECT_EQ(after.frequency_hz, before.frequency_hz);
  EXPECT_EQ(after.modes, before.modes);
}

TEST(Node, OrchestratorRefusesTipsNoNodeHosts) {
  Rig rig(0, 2);
  auto& orc = *rig.orchestrator;
  ASSERT_TRUE(orc.wait_for_nodes(1, 10.0));
  JobRequest r = approach_request();
  r.tips = {0, 7};
  EXPECT_THROW(orc.submit(r), std::invalid_argument);
  // With an explicit node the tips go as given and the node says why.
  r.nodes = {"node-a"};
  const auto rec = orc.run(r, 10.0);
  EXPECT_EQ(rec.phase(), JobPhase::rejected);
  EXPECT_NE(rec.reason().find("tip 7 does not exist"), std::string::npos) << rec.reason();
}

TEST(Node, WithdrawCancelsARunningScanAndTheQueue) {
  Rig rig(0, 2);
  auto& orc = *rig.orchestrator;
  ASSERT_TRUE(orc.wait_for_nodes(1, 10.0));
  ASSERT_EQ(orc.run(approach_request(), 60.0).phase(), JobPhase::done);
  scan::ScanJobSpec long_scan = small_scan();
  long_scan.lines = 0;              // 16 lines
  long_scan.speed_nm_per_s = 20.0;  // ~6.6 s of engine time
  const std::string scan_id = orc.submit(scan_request(long_scan));
  const std::string queued_id = orc.submit(run_request(0.01));
  // Wait until lines flow, then withdraw.
  const double t0 = now_s();
  while (orc.scan_counts(scan_id).added < 4 && now_s() - t0 < 20.0)
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  const auto w = orc.run(withdraw_request(), 20.0);
  ASSERT_EQ(w.phase(), JobPhase::done) << w.reason();
  const auto s = orc.wait(scan_id, 5.0);
  EXPECT_EQ(s.phase(), JobPhase::failed);
  EXPECT_NE(s.reason().find("cancelled by withdraw"), std::string::npos) << s.reason();
  const auto q = orc.wait(queued_id, 5.0);
  EXPECT_EQ(q.phase(), JobPhase::failed);
  EXPECT_NE(q.reason().find("cancelled by withdraw"), std::string::npos) << q.reason();
  const auto c = orc.scan_counts(scan_id);
  EXPECT_LT(c.added, c.lines_expected);
  EXPECT_FALSE(orc.missing_tiles(scan_id).empty());
  const ChipState st = snapshot(*rig.node);
  for (int m : st.modes) EXPECT_EQ(m, static_cast<int>(loop::ZMode::withdrawn));
}

TEST(Node, ADuplicateCommandIsAnsweredButRunsOnce) {
  Rig rig(0, 2);
  auto& orc = *rig.orchestrator;
  ASSERT_TRUE(orc.wait_for_nodes(1, 10.0));
  JobCommandMsg c = raw("run-once", JobKind::run);
  c.values = {{"duration_s", 0.05}};
  orc.publish_raw(c);
  ASSERT_TRUE(orc.wait_status("run-once", "node-a", 10.0).has_value());
  const std::int64_t after_first = snapshot(*rig.node).sample;
  orc.publish_raw(c);
  orc.publish_raw(c);
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  EXPECT_EQ(snapshot(*rig.node).sample, after_first);
  EXPECT_EQ(after_first, 5000);
  EXPECT_EQ(rig.node->counters().jobs_accepted, 1u);
  EXPECT_EQ(rig.node->counters().commands_seen, 3u);
}

TEST(Node, StopWithdrawsEveryTipAndTheOrchestratorSeesItLeave) {
  Rig rig(0, 2);
  auto& orc = *rig.orchestrator;
  ASSERT_TRUE(orc.wait_for_nodes(1, 10.0));
  ASSERT_EQ(orc.run(approach_request(), 60.0).phase(), JobPhase::done);
  scan::ScanJobSpec long_scan = small_scan();
  long_scan.speed_nm_per_s = 10.0;
  const std::string scan_id = orc.submit(scan_request(long_scan));
  const double t0 = now_s();
  while (orc.scan_counts(scan_id).added < 2 && now_s() - t0 < 20.0)
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  rig.node->request_stop();  // what the SIGTERM handler does
  rig.node->stop();
  ChipState st = snapshot(*rig.node);
  for (int m : st.modes) EXPECT_EQ(m, static_cast<int>(loop::ZMode::withdrawn));
  ASSERT_TRUE(orc.wait_for_node("node-a", NodeState::left, 5.0));
  const auto s = orc.wait(scan_id, 5.0);
  ASSERT_TRUE(s.finished());
  EXPECT_EQ(s.phase(), JobPhase::failed);
  EXPECT_NE(s.reason().find("node shutting down"), std::string::npos) << s.reason();
  const auto bye = orc.status("shutdown", "node-a");
  ASSERT_TRUE(bye.has_value());
  EXPECT_EQ(bye->state, JobState::done);
}

TEST(Node, ANodeRestartedUnderItsIdIsANewIncarnationWithAFreshEngine) {
  Rig rig(0, 2);
  auto& orc = *rig.orchestrator;
  ASSERT_TRUE(orc.wait_for_nodes(1, 10.0));
  ASSERT_EQ(orc.run(run_request(0.02), 10.0).phase(), JobPhase::done);
  EXPECT_EQ(orc.node("node-a")->engine_sample, 2000);
  rig.node->stop();
  ASSERT_TRUE(orc.wait_for_node("node-a", NodeState::left, 5.0));
  EXPECT_THROW(orc.submit(run_request(0.01)), std::invalid_argument);  // nobody to run it
  NodeConfig c = rig.node->config();
  rig.node.reset();
  rig.node = std::make_unique<Node>(c);
  rig.node->start();
  ASSERT_TRUE(orc.wait_for_node("node-a", NodeState::alive, 10.0));
  const auto rec = orc.node("node-a");
  EXPECT_EQ(rec->incarnations, 2);
  EXPECT_EQ(rec->engine_sample, 0);
  const auto r = orc.run(run_request(0.01), 10.0);
  ASSERT_EQ(r.phase(), JobPhase::done) << r.reason();
  EXPECT_EQ(std::llround(r.nodes[0].status.engine_time_s * 1e5), 1000);
}

}  // namespace
}  // namespace stmarray::dds
