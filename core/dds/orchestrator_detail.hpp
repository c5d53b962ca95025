#pragma once
// What the orchestrator's source files share (orchestrator.cpp, orchestrator_receive.cpp):
// its DDS endpoints and small helpers.
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <string>

#include "core/dds/dds_util.hpp"
#include "core/dds/endpoints.hpp"
#include "core/dds/orchestrator.hpp"

namespace stmarray::dds::detail {

inline std::string command_key(const std::string& job, const std::string& node) {
  return job + '\n' + node;
}

inline int phase_rank(JobPhase p) {
  switch (p) {
    case JobPhase::sent:
      return 0;
    case JobPhase::accepted:
      return 1;
    case JobPhase::running:
      return 2;
    default:
      return 3;
  }
}

inline JobPhase phase_of(JobState s) {
  switch (s) {
    case JobState::accepted:
      return JobPhase::accepted;
    case JobState::rejected:
      return JobPhase::rejected;
    case JobState::running:
    case JobState::progress:
      return JobPhase::running;
    case JobState::done:
      return JobPhase::done;
    case JobState::failed:
      return JobPhase::failed;
  }
  return JobPhase::failed;
}


}  // namespace stmarray::dds::detail

namespace stmarray::dds {

struct Orchestrator::Endpoints {
  Endpoints(const Domain& d, const QosOptions& q)
      : node_topic(d, q),
        command_topic(d, q),
        status_topic(d, q),
        line_topic(d, q),
        telemetry_topic(d, q),
        node_reader(node_topic),
        command_writer(command_topic),
        status_reader(status_topic),
        line_reader(line_topic),
        telemetry_reader(telemetry_topic) {}
  Topic<NodeInfoMsg> node_topic;
  Topic<JobCommandMsg> command_topic;
  Topic<JobStatusMsg> status_topic;
  Topic<ScanLineMsg> line_topic;
  Topic<TelemetryMsg> telemetry_topic;
  Reader<NodeInfoMsg> node_reader;
  Writer<JobCommandMsg> command_writer;
  Reader<JobStatusMsg> status_reader;
  Reader<ScanLineMsg> line_reader;
  Reader<TelemetryMsg> telemetry_reader;
  // scratch
  std::vector<Sample<NodeInfoMsg>> node_samples;
  std::vector<JobStatusMsg> statuses;
  std::vector<ScanLineMsg> lines;
  std::vector<Sample<TelemetryMsg>> telemetry;
};

}  // namespace stmarray::dds
