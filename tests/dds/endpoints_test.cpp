// Typed endpoints: every message type survives a trip through DDS (serialised, sent over
// loopback between two Cyclone domains of this process, deserialised) with all fields equal;
// instance states, matching counts and argument checks behave as documented.

#include "core/dds/endpoints.hpp"

#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "core/dds/dds_error.hpp"
#include "core/dds/domain.hpp"
#include "tests/dds/dds_test_support.hpp"
#include "tests/dds/sample_messages.hpp"

namespace stmarray::dds {
namespace {

using test::MessageFactory;
using test::test_loopback;

constexpr double kMatchTimeout_s = 10.0;

// Writes `sent` from `writer_domain` and returns what a reader in `reader_domain` takes.
template <class Msg>
std::vector<Msg> send_and_take(const Domain& writer_domain, const Domain& reader_domain,
                               const std::vector<Msg>& sent) {
  Topic<Msg> reader_topic(reader_domain);
  Topic<Msg> writer_topic(writer_domain);
  Reader<Msg> reader(reader_topic);
  Writer<Msg> writer(writer_topic);
  EXPECT_TRUE(writer.wait_for_subscriptions(1, kMatchTimeout_s));
  EXPECT_TRUE(reader.wait_for_publications(1, kMatchTimeout_s));
  // Best effort gives no delivery guarantee, not even right after matching: resend a single
  // sample until it arrives. Reliable profiles send once.
  constexpr bool kBestEffort = TopicTraits<Msg>::profile == QosProfile::telemetry;
  std::vector<Msg> received;
  const double deadline = test::now_s() + kMatchTimeout_s;
  do {
    for (const Msg& m : sent) EXPECT_EQ(writer.write(m), WriteStatus::ok);
    if (!kBestEffort) {
      EXPECT_TRUE(writer.wait_for_acks(kMatchTimeout_s));
    }
    while (received.size() < sent.size() && test::now_s() < deadline) {
      if (reader.wait_for_data(kBestEffort ? 0.1 : 0.5)) {
        reader.take_all(received);
      } else if (kBestEffort) {
        break;
      }
    }
  } while (kBestEffort && received.empty() && test::now_s() < deadline);
  return received;
}

class EndpointsRoundTrip : public ::testing::Test {
 protected:
  EndpointsRoundTrip() : orchestrator_(test_loopback(0)), node_(test_loopback(1)) {}
  Domain orchestrator_;
  Domain node_;
  MessageFactory factory_{20240905};
};

TEST_F(EndpointsRoundTrip, NodeInfoFieldsEqual) {
  const std::vector<NodeInfoMsg> sent = {factory_.node_info("node-a", 16)};
  const auto received = send_and_take(node_, orchestrator_, sent);
  ASSERT_EQ(received.size(), 1u);
  EXPECT_EQ(received[0], sent[0]);
  EXPECT_EQ(received[0].tip_positions.size(), 16u);
  EXPECT_DOUBLE_EQ(received[0].tip_positions[5].y_nm, sent[0].tip_positions[5].y_nm);
}

TEST_F(EndpointsRoundTrip, JobCommandFieldsEqual) {
  std::vector<JobCommandMsg> sent = {factory_.job_command("job-1"), factory_.job_command("job-2")};
  sent[1].kind = JobKind::set_parameters;
  sent[1].target_tips.clear();  // empty = all tips of the node
  sent[1].values.clear();
  sent[1].payload_json.clear();
  const auto received = send_and_take(orchestrator_, node_, sent);
  ASSERT_EQ(received.size(), 2u);
  // One instance per job_id; take order across instances is not write order.
  for (const auto& r : received) {
    EXPECT_EQ(r, r.job_id == "job-1" ? sent[0] : sent[1]);
  }
}

TEST_F(EndpointsRoundTrip, JobStatusFieldsEqual) {
  std::vector<JobStatusMsg> sent = {factory_.job_status("job-1", "node-a")};
  sent.push_back(sent[0]);
  sent[1].state = JobState::done;
  sent[1].progress = 1.0;
  sent[1].reason.clear();
  const auto received = send_and_take(node_, orchestrator_, sent);
  ASSERT_EQ(received.size(), 2u);  // keep-all: both updates of the same (job, node) instance
  EXPECT_EQ(received[0], sent[0]);
  EXPECT_EQ(received[1], sent[1]);
}

TEST_F(EndpointsRoundTrip, ScanLineFieldsEqual) {
  std::vector<ScanLineMsg> sent = {
      factory_.scan_line("job-1", 7, 2, 41, ScanDirection::backward, 256)};
  sent.push_back(factory_.scan_line("job-1", 7, 2, 42, ScanDirection::forward, 256));
  sent[1].current_A.clear();  // a channel not recorded
  sent[1].barrier_eV.clear();
  const auto received = send_and_take(node_, orchestrator_, sent);
  ASSERT_EQ(received.size(), 2u);
  for (const auto& r : received) {
    EXPECT_EQ(r, r.line == 41 ? sent[0] : sent[1]);
  }
}

TEST_F(EndpointsRoundTrip, TelemetryFieldsEqual) {
  const std::vector<TelemetryMsg> sent = {factory_.telemetry("node-a", 12345, 16)};
  const auto received = send_and_take(node_, orchestrator_, sent);
  ASSERT_EQ(received.size(), 1u);
  EXPECT_EQ(received[0], sent[0]);
  EXPECT_EQ(received[0].mode.size(), 16u);
}

TEST_F(EndpointsRoundTrip, LithoRecordFieldsEqual) {
  const std::vector<LithoRecordMsg> sent = {factory_.litho_record("litho-1", 3, 17)};
  const auto received = send_and_take(node_, orchestrator_, sent);
  ASSERT_EQ(received.size(), 1u);
  EXPECT_EQ(received[0], sent[0]);
  EXPECT_EQ(received[0].path.size(), 17u);
}

TEST_F(EndpointsRoundTrip, EmptyStringsAndSequencesSurvive) {
  NodeInfoMsg minimal;
  minimal.node_id = "n";
  const auto received = send_and_take(node_, orchestrator_, std::vector<NodeInfoMsg>{minimal});
  ASSERT_EQ(received.size(), 1u);
  EXPECT_EQ(received[0], minimal);
  EXPECT_TRUE(received[0].hostname.empty());
  EXPECT_TRUE(received[0].tip_ids.empty());
}

// Same participant: Cyclone delivers locally without the network, still through serialisation.
TEST(Endpoints, SameParticipantDelivery) {
  Domain domain(test_loopback());
  Topic<LithoRecordMsg> topic(domain);
  Reader<LithoRecordMsg> reader(topic);
  Writer<LithoRecordMsg> writer(topic);
  ASSERT_TRUE(writer.wait_for_subscriptions(1, kMatchTimeout_s));
  MessageFactory factory(7);
  const auto sent = factory.litho_record("litho-2", 1, 0);
  ASSERT_EQ(writer.write(sent), WriteStatus::ok);
  ASSERT_TRUE(reader.wait_for_data(5.0));
  const auto received = reader.take_all();
  ASSERT_EQ(received.size(), 1u);
  EXPECT_EQ(received[0], sent);
  EXPECT_TRUE(reader.take_all().empty()) << "take removes what it returns";
}

TEST(Endpoints, MatchedCountsFollowEndpoints) {
  Domain a(test_loopback(0));
  Domain b(test_loopback(1));
  Topic<JobCommandMsg> topic_a(a);
  Topic<JobCommandMsg> topic_b(b);
  Writer<JobCommandMsg> writer(topic_a);
  EXPECT_EQ(writer.matched_subscriptions().current_count, 0);
  {
    Reader<JobCommandMsg> r1(topic_b);
    Reader<JobCommandMsg> r2(topic_b);
    ASSERT_TRUE(writer.wait_for_subscriptions(2, kMatchTimeout_s));
    EXPECT_EQ(writer.matched_subscriptions().current_count, 2);
    ASSERT_TRUE(r1.wait_for_publications(1, kMatchTimeout_s));
    EXPECT_EQ(r1.matched_publications().current_count, 1);
  }
  // Both readers gone: the count drops back (total stays).
  const double deadline = test::now_s() + kMatchTimeout_s;
  MatchedStatus status = writer.matched_subscriptions();
  while (status.current_count != 0 && test::now_s() < deadline) {
    writer.wait_for_subscriptions(1000, 0.05);
    status = writer.matched_subscriptions();
  }
  EXPECT_EQ(status.current_count, 0);
  EXPECT_EQ(status.total_count, 2);
}

TEST(Endpoints, DisposeAndUnregisterReachTheReaderAsInstanceStates) {
  Domain domain(test_loopback());
  Topic<JobStatusMsg> topic(domain);
  Reader<JobStatusMsg> reader(topic);
  Writer<JobStatusMsg> writer(topic);
  MessageFactory factory(11);
  const auto first = factory.job_status("job-a", "node-1");
  const auto second = factory.job_status("job-b", "node-1");
  ASSERT_EQ(writer.write(first), WriteStatus::ok);
  ASSERT_EQ(writer.write(second), WriteStatus::ok);
  writer.dispose(first);
  writer.unregister_instance(second);
  ASSERT_TRUE(reader.wait_for_data(5.0));
  std::vector<Sample<JobStatusMsg>> samples;
  reader.take_samples(samples);
  int valid = 0;
  int a_disposed = 0;
  int b_not_alive = 0;
  for (const auto& s : samples) {
    if (s.valid_data) ++valid;
    if (s.data.job_id == "job-a") a_disposed += s.instance_state == InstanceState::disposed;
    // DDS's default writer_data_lifecycle auto-disposes unregistered instances, so an
    // unregister reads as disposed while the writer lives.
    if (s.data.job_id == "job-b") b_not_alive += s.instance_state != InstanceState::alive;
    EXPECT_GT(s.source_time_ns, 1'500'000'000'000'000'000) << "wall clock, ns since 1970";
  }
  EXPECT_EQ(valid, 2);
  EXPECT_GE(a_disposed, 1);
  EXPECT_GE(b_not_alive, 1);
}

TEST(Endpoints, InvalidMessagesAreRejectedBeforeSending) {
  Domain domain(test_loopback());
  Topic<ScanLineMsg> topic(domain);
  Writer<ScanLineMsg> writer(topic);
  ScanLineMsg line;
  line.job_id = "job";
  line.pixels = 4;
  line.topography_nm = {1, 2, 3};  // 3 != pixels
  EXPECT_THROW((void)writer.write(line), std::invalid_argument);
  line.topography_nm.push_back(4);
  EXPECT_EQ(writer.write(line), WriteStatus::ok);
}

TEST(Endpoints, TopicNamesAreTheDesignNames) {
  Domain domain(test_loopback());
  EXPECT_EQ(Topic<NodeInfoMsg>(domain).name(), "NodeInfo");
  EXPECT_EQ(Topic<JobCommandMsg>(domain).name(), "JobCommand");
  EXPECT_EQ(Topic<JobStatusMsg>(domain).name(), "JobStatus");
  EXPECT_EQ(Topic<ScanLineMsg>(domain).name(), "ScanLine");
  EXPECT_EQ(Topic<TelemetryMsg>(domain).name(), "Telemetry");
  EXPECT_EQ(Topic<LithoRecordMsg>(domain).name(), "LithoRecord");
  // Same name, different type: Cyclone refuses rather than mixing types on one topic.
  Topic<NodeInfoMsg> node_info(domain);
  EXPECT_THROW(Topic<TelemetryMsg>(domain, "NodeInfo"), DdsError);
}

TEST(Endpoints, EndpointsOutlivingTheirDomainAreHarmless) {
  auto domain = std::make_unique<Domain>(test_loopback());
  auto topic = std::make_unique<Topic<TelemetryMsg>>(*domain);
  auto writer = std::make_unique<Writer<TelemetryMsg>>(*topic);
  domain.reset();  // deletes everything under the participant
  writer.reset();  // must not crash or throw
  topic.reset();
  SUCCEED();
}

}  // namespace
}  // namespace stmarray::dds
