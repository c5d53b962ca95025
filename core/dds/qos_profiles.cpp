#include "core/dds/qos_profiles.hpp"

#include <dds/dds.h>

#include <cmath>
#include <stdexcept>
#include <string>

namespace stmarray::dds {
namespace {

dds_duration_t to_duration(double seconds) {
  return static_cast<dds_duration_t>(std::llround(seconds * 1e9));
}

}  // namespace

const char* to_string(QosProfile profile) noexcept {
  switch (profile) {
    case QosProfile::command:
      return "command";
    case QosProfile::status:
      return "status";
    case QosProfile::scan_line:
      return "scan_line";
    case QosProfile::telemetry:
      return "telemetry";
    case QosProfile::node_info:
      return "node_info";
    case QosProfile::litho_record:
      return "litho_record";
  }
  return "unknown";
}

void QosOptions::validate() const {
  if (!(liveliness_lease_s > 0.0 && liveliness_lease_s <= 3600.0)) {
    throw std::invalid_argument("QosOptions.liveliness_lease_s = " +
                                std::to_string(liveliness_lease_s) + " must be in (0, 3600] s");
  }
  if (telemetry_depth < 1 || telemetry_depth > 8) {
    throw std::invalid_argument("QosOptions.telemetry_depth = " + std::to_string(telemetry_depth) +
                                " must be in [1, 8]");
  }
  if (scan_line_max_samples < 1024) {
    throw std::invalid_argument("QosOptions.scan_line_max_samples = " +
                                std::to_string(scan_line_max_samples) + " must be >= 1024");
  }
  if (!(max_blocking_time_s > 0.0 && max_blocking_time_s <= 60.0)) {
    throw std::invalid_argument("QosOptions.max_blocking_time_s = " +
                                std::to_string(max_blocking_time_s) + " must be in (0, 60] s");
  }
}

dds_qos_t* make_qos(QosProfile profile, const QosOptions& options, QosSide side) {
  options.validate();
  dds_qos_t* qos = dds_create_qos();
  if (qos == nullptr) throw std::bad_alloc();

  const dds_duration_t blocking = to_duration(options.max_blocking_time_s);
  dds_qset_liveliness(qos, DDS_LIVELINESS_AUTOMATIC, to_duration(options.liveliness_lease_s));

  switch (profile) {
    case QosProfile::command:
    case QosProfile::status:
    case QosProfile::litho_record:
      dds_qset_reliability(qos, DDS_RELIABILITY_RELIABLE, blocking);
      dds_qset_history(qos, DDS_HISTORY_KEEP_ALL, 0);
      dds_qset_durability(qos, DDS_DURABILITY_VOLATILE);
      break;
    case QosProfile::scan_line:
      dds_qset_reliability(qos, DDS_RELIABILITY_RELIABLE, blocking);
      dds_qset_history(qos, DDS_HISTORY_KEEP_ALL, 0);
      dds_qset_durability(qos, DDS_DURABILITY_VOLATILE);
      // Bound the total cache, not instances: every tip-line is its own instance, so an
      // instance limit would stall a long campaign. Reaching the sample bound makes the
      // reliable protocol hold the writer back (backpressure) instead of dropping lines.
      dds_qset_resource_limits(qos, options.scan_line_max_samples, DDS_LENGTH_UNLIMITED,
                               DDS_LENGTH_UNLIMITED);
      break;
    case QosProfile::telemetry:
      dds_qset_reliability(qos, DDS_RELIABILITY_BEST_EFFORT, 0);
      dds_qset_history(qos, DDS_HISTORY_KEEP_LAST, options.telemetry_depth);
      dds_qset_durability(qos, DDS_DURABILITY_VOLATILE);
      break;
    case QosProfile::node_info:
      dds_qset_reliability(qos, DDS_RELIABILITY_RELIABLE, blocking);
      // Kept to one sample per instance, a reader merges the announcements of two nodes
      // started under one node_id and never sees the second; kept to a few, it gets both.
      dds_qset_history(qos, DDS_HISTORY_KEEP_LAST,
                       side == QosSide::reader ? kNodeInfoReaderDepth : 1);
      dds_qset_durability(qos, DDS_DURABILITY_TRANSIENT_LOCAL);
      break;
  }
  return qos;
}

void QosDeleter::operator()(dds_qos_t* qos) const noexcept {
  if (qos != nullptr) dds_delete_qos(qos);
}

}  // namespace stmarray::dds
