// Loopback configuration: the XML says loopback only, and derived domain ids and discovery
// tags stay in range, are deterministic and spread (the collision policy's premises).

#include "core/dds/loopback_config.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <set>
#include <string>

namespace stmarray::dds {
namespace {

bool contains(const std::string& text, const std::string& part) {
  return text.find(part) != std::string::npos;
}

TEST(LoopbackConfig, XmlKeepsTrafficOnLoopback) {
  LoopbackOptions options;
  options.domain_id = 17;
  options.discovery_tag = "stmarray-test-1";
  const std::string xml = loopback_config_xml(options);
  EXPECT_TRUE(contains(xml, "<NetworkInterface address=\"127.0.0.1\" multicast=\"false\"/>"));
  EXPECT_TRUE(contains(xml, "<AllowMulticast>false</AllowMulticast>"));
  EXPECT_TRUE(contains(xml, "<Peer Address=\"127.0.0.1\"/>"));
  EXPECT_TRUE(contains(xml, "<ParticipantIndex>auto</ParticipantIndex>"));
  EXPECT_TRUE(contains(xml, "<MaxAutoParticipantIndex>31</MaxAutoParticipantIndex>"));
  EXPECT_TRUE(contains(xml, "<Tag>stmarray-test-1</Tag>"));
  EXPECT_FALSE(contains(xml, "ExternalDomainId"));
  options.local_domain_id = 18;
  EXPECT_TRUE(contains(loopback_config_xml(options), "<ExternalDomainId>17</ExternalDomainId>"));
}

TEST(LoopbackConfig, InvalidOptionsAreRejected) {
  LoopbackOptions options;
  options.domain_id = 231;
  EXPECT_THROW(loopback_config_xml(options), std::invalid_argument);
  options = LoopbackOptions{};
  options.discovery_tag = "a<b";
  EXPECT_THROW(loopback_config_xml(options), std::invalid_argument);
  options = LoopbackOptions{};
  options.participant_lease_s = 0.0;
  EXPECT_THROW(loopback_config_xml(options), std::invalid_argument);
  options = LoopbackOptions{};
  options.max_participant_index = 120;
  EXPECT_THROW(loopback_config_xml(options), std::invalid_argument);
  options = LoopbackOptions{};
  options.local_domain_id = 300;
  try {
    loopback_config_xml(options);
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_TRUE(contains(e.what(), "local_domain_id = 300")) << e.what();
    EXPECT_TRUE(contains(e.what(), "[0, 230]")) << e.what();
  }
}

TEST(LoopbackConfig, DerivedDomainIdsAreInRangeDeterministicAndSpread) {
  std::set<std::uint32_t> ids;
  int pid_neighbours_equal = 0;
  for (int name = 0; name < 50; ++name) {
    for (std::uint64_t pid = 1000; pid < 1040; ++pid) {
      const std::string n = "Suite.Test" + std::to_string(name);
      const std::uint32_t id = derive_domain_id(n, pid);
      ASSERT_GE(id, 1u);
      ASSERT_LE(id, kMaxDomainId);
      ASSERT_EQ(id, derive_domain_id(n, pid));
      ids.insert(id);
      pid_neighbours_equal += id == derive_domain_id(n, pid + 1);
    }
  }
  // 2000 draws over 230 ids: a uniform hash leaves essentially none unused.
  EXPECT_GE(ids.size(), 225u);
  // Consecutive pids (parallel ctest processes) collide at about the 1/230 chance rate.
  EXPECT_LE(pid_neighbours_equal, 30);
}

TEST(LoopbackConfig, DiscoveryTagsDifferPerNameAndPid) {
  EXPECT_EQ(derive_discovery_tag("A.b", 42), derive_discovery_tag("A.b", 42));
  EXPECT_NE(derive_discovery_tag("A.b", 42), derive_discovery_tag("A.b", 43));
  EXPECT_NE(derive_discovery_tag("A.b", 42), derive_discovery_tag("A.c", 42));
  EXPECT_TRUE(contains(derive_discovery_tag("A.b", 42), "-42"));
  const auto options = LoopbackOptions::for_name("A.b");
  const auto pid = static_cast<std::uint64_t>(::getpid());
  EXPECT_EQ(options.discovery_tag, derive_discovery_tag("A.b", pid));
  EXPECT_EQ(options.domain_id, derive_domain_id("A.b", pid));
}

}  // namespace
}  // namespace stmarray::dds
