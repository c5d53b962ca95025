// QoS profiles: the mapping onto DDS policies, read back from the QoS object, and the
// behaviour each profile promises, measured between two Cyclone domains over loopback:
// keep-all scan lines arrive exactly once and in order per key, reliable writers are held
// back when the reader is full, transient-local NodeInfo reaches a late joiner, best-effort
// telemetry never blocks its writer.

#include "core/dds/qos_profiles.hpp"

#include <dds/dds.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <map>
#include <thread>
#include <tuple>
#include <vector>

#include "core/dds/domain.hpp"
#include "core/dds/endpoints.hpp"
#include "tests/dds/dds_test_support.hpp"
#include "tests/dds/sample_messages.hpp"

namespace stmarray::dds {
namespace {

using test::MessageFactory;
using test::now_s;
using test::test_loopback;

struct Policies {
  dds_reliability_kind_t reliability{};
  dds_duration_t max_blocking_ns = 0;
  dds_history_kind_t history{};
  int32_t depth = 0;
  dds_durability_kind_t durability{};
  dds_liveliness_kind_t liveliness{};
  dds_duration_t lease_ns = 0;
  int32_t max_samples = 0;
  int32_t max_instances = 0;
  int32_t max_samples_per_instance = 0;
};

Policies read_back(QosProfile profile, const QosOptions& options = {},
                   QosSide side = QosSide::writer) {
  const QosPtr qos = make_qos_ptr(profile, options, side);
  Policies p;
  EXPECT_TRUE(dds_qget_reliability(qos.get(), &p.reliability, &p.max_blocking_ns));
  EXPECT_TRUE(dds_qget_history(qos.get(), &p.history, &p.depth));
  EXPECT_TRUE(dds_qget_durability(qos.get(), &p.durability));
  EXPECT_TRUE(dds_qget_liveliness(qos.get(), &p.liveliness, &p.lease_ns));
  if (!dds_qget_resource_limits(qos.get(), &p.max_samples, &p.max_instances,
                                &p.max_samples_per_instance)) {
    p.max_samples = p.max_instances = p.max_samples_per_instance = DDS_LENGTH_UNLIMITED;
  }
  return p;
}

TEST(QosProfiles, ReliableKeepAllProfiles) {
  for (QosProfile profile :
       {QosProfile::command, QosProfile::status, QosProfile::scan_line, QosProfile::litho_record}) {
    SCOPED_TRACE(to_string(profile));
    const Policies p = read_back(profile);
    EXPECT_EQ(p.reliability, DDS_RELIABILITY_RELIABLE);
    EXPECT_EQ(p.max_blocking_ns, 1'000'000'000);
    EXPECT_EQ(p.history, DDS_HISTORY_KEEP_ALL);
    EXPECT_EQ(p.durability, DDS_DURABILITY_VOLATILE);
  }
}

TEST(QosProfiles, ScanLineBoundsSamplesNotInstances) {
  QosOptions options;
  options.scan_line_max_samples = 200000;
  const Policies p = read_back(QosProfile::scan_line, options);
  EXPECT_EQ(p.max_samples, 200000);
  EXPECT_EQ(p.max_instances, DDS_LENGTH_UNLIMITED);
  EXPECT_EQ(p.max_samples_per_instance, DDS_LENGTH_UNLIMITED);
  EXPECT_EQ(read_back(QosProfile::scan_line).max_samples, 65536);
  EXPECT_EQ(read_back(QosProfile::command).max_samples, DDS_LENGTH_UNLIMITED);
}

TEST(QosProfiles, TelemetryIsBestEffortKeepLast) {
  for (int depth : {1, 4, 8}) {
    QosOptions options;
    options.telemetry_depth = depth;
    const Policies p = read_back(QosProfile::telemetry, options);
    EXPECT_EQ(p.reliability, DDS_RELIABILITY_BEST_EFFORT);
    EXPECT_EQ(p.history, DDS_HISTORY_KEEP_LAST);
    EXPECT_EQ(p.depth, depth);
    EXPECT_EQ(p.durability, DDS_DURABILITY_VOLATILE);
  }
}

TEST(QosProfiles, NodeInfoIsTransientLocalKeepLastOne) {
  const Policies p = read_back(QosProfile::node_info);
  EXPECT_EQ(p.reliability, DDS_RELIABILITY_RELIABLE);
  EXPECT_EQ(p.history, DDS_HISTORY_KEEP_LAST);
  EXPECT_EQ(p.depth, 1);
  EXPECT_EQ(p.durability, DDS_DURABILITY_TRANSIENT_LOCAL);
}

TEST(QosProfiles, NodeInfoReadersKeepAFewPerInstanceAndTheRestIsTheWritersProfile) {
  // Two nodes announcing one node_id must both reach a reader (node_id_conflict_test.cpp).
  const Policies w = read_back(QosProfile::node_info);
  const Policies r = read_back(QosProfile::node_info, {}, QosSide::reader);
  EXPECT_EQ(r.history, DDS_HISTORY_KEEP_LAST);
  EXPECT_EQ(r.depth, kNodeInfoReaderDepth);
  EXPECT_GT(r.depth, 1);
  EXPECT_EQ(r.reliability, w.reliability);
  EXPECT_EQ(r.durability, w.durability);
  EXPECT_EQ(r.lease_ns, w.lease_ns);
  for (QosProfile profile : {QosProfile::command, QosProfile::status, QosProfile::scan_line,
                             QosProfile::telemetry, QosProfile::litho_record}) {
    SCOPED_TRACE(to_string(profile));
    const Policies a = read_back(profile);
    const Policies b = read_back(profile, {}, QosSide::reader);
    EXPECT_EQ(a.history, b.history);
    EXPECT_EQ(a.depth, b.depth);
    EXPECT_EQ(a.max_samples, b.max_samples);
  }
}

TEST(QosProfiles, EveryProfileHasAutomaticLivelinessWithTheConfiguredLease) {
  QosOptions options;
  options.liveliness_lease_s = 2.5;
  for (QosProfile profile :
       {QosProfile::command, QosProfile::status, QosProfile::scan_line, QosProfile::telemetry,
        QosProfile::node_info, QosProfile::litho_record}) {
    SCOPED_TRACE(to_string(profile));
    EXPECT_EQ(read_back(profile).lease_ns, 1'000'000'000) << "default lease 1 s";
    const Policies p = read_back(profile, options);
    EXPECT_EQ(p.liveliness, DDS_LIVELINESS_AUTOMATIC);
    EXPECT_EQ(p.lease_ns, 2'500'000'000);
  }
}

TEST(QosProfiles, OptionsOutOfRangeAreRejected) {
  auto with = [](auto change) {
    QosOptions o;
    change(o);
    return o;
  };
  EXPECT_THROW(
      make_qos_ptr(QosProfile::command, with([](QosOptions& o) { o.liveliness_lease_s = 0; })),
      std::invalid_argument);
  EXPECT_THROW(
      make_qos_ptr(QosProfile::telemetry, with([](QosOptions& o) { o.telemetry_depth = 0; })),
      std::invalid_argument);
  EXPECT_THROW(
      make_qos_ptr(QosProfile::telemetry, with([](QosOptions& o) { o.telemetry_depth = 9; })),
      std::invalid_argument);
  EXPECT_THROW(make_qos_ptr(QosProfile::scan_line,
                            with([](QosOptions& o) { o.scan_line_max_samples = 100; })),
               std::invalid_argument);
  EXPECT_THROW(
      make_qos_ptr(QosProfile::status, with([](QosOptions& o) { o.max_blocking_time_s = 0; })),
      std::invalid_argument);
  try {
    make_qos_ptr(QosProfile::telemetry, with([](QosOptions& o) { o.telemetry_depth = 12; }));
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("[1, 8]"), std::string::npos) << e.what();
  }
}

// --- behaviour ------------------------------------------------------------------------------

// 10 tips x 5 tiles x 100 lines x 2 directions = 10,000 scan lines, written as fast as the
// writer can from one domain, taken concurrently in another. The key (job, tip, line,
// direction) repeats once per tile, so "in order per key" means tiles 0..4 in order.
TEST(QosBehaviour, KeepAllScanLinesArriveExactlyOnceInOrderPerKey) {
  constexpr int kTips = 10, kTiles = 5, kLines = 100, kPixels = 64;
  constexpr int kTotal = kTips * kTiles * kLines * 2;
  Domain orchestrator(test_loopback(0));
  Domain node(test_loopback(1));
  Topic<ScanLineMsg> reader_topic(orchestrator);
  Topic<ScanLineMsg> writer_topic(node);
  Reader<ScanLineMsg> reader(reader_topic);
  Writer<ScanLineMsg> writer(writer_topic);
  ASSERT_TRUE(writer.wait_for_subscriptions(1, 10.0));
  ASSERT_TRUE(reader.wait_for_publications(1, 10.0));

  MessageFactory factory(42);
  std::vector<ScanLineMsg> sent;
  sent.reserve(kTotal);
  for (int tile = 0; tile < kTiles; ++tile)
    for (int line = 0; line < kLines; ++line)
      for (int dir = 0; dir < 2; ++dir)
        for (int tip = 0; tip < kTips; ++tip)
          sent.push_back(factory.scan_line("job-keep-all", tip, tile, line,
                                           dir ? ScanDirection::backward : ScanDirection::forward,
                                           kPixels));

  std::atomic<int> timeouts{0};
  const double t0 = now_s();
  std::thread publisher([&] {
    for (const auto& m : sent) {
      if (writer.write(m) != WriteStatus::ok) ++timeouts;
    }
  });
  std::vector<ScanLineMsg> received;
  received.reserve(kTotal);
  while (static_cast<int>(received.size()) < kTotal && now_s() - t0 < 20.0) {
    if (reader.wait_for_data(0.5)) reader.take_all(received);
  }
  const double elapsed_s = now_s() - t0;
  publisher.join();
  ASSERT_EQ(timeouts.load(), 0);
  ASSERT_EQ(static_cast<int>(received.size()), kTotal);

  // Exactly once: every (tip, tile, line, direction) seen once, with the payload that was sent.
  std::vector<int> seen(kTotal, 0);
  std::map<std::tuple<int, int, int>, std::vector<int>> tiles_per_key;
  for (const auto& r : received) {
    const int dir = r.direction == ScanDirection::backward ? 1 : 0;
    const int index =
        ((static_cast<int>(r.tile) * kLines + static_cast<int>(r.line)) * 2 + dir) * kTips +
        r.tip_id;
    ASSERT_GE(index, 0);
    ASSERT_LT(index, kTotal);
    ++seen[index];
    EXPECT_EQ(r, sent[index]);
    tiles_per_key[{r.tip_id, static_cast<int>(r.line), dir}].push_back(static_cast<int>(r.tile));
  }
  EXPECT_EQ(std::count(seen.begin(), seen.end(), 1), kTotal);
  EXPECT_EQ(tiles_per_key.size(), static_cast<std::size_t>(kTips * kLines * 2));
  for (const auto& [key, tiles] : tiles_per_key) {
    ASSERT_EQ(tiles.size(), static_cast<std::size_t>(kTiles));
    EXPECT_TRUE(std::is_sorted(tiles.begin(), tiles.end())) << "per-key order broken";
  }
  const double bytes = static_cast<double>(kTotal) * kPixels * 5 * sizeof(float);
  std::printf("[ measure  ] %d scan lines (%d px x 5 ch) in %.3f s: %.0f lines/s, %.1f MB/s\n",
              kTotal, kPixels, elapsed_s, kTotal / elapsed_s, bytes / elapsed_s / 1e6);
  RecordProperty("lines_per_s", static_cast<int>(kTotal / elapsed_s));
}

// A reliable writer whose reader never takes is held back once the reader's cache
// (scan_line_max_samples) and the writer's history fill, and reports a timeout after
// max_blocking_time_s instead of dropping lines silently.
TEST(QosBehaviour, ReliableWriterIsHeldBackWhenTheReaderIsFull) {
  QosOptions options;
  options.scan_line_max_samples = 1024;
  // Long enough that ordinary flow control (writer history above its watermark until the
  // next ACK) never times out under load; only a reader that stopped taking does.
  options.max_blocking_time_s = 0.2;
  Domain orchestrator(test_loopback(0));
  Domain node(test_loopback(1));
  Topic<ScanLineMsg> reader_topic(orchestrator, options);
  Topic<ScanLineMsg> writer_topic(node, options);
  Reader<ScanLineMsg> reader(reader_topic);
  Writer<ScanLineMsg> writer(writer_topic);
  ASSERT_TRUE(writer.wait_for_subscriptions(1, 10.0));
  ASSERT_TRUE(reader.wait_for_publications(1, 10.0));  // else nobody acknowledges yet
  MessageFactory factory(5);
  int ok = 0, early = 0;
  double blocked_s = 0.0;
  for (int k = 0; k < 20000; ++k) {
    const auto line = factory.scan_line("job-full", 0, 0, static_cast<std::uint32_t>(ok),
                                        ScanDirection::forward, 16);
    const double t = now_s();
    if (writer.write(line) == WriteStatus::timeout) {
      blocked_s = now_s() - t;
      // On a loaded machine an ACK can come later than max_blocking_time while the reader
      // still has room: that is flow control, not a full reader. Write the line again.
      if (ok < 1024 && ++early <= 25) continue;
      break;
    }
    ++ok;
  }
  if (early > 0) std::printf("[ measure  ] %d early flow-control timeouts (loaded machine)\n", early);
  std::printf("[ measure  ] reader full after %d lines; blocked write returned after %.3f s\n", ok,
              blocked_s);
  EXPECT_GE(ok, 1024) << "at least the reader's cache must fill before blocking";
  EXPECT_LT(ok, 20000) << "the writer was never held back";
  EXPECT_GE(blocked_s, 0.19);
  EXPECT_LT(blocked_s, 1.5);
  // Nothing was lost: the reader's first take is its full cache (the writer's backlog may flow in
  // while it takes, so that take can hold a few more), and every line the writer accepted
  // arrives, once, in order, as the reader makes room.
  std::vector<ScanLineMsg> got = reader.take_all();
  EXPECT_GE(static_cast<int>(got.size()), 1024);
  const double t0 = now_s();
  while (static_cast<int>(got.size()) < ok && now_s() - t0 < 10.0)
    if (reader.wait_for_data(0.5)) reader.take_all(got);
  ASSERT_EQ(static_cast<int>(got.size()), ok);
  for (std::size_t k = 0; k < got.size(); ++k) ASSERT_EQ(got[k].line, k);
}

TEST(QosBehaviour, TransientLocalNodeInfoReachesALateJoiner) {
  Domain node(test_loopback(1));
  Topic<NodeInfoMsg> node_topic(node);
  Writer<NodeInfoMsg> writer(node_topic);
  Topic<JobCommandMsg> command_topic(node);
  Writer<JobCommandMsg> command_writer(command_topic);
  MessageFactory factory(3);
  NodeInfoMsg a_old = factory.node_info("node-a", 4);
  NodeInfoMsg a_new = factory.node_info("node-a", 8);
  NodeInfoMsg b = factory.node_info("node-b", 2);
  ASSERT_EQ(writer.write(a_old), WriteStatus::ok);
  ASSERT_EQ(writer.write(a_new), WriteStatus::ok);  // keep-last 1 replaces a_old
  ASSERT_EQ(writer.write(b), WriteStatus::ok);
  ASSERT_EQ(command_writer.write(factory.job_command("old-job")), WriteStatus::ok);

  // The orchestrator starts only now.
  Domain orchestrator(test_loopback(0));
  Topic<NodeInfoMsg> late_topic(orchestrator);
  Reader<NodeInfoMsg> late(late_topic);
  Topic<JobCommandMsg> late_command_topic(orchestrator);
  Reader<JobCommandMsg> late_commands(late_command_topic);
  const double t0 = now_s();
  std::vector<NodeInfoMsg> got;
  while (got.size() < 2 && now_s() - t0 < 10.0) {
    if (late.wait_for_data(0.5)) late.take_all(got);
  }
  const double latency_s = now_s() - t0;
  ASSERT_EQ(got.size(), 2u);
  std::sort(got.begin(), got.end(),
            [](const auto& x, const auto& y) { return x.node_id < y.node_id; });
  EXPECT_EQ(got[0], a_new);
  EXPECT_EQ(got[1], b);
  std::printf("[ measure  ] late joiner had both NodeInfo samples %.3f s after creation\n",
              latency_s);
  // Volatile commands are not replayed: the old job never reaches the late reader.
  ASSERT_TRUE(late_commands.wait_for_publications(1, 10.0));
  EXPECT_FALSE(late_commands.wait_for_data(0.3));
  EXPECT_TRUE(late_commands.take_all().empty());
}

TEST(QosBehaviour, BestEffortTelemetryNeverBlocksTheWriter) {
  QosOptions options;
  options.telemetry_depth = 4;
  Domain orchestrator(test_loopback(0));
  Domain node(test_loopback(1));
  Topic<TelemetryMsg> reader_topic(orchestrator, options);
  Topic<TelemetryMsg> writer_topic(node, options);
  Reader<TelemetryMsg> reader(reader_topic);  // never takes while the writer runs
  Writer<TelemetryMsg> writer(writer_topic);
  ASSERT_TRUE(writer.wait_for_subscriptions(1, 10.0));
  MessageFactory factory(9);
  constexpr int kSamples = 20000;
  TelemetryMsg msg = factory.telemetry("node-a", 0, 16);
  double worst_s = 0.0;
  const double t0 = now_s();
  for (int k = 0; k < kSamples; ++k) {
    msg.sequence_number = static_cast<std::uint64_t>(k);
    const double t = now_s();
    ASSERT_EQ(writer.write(msg), WriteStatus::ok);
    worst_s = std::max(worst_s, now_s() - t);
  }
  const double total_s = now_s() - t0;
  std::printf("[ measure  ] %d telemetry writes (16 tips): mean %.2f us, worst %.3f ms\n", kSamples,
              1e6 * total_s / kSamples, 1e3 * worst_s);
  EXPECT_LT(worst_s, 0.05) << "a best-effort write must not wait for the reader";
  EXPECT_LT(total_s / kSamples, 2e-4);
  // Best effort may drop part of the flood (socket buffers overflow); keep-last then holds at
  // most `depth` samples of the one node instance, in order. Once the flood has drained, one
  // more sample replaces older ones as the newest.
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  msg.sequence_number = kSamples;
  ASSERT_EQ(writer.write(msg), WriteStatus::ok);
  const double deadline = now_s() + 5.0;
  std::vector<TelemetryMsg> got;
  while ((got.empty() || got.back().sequence_number != kSamples) && now_s() < deadline) {
    std::vector<TelemetryMsg> batch;
    if (reader.wait_for_data(0.2)) reader.take_all(batch);
    EXPECT_LE(batch.size(), 4u) << "keep-last depth 4";
    for (std::size_t k = 1; k < batch.size(); ++k) {
      EXPECT_LT(batch[k - 1].sequence_number, batch[k].sequence_number);
    }
    if (!batch.empty()) got = batch;
  }
  ASSERT_FALSE(got.empty());
  EXPECT_EQ(got.back().sequence_number, static_cast<std::uint64_t>(kSamples));
}

}  // namespace
}  // namespace stmarray::dds
