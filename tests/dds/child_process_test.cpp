// test_dds's main(), and the child roles that tests start in separate processes (a node that
// is killed without saying goodbye can only be a separate process). See child_process.hpp.

#include "tests/dds/child_process.hpp"

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/prctl.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "core/dds/domain.hpp"
#include "core/dds/endpoints.hpp"


namespace stmarray::dds::test {
namespace {

constexpr const char* kChildFlag = "--stmarray-dds-child";

void say_ready() {
  std::fputs("ready\n", stdout);
  std::fflush(stdout);
}

void sleep_s(double s) { std::this_thread::sleep_for(std::chrono::duration<double>(s)); }

NodeInfoMsg child_node_info() {
  NodeInfoMsg info;
  info.node_id = "child-node";
  info.hostname = "localhost";
  info.tip_ids = {0, 1, 2, 3};
  info.pitch_nm = 25000.0;
  info.grid_rows = 2;
  info.grid_cols = 2;
  info.tip_positions = {{0, 0}, {25000, 0}, {0, 25000}, {25000, 25000}};
  info.actuator_kind = ActuatorKind::mems;
  info.channel_topology = ChannelTopologyKind::shared;
  info.n_channels = 1;
  info.channel_of_tip = {0, 0, 0, 0};
  info.sample_rate_hz = 100e3;
  info.software_version = "child";
  return info;
}

int run_node_info_writer(const LoopbackOptions& options, double lifetime_s) {
  Domain domain(options);
  Topic<NodeInfoMsg> topic(domain);
  Writer<NodeInfoMsg> writer(topic);
  if (writer.write(child_node_info()) != WriteStatus::ok) return 3;
  say_ready();
  sleep_s(lifetime_s);
  return 0;
}

int run_demo_publisher(const LoopbackOptions& options, double lifetime_s) {
  Domain domain(options);
  Topic<NodeInfoMsg> node_topic(domain);
  Topic<JobCommandMsg> command_topic(domain);
  Topic<JobStatusMsg> status_topic(domain);
  Topic<ScanLineMsg> line_topic(domain);
  Topic<TelemetryMsg> telemetry_topic(domain);
  Topic<LithoRecordMsg> litho_topic(domain);
  Writer<NodeInfoMsg> node_writer(node_topic);
  Writer<JobCommandMsg> command_writer(command_topic);
  Writer<JobStatusMsg> status_writer(status_topic);
  Writer<ScanLineMsg> line_writer(line_topic);
  Writer<TelemetryMsg> telemetry_writer(telemetry_topic);
  Writer<LithoRecordMsg> litho_writer(litho_topic);
  if (node_writer.write(child_node_info()) != WriteStatus::ok) return 3;
  say_ready();

  const int n = static_cast<int>(lifetime_s / 0.1);
  for (int k = 0; k < n; ++k) {
    JobCommandMsg command;
    command.job_id = "job-" + std::to_string(k);
    command.kind = JobKind::scan;
    command.target_node_id = "child-node";
    command.scan = ScanParameters{24.0, 8, 8, 100.0, 0.1, 1, kScanTopography};
    command.values = {{"bias_V", -2.5}};
    command.payload_json = "{\"k\": " + std::to_string(k) + "}";
    JobStatusMsg status;
    status.job_id = command.job_id;
    status.node_id = "child-node";
    status.state = JobState::progress;
    status.progress = 0.5;
    ScanLineMsg line;
    line.job_id = command.job_id;
    line.tip_id = k % 4;
    line.line = static_cast<std::uint32_t>(k);
    line.pixels = 8;
    line.topography_nm = {0.f, 0.1f, 0.2f, 0.3f, 0.4f, 0.5f, 0.6f, 0.7f};
    TelemetryMsg telemetry;
    telemetry.node_id = "child-node";
    telemetry.sequence_number = static_cast<std::uint64_t>(k);
    telemetry.time_s = 0.1 * k;
    telemetry.z_nm = {1.f, 2.f, 3.f, 4.f};
    telemetry.mode = {1, 1, 1, 1};
    LithoRecordMsg record;
    record.job_id = command.job_id;
    record.tip_id = k % 4;
    record.segment = static_cast<std::uint32_t>(k);
    record.dose_C = 1e-12;
    record.end_time_s = 0.1;
    record.path = {{0, 0}, {1, 1}};
    const bool ok = command_writer.write(command) == WriteStatus::ok &&
                    status_writer.write(status) == WriteStatus::ok &&
                    line_writer.write(line) == WriteStatus::ok &&
                    telemetry_writer.write(telemetry) == WriteStatus::ok &&
                    litho_writer.write(record) == WriteStatus::ok;
    if (!ok) return 4;
    sleep_s(0.1);
  }
  return 0;
}

int run_child(int argc, char** argv) {
  // argv: exe --stmarray-dds-child ROLE DOMAIN_ID TAG [SECONDS]
  if (argc < 5) {
    std::fprintf(stderr, "usage: %s %s ROLE DOMAIN_ID TAG [SECONDS]\n", argv[0], kChildFlag);
    return 2;
  }
  // Die with the test that started us, so no child outlives a crashed parent.
  prctl(PR_SET_PDEATHSIG, SIGKILL);
  const std::string role = argv[2];
  LoopbackOptions options;
  options.domain_id = static_cast<std::uint32_t>(std::strtoul(argv[3], nullptr, 10));
  options.discovery_tag = std::strcmp(argv[4], "-") == 0 ? "" : argv[4];
  const double lifetime_s = argc > 5 ? std::strtod(argv[5], nullptr) : 20.0;
  try {
    if (role == "node_info_writer") return run_node_info_writer(options, lifetime_s);
    if (role == "demo_publisher") return run_demo_publisher(options, lifetime_s);
    if (role == "print_config") {
      std::printf("%s\n", loopback_config_xml(options).c_str());
      return 0;
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "child %s failed: %s\n", role.c_str(), e.what());
    return 5;
  }
  std::fprintf(stderr, "unknown child role '%s'\n", role.c_str());
  return 2;
}

}  // namespace

namespace {
std::vector<std::string> child_args(const std::string& role, const LoopbackOptions& options,
                                    double lifetime_s) {
  return {"/proc/self/exe", kChildFlag, role, std::to_string(options.domain_id),
          options.discovery_tag.empty() ? "-" : options.discovery_tag, std::to_string(lifetime_s)};
}
}  // namespace

ChildProcess::ChildProcess(const std::string& role, const LoopbackOptions& options,
                           double lifetime_s)
    : process_("/proc/self/exe", child_args(role, options, lifetime_s)) {}

}  // namespace stmarray::dds::test

// test_dds links GTest::gtest_main, whose archive member is not pulled in because this main()
// is defined: the same binary is the test runner and, with --stmarray-dds-child, a child.
int main(int argc, char** argv) {
  if (argc > 1 && std::strcmp(argv[1], stmarray::dds::test::kChildFlag) == 0) {
    return stmarray::dds::test::run_child(argc, argv);
  }
  ::testing::InitGoogleTest(&argc, argv);
  return RUN_ALL_TESTS();
}
