#pragma once
// Named QoS profiles, one per kind of traffic, and the one function that maps them onto DDS.
// No other code in the project sets a QoS policy: topics, writers and readers all take theirs
// from make_qos(), so both ends of a topic always agree (request/offer compatible).
//
//   profile       reliability   history          durability       extra
//   command       reliable      keep-all         volatile         a missed command is a bug
//   status        reliable      keep-all         volatile
//   scan_line     reliable      keep-all         volatile         bounded reader cache
//                                                                 (scan_line_max_samples)
//   telemetry     best-effort   keep-last depth  volatile         never blocks the writer
//   node_info     reliable      keep-last 1      transient-local  late joiners get it; readers
//                               (readers: 8)                      keep a few per instance
//   litho_record  reliable      keep-all         volatile
//
// Every profile also carries liveliness AUTOMATIC with lease liveliness_lease_s (default 1 s):
// a reader's liveliness-changed status drops a writer within about one lease after its process
// stops. Reliable writers block at most max_blocking_time_s when the reader side is full, then
// the write reports a timeout.
//
// Commands are volatile on purpose: replaying old commands to a node that (re)joins would
// re-execute them; the orchestrator waits for a matched reader instead.

#include <cstdint>
#include <memory>

// Forward declaration of Cyclone's opaque QoS type, so this header needs no DDS include.
typedef struct dds_qos dds_qos_t;

namespace stmarray::dds {

enum class QosProfile : std::uint8_t {
  command,       // reliable, keep-all
  status,        // reliable, keep-all
  scan_line,     // reliable, keep-all, large resource limits
  telemetry,     // best-effort, keep-last telemetry_depth (1..8)
  node_info,     // reliable, transient-local, keep-last 1 (readers keep-last 8)
  litho_record,  // reliable, keep-all
};

const char* to_string(QosProfile profile) noexcept;

struct QosOptions {
  double liveliness_lease_s = 1.0;             // (0, 3600]
  std::int32_t telemetry_depth = 4;            // keep-last depth for telemetry, [1, 8]
  std::int32_t scan_line_max_samples = 65536;  // reader cache bound for scan lines, >= 1024
  double max_blocking_time_s = 1.0;            // reliable writer blocking bound, (0, 60]

  // Throws std::invalid_argument naming the field and its valid range.
  void validate() const;
};

// The side a QoS object is for. Profiles are the same on both sides except node_info's
// history: a writer keeps its latest announcement, a reader a few per node_id, so that two
// nodes announcing one id both reach it (Orchestrator: NodeState::conflict).
enum class QosSide : std::uint8_t { writer, reader };  // topics take the writer's
inline constexpr std::int32_t kNodeInfoReaderDepth = 8;

// A new QoS object for `profile`; the caller owns it (dds_delete_qos, or use QosPtr).
// Throws std::invalid_argument if options are out of range.
dds_qos_t* make_qos(QosProfile profile, const QosOptions& options,
                    QosSide side = QosSide::writer);

struct QosDeleter {
  void operator()(dds_qos_t* qos) const noexcept;
};
using QosPtr = std::unique_ptr<dds_qos_t, QosDeleter>;

inline QosPtr make_qos_ptr(QosProfile profile, const QosOptions& options,
                           QosSide side = QosSide::writer) {
  return QosPtr(make_qos(profile, options, side));
}

}  // namespace stmarray::dds
