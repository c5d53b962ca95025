#include "core/dds/loopback_config.hpp"

#include <unistd.h>

#include <cstdio>
#include <sstream>
#include <stdexcept>

namespace stmarray::dds {
namespace {

std::uint64_t fnv1a64(std::string_view text) noexcept {
  std::uint64_t h = 0xcbf29ce484222325ull;
  for (unsigned char c : text) {
    h ^= c;
    h *= 0x100000001b3ull;
  }
  return h;
}

// splitmix64 finaliser: spreads consecutive pids over the whole range.
std::uint64_t mix64(std::uint64_t x) noexcept {
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}

bool is_xml_safe(const std::string& text) {
  for (char c : text) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '-' || c == '_' || c == '.' || c == '/' || c == ':';
    if (!ok) return false;
  }
  return true;
}

}  // namespace

LoopbackOptions LoopbackOptions::for_name(std::string_view name) {
  const auto pid = static_cast<std::uint64_t>(::getpid());
  LoopbackOptions options;
  options.domain_id = derive_domain_id(name, pid);
  options.discovery_tag = derive_discovery_tag(name, pid);
  return options;
}

void LoopbackOptions::validate() const {
  if (domain_id > kMaxDomainId) {
    throw std::invalid_argument("LoopbackOptions.domain_id = " + std::to_string(domain_id) +
                                " must be in [0, " + std::to_string(kMaxDomainId) + "]");
  }
  if (local_domain_id && *local_domain_id > kMaxDomainId) {
    throw std::invalid_argument(
        "LoopbackOptions.local_domain_id = " + std::to_string(*local_domain_id) +
        " must be in [0, " + std::to_string(kMaxDomainId) + "]");
  }
  if (!is_xml_safe(discovery_tag)) {
    throw std::invalid_argument("LoopbackOptions.discovery_tag = '" + discovery_tag +
                                "' may contain only letters, digits and - _ . / :");
  }
  if (!(participant_lease_s > 0.0 && participant_lease_s <= 3600.0)) {
    throw std::invalid_argument("LoopbackOptions.participant_lease_s = " +
                                std::to_string(participant_lease_s) + " must be in (0, 3600] s");
  }
  if (max_participant_index > 119) {
    throw std::invalid_argument("LoopbackOptions.max_participant_index = " +
                                std::to_string(max_participant_index) + " must be in [0, 119]");
  }
}

std::string loopback_config_xml(const LoopbackOptions& options) {
  options.validate();
  char lease[32];
  std::snprintf(lease, sizeof lease, "%.6f s", options.participant_lease_s);
  std::ostringstream xml;
  xml << "<CycloneDDS xmlns=\"https://cdds.io/config\">"
      << "<Domain Id=\"any\">"
      << "<General>"
      << "<Interfaces><NetworkInterface address=\"127.0.0.1\" multicast=\"false\"/></Interfaces>"
      << "<AllowMulticast>false</AllowMulticast>"
      << "<MulticastRecvNetworkInterfaceAddresses>none</MulticastRecvNetworkInterfaceAddresses>"
      << "</General>"
      << "<Discovery>";
  if (!options.discovery_tag.empty()) xml << "<Tag>" << options.discovery_tag << "</Tag>";
  if (options.local_domain_id && *options.local_domain_id != options.domain_id) {
    xml << "<ExternalDomainId>" << options.domain_id << "</ExternalDomainId>";
  }
  xml << "<ParticipantIndex>auto</ParticipantIndex>"
      << "<MaxAutoParticipantIndex>" << options.max_participant_index
      << "</MaxAutoParticipantIndex>"
      << "<Peers><Peer Address=\"127.0.0.1\"/></Peers>"
      << "<LeaseDuration>" << lease << "</LeaseDuration>"
      << "</Discovery>"
      << "</Domain>"
      << "</CycloneDDS>";
  return xml.str();
}

std::uint32_t derive_domain_id(std::string_view name, std::uint64_t pid) noexcept {
  const std::uint64_t h = mix64(fnv1a64(name) ^ mix64(pid));
  return 1u + static_cast<std::uint32_t>(h % kMaxDomainId);
}

std::string derive_discovery_tag(std::string_view name, std::uint64_t pid) {
  char hex[17];
  std::snprintf(hex, sizeof hex, "%016llx", static_cast<unsigned long long>(fnv1a64(name)));
  return std::string("stmarray-") + hex + "-" + std::to_string(pid);
}

}  // namespace stmarray::dds
