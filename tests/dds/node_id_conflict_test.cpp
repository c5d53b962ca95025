// Two nodes started under one node_id: commands go out by node id, so both would take every
// job. The orchestrator flags the id as in conflict (whichever of them it heard first, and
// whether it joined before or after them), sends it nothing, and takes the one left as the
// id's node once the other is gone.

#include <gtest/gtest.h>

#include <chrono>
#include <memory>
#include <stdexcept>
#include <string>
#include <thread>

#include "core/dds/job_requests.hpp"
#include "core/dds/node.hpp"
#include "core/dds/orchestrator.hpp"
#include "tests/dds/dds_test_support.hpp"

namespace stmarray::dds {
namespace {

using test::test_loopback;

SimulatedChipSpec chip() {
  SimulatedChipSpec s;
  s.n_tips_total = 4;
  s.seed = 5;
  s.grid_cols = 2;
  s.pitch_nm = 3.0;
  s.field_nm = 20.0;
  s.initial_gap_nm = 20.0;
  return s;
}

std::unique_ptr<Node> start_node(const std::string& id, int first_tip, std::uint32_t local) {
  NodeConfig c;
  c.node_id = id;
  c.chip = chip();
  c.first_tip = first_tip;
  c.n_tips = 2;
  c.loopback = test_loopback(local);
  auto n = std::make_unique<Node>(c);
  n->start();
  return n;
}

std::unique_ptr<Orchestrator> start_orchestrator() {
  OrchestratorOptions o;
  o.loopback = test_loopback(0);
  return std::make_unique<Orchestrator>(o);
}

bool contains(const std::string& s, const std::string& part) {
  return s.find(part) != std::string::npos;
}

void expect_conflict_then_recovery(Orchestrator& orc, std::unique_ptr<Node>& first,
                                   std::unique_ptr<Node>& second) {
  ASSERT_TRUE(orc.wait_for_node("node-x", NodeState::conflict, 10.0))
      << "two nodes under one id were taken for one";
  const auto rec = orc.node("node-x");
  ASSERT_TRUE(rec.has_value());
  EXPECT_EQ(rec->announcers.size(), 2u);
  EXPECT_TRUE(contains(rec->reason, "announced by 2 nodes")) << rec->reason;
  EXPECT_TRUE(contains(rec->reason, "--node-id")) << rec->reason;
  EXPECT_FALSE(orc.wait_for_nodes(1, 0.2)) << "an id in conflict counts as alive";

  try {
    (void)orc.submit(run_request(0.01));
    ADD_FAILURE() << "a job went to an id in conflict";
  } catch (const std::invalid_argument& e) {
    EXPECT_TRUE(contains(e.what(), "no alive node")) << e.what();
  }
  JobRequest named = run_request(0.01);
  named.nodes = {"node-x"};
  try {
    (void)orc.submit(named);
    ADD_FAILURE() << "a job went to an id in conflict";
  } catch (const std::invalid_argument& e) {
    EXPECT_TRUE(contains(e.what(), "announced by 2 nodes")) << e.what();
  }
  EXPECT_FALSE(orc.node_of_tip(0).has_value());
  EXPECT_FALSE(orc.node_of_tip(2).has_value());

  // The first one stops: the second is node-x now, with its own tips.
  const std::vector<std::int32_t> kept = second->info().tip_ids;
  first->stop();
  first.reset();
  ASSERT_TRUE(orc.wait_for_node("node-x", NodeState::alive, 10.0));
  const auto after = orc.node("node-x");
  EXPECT_EQ(after->info.tip_ids, kept);
  EXPECT_EQ(after->announcers.size(), 1u);
  const JobRecord r = orc.run(run_request(0.01), 10.0);
  ASSERT_EQ(r.phase(), JobPhase::done) << r.reason();
  ASSERT_EQ(r.nodes.size(), 1u);

  second->stop();
  ASSERT_TRUE(orc.wait_for_node("node-x", NodeState::left, 10.0));
}

TEST(NodeIdConflict, TwoNodesUnderOneIdAreFlaggedWhenTheOrchestratorCameFirst) {
  auto orc = start_orchestrator();
  auto a = start_node("node-x", 0, 1);
  ASSERT_TRUE(orc->wait_for_node("node-x", NodeState::alive, 10.0));
  auto b = start_node("node-x", 2, 2);
  expect_conflict_then_recovery(*orc, a, b);
}

TEST(NodeIdConflict, TwoNodesUnderOneIdAreFlaggedWhenTheOrchestratorJoinedLate) {
  // Both announcements are historical samples of one instance: a reader kept to one sample per
  // instance had merged them and never seen the second node.
  auto a = start_node("node-x", 0, 1);
  auto b = start_node("node-x", 2, 2);
  auto orc = start_orchestrator();
  expect_conflict_then_recovery(*orc, b, a);
}

TEST(NodeIdConflict, ARunningJobFailsWhenASecondNodeTakesItsId) {
  auto orc = start_orchestrator();
  auto a = start_node("node-x", 0, 1);
  ASSERT_TRUE(orc->wait_for_node("node-x", NodeState::alive, 10.0));
  const std::string id = orc->submit(run_request(5.0));
  auto b = start_node("node-x", 2, 2);
  const JobRecord r = orc->wait(id, 10.0);
  ASSERT_TRUE(r.finished());
  EXPECT_EQ(r.phase(), JobPhase::failed);
  EXPECT_TRUE(contains(r.reason(), "announced by 2 nodes")) << r.reason();
  // A withdrawal still goes out, to both (it had gone nowhere while a's tips kept running).
  const std::uint64_t seen_a = a->counters().commands_seen, seen_b = b->counters().commands_seen;
  const JobRecord w = orc->run(withdraw_request(), 10.0);
  ASSERT_TRUE(w.finished());
  EXPECT_EQ(w.phase(), JobPhase::done) << w.reason();
  // A node that just joined may not hear the first send: it is sent again for 2 s.
  const double until = test::now_s() + 3.0;
  while ((a->counters().commands_seen == seen_a || b->counters().commands_seen == seen_b) &&
         test::now_s() < until)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  EXPECT_GT(a->counters().commands_seen, seen_a);
  EXPECT_GT(b->counters().commands_seen, seen_b);
  EXPECT_THROW((void)orc->submit(run_request(0.01)), std::invalid_argument);  // nothing else does
}

TEST(NodeIdConflict, DistinctIdsOnOneDomainAreNoConflict) {
  auto orc = start_orchestrator();
  auto a = start_node("node-x", 0, 1);
  auto b = start_node("node-y", 2, 2);
  ASSERT_TRUE(orc->wait_for_nodes(2, 10.0));
  for (const auto& n : orc->nodes()) {
    EXPECT_EQ(n.state, NodeState::alive) << n.info.node_id << ": " << n.reason;
    EXPECT_EQ(n.announcers.size(), 1u);
  }
  EXPECT_EQ(orc->run(run_request(0.01), 10.0).phase(), JobPhase::done);
}

}  // namespace
}  // namespace stmarray::dds
