// Liveliness (automatic, lease 1 s from QosOptions): how fast a reader learns that a writer,
// its participant, or its whole process is gone. The killed-process case is the one that
// matters for a node crash: no goodbye messages, only the lease running out.

#include <gtest/gtest.h>

#include <cstdio>
#include <memory>
#include <vector>

#include "core/dds/domain.hpp"
#include "core/dds/endpoints.hpp"
#include "tests/dds/child_process.hpp"
#include "tests/dds/dds_test_support.hpp"
#include "tests/dds/sample_messages.hpp"

namespace stmarray::dds {
namespace {

using test::now_s;
using test::test_loopback;

TEST(Liveliness, DeletedWriterIsNoticedAtOnce) {
  Domain orchestrator(test_loopback(0));
  Domain node(test_loopback(1));
  Topic<NodeInfoMsg> reader_topic(orchestrator);
  Topic<NodeInfoMsg> writer_topic(node);
  Reader<NodeInfoMsg> reader(reader_topic);
  auto writer = std::make_unique<Writer<NodeInfoMsg>>(writer_topic);
  ASSERT_TRUE(reader.wait_for_alive_writers_at_least(1, 10.0));
  EXPECT_EQ(reader.liveliness().alive_count, 1);
  const double t0 = now_s();
  writer.reset();
  ASSERT_TRUE(reader.wait_for_alive_writers_at_most(0, 5.0));
  const double detect_s = now_s() - t0;
  std::printf("[ measure  ] deleted writer noticed after %.3f s\n", detect_s);
  EXPECT_LT(detect_s, 1.0);
}

TEST(Liveliness, DeletedParticipantIsNoticedAtOnce) {
  Domain orchestrator(test_loopback(0));
  Topic<NodeInfoMsg> reader_topic(orchestrator);
  Reader<NodeInfoMsg> reader(reader_topic);
  auto node = std::make_unique<Domain>(test_loopback(1));
  auto writer_topic = std::make_unique<Topic<NodeInfoMsg>>(*node);
  auto writer = std::make_unique<Writer<NodeInfoMsg>>(*writer_topic);
  test::MessageFactory factory(1);
  ASSERT_EQ(writer->write(factory.node_info("node-a", 4)), WriteStatus::ok);
  ASSERT_TRUE(reader.wait_for_alive_writers_at_least(1, 10.0));
  const double t0 = now_s();
  node.reset();  // participant and all its endpoints, with goodbye messages
  ASSERT_TRUE(reader.wait_for_alive_writers_at_most(0, 5.0));
  const double detect_s = now_s() - t0;
  std::printf("[ measure  ] deleted participant noticed after %.3f s\n", detect_s);
  EXPECT_LT(detect_s, 1.0);
}

TEST(Liveliness, KilledNodeProcessIsNoticedWithinTheLease) {
  const LoopbackOptions options = test_loopback(0);
  Domain orchestrator(options);
  Topic<NodeInfoMsg> topic(orchestrator);
  Reader<NodeInfoMsg> reader(topic);

  test::ChildProcess child("node_info_writer", options, 20.0);
  ASSERT_TRUE(child.wait_ready(10.0)) << "child did not start";
  ASSERT_TRUE(reader.wait_for_alive_writers_at_least(1, 10.0));
  ASSERT_TRUE(reader.wait_for_data(5.0));
  std::vector<Sample<NodeInfoMsg>> samples;
  reader.take_samples(samples);
  ASSERT_FALSE(samples.empty());
  EXPECT_EQ(samples.back().data.node_id, "child-node");

  const double t0 = now_s();
  child.kill_now();  // SIGKILL: no dispose, no unregister, no SPDP goodbye
  ASSERT_TRUE(reader.wait_for_alive_writers_at_most(0, 15.0));
  const double detect_s = now_s() - t0;
  EXPECT_NE(child.wait_exit(5.0), 0);
  std::printf("[ measure  ] killed node process noticed after %.3f s (lease 1 s)\n", detect_s);
  RecordProperty("detect_ms", static_cast<int>(1e3 * detect_s));
  EXPECT_GT(detect_s, 0.2) << "too fast for a lease expiry: was it a goodbye message?";
  EXPECT_LE(detect_s, 2.0);

  // The instance the dead node wrote becomes not-alive for the orchestrator.
  samples.clear();
  bool not_alive = false;
  const double deadline = now_s() + 5.0;
  while (!not_alive && now_s() < deadline) {
    if (reader.wait_for_data(0.5)) reader.take_samples(samples);
    for (const auto& s : samples) {
      not_alive |= s.data.node_id == "child-node" && s.instance_state != InstanceState::alive;
    }
  }
  EXPECT_TRUE(not_alive);
}

}  // namespace
}  // namespace stmarray::dds
