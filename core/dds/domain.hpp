#pragma once
// One Cyclone DDS domain and a participant in it, created together and deleted together.
//
//   Domain(LoopbackOptions)          loopback-only configuration (loopback_config.hpp)
//   Domain(domain_id, config_xml)    any configuration, e.g. one node per host
//
// Destroying the Domain deletes the participant and, recursively, every topic, writer, reader
// and waitset created under it; endpoint wrappers destroyed afterwards find their handles
// already gone and do nothing. A Cyclone domain id can exist once per process: creating a
// second Domain with the same local id throws (use LoopbackOptions::local_domain_id for a
// second participant that should look like another host).

#include <cstdint>
#include <string>

#include "core/dds/loopback_config.hpp"

namespace stmarray::dds {

// An opaque DDS entity handle (Cyclone's dds_entity_t): > 0 when valid.
using EntityHandle = std::int32_t;

class Domain {
 public:
  explicit Domain(const LoopbackOptions& options);
  // domain_id: the id inside this process; config_xml: Cyclone XML (or a file URI list).
  Domain(std::uint32_t domain_id, const std::string& config_xml);
  ~Domain();
  Domain(const Domain&) = delete;
  Domain& operator=(const Domain&) = delete;
  Domain(Domain&& other) noexcept;
  Domain& operator=(Domain&& other) noexcept;

  std::uint32_t domain_id() const noexcept { return domain_id_; }
  EntityHandle participant() const noexcept { return participant_; }
  const std::string& config_xml() const noexcept { return config_xml_; }

 private:
  void release() noexcept;

  std::uint32_t domain_id_ = 0;
  std::string config_xml_;
  EntityHandle domain_ = 0;
  EntityHandle participant_ = 0;
};

}  // namespace stmarray::dds
