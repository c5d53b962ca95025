#pragma once
// A Cyclone DDS configuration that keeps all traffic on the loopback interface, and the
// per-test choice of domain id and discovery tag that keeps parallel tests apart.
//
//   interface   127.0.0.1 only (General/Interfaces/NetworkInterface), multicast off
//               (AllowMulticast false), so every packet is a unicast to 127.0.0.1
//   discovery   SPDP unicast to Peer 127.0.0.1 at the well-known ports of participant indices
//               0..max_participant_index (ParticipantIndex auto), so separate processes on
//               one host discover each other without multicast
//   isolation   domain id (port range 7400 + 250 * id + ...) and Discovery/Tag: participants
//               with a different tag ignore each other even on the same domain id
//
// Collision policy for derived ids: derive_domain_id() hashes (name, pid) into [1, 230]
// (0 is left to tools' defaults; Cyclone accepts at most 230, the last whose ports fit in
// 16 bits). With k tests running at once, two share an id with probability ~k^2/460; that is
// harmless because derive_discovery_tag() differs for every (name, pid), so the two domains
// never match each other's participants. They only share the port range, which
// max_participant_index (default 31) leaves room for.
//
// Cyclone 0.10 binds its unicast sockets to the wildcard address (it has no option to bind to
// the interface address), but advertises and sends only on 127.0.0.1, and with multicast off
// it joins no group; see the report of issue 5 for the socket check.

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

namespace stmarray::dds {

inline constexpr std::uint32_t kMaxDomainId = 230;

struct LoopbackOptions {
  std::uint32_t domain_id = 1;  // [0, 230]: network id, sets the ports and the SPDP domain
  std::string discovery_tag;    // empty = none; participants match only with an equal tag
  // Id of the Cyclone domain inside this process when it differs from domain_id
  // (Discovery/ExternalDomainId): lets one process host several participants that talk
  // over loopback as separate hosts would, e.g. a node and an orchestrator in one test.
  std::optional<std::uint32_t> local_domain_id;
  double participant_lease_s = 10.0;         // Discovery/LeaseDuration, (0, 3600]
  std::uint32_t max_participant_index = 31;  // Discovery/MaxAutoParticipantIndex, [0, 119]

  // domain_id and discovery_tag derived from `name` and this process's pid.
  static LoopbackOptions for_name(std::string_view name);

  // Throws std::invalid_argument naming the field and its valid range.
  void validate() const;
};

// The XML configuration for dds_create_domain (also usable as CYCLONEDDS_URI content).
std::string loopback_config_xml(const LoopbackOptions& options);

// Deterministic in (name, pid); result in [1, kMaxDomainId].
std::uint32_t derive_domain_id(std::string_view name, std::uint64_t pid) noexcept;
// "stmarray-<16 hex digits of the name hash>-<pid>".
std::string derive_discovery_tag(std::string_view name, std::uint64_t pid);

}  // namespace stmarray::dds
