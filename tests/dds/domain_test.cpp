// Domain RAII and isolation on the wire: one Cyclone domain per local id, different discovery
// tags never match even on one domain id, and the sockets a domain opens are loopback
// (sending) or wildcard on the domain's own ports (receiving).

#include "core/dds/domain.hpp"

#include <dirent.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdio>
#include <fstream>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "core/dds/dds_error.hpp"
#include "core/dds/endpoints.hpp"
#include "tests/dds/dds_test_support.hpp"

namespace stmarray::dds {
namespace {

using test::test_loopback;

TEST(Domain, SecondDomainWithTheSameLocalIdIsRefused) {
  Domain first(test_loopback());
  EXPECT_GT(first.participant(), 0);
  EXPECT_THROW(Domain second(test_loopback()), DdsError);
  Domain other_local(test_loopback(1));  // same network domain, other local id: fine
  EXPECT_GT(other_local.participant(), 0);
}

// Two "tests" that drew the same domain id but have different tags: they must never match.
// The same pair with equal tags matches (the control).
TEST(Domain, DifferentTagsOnOneDomainIdNeverMatch) {
  LoopbackOptions a = test_loopback(0);
  LoopbackOptions b = test_loopback(1);
  b.discovery_tag = a.discovery_tag + "-other";
  LoopbackOptions c = test_loopback(2);  // same tag as a
  Domain domain_a(a);
  Domain domain_b(b);
  Domain domain_c(c);
  Topic<TelemetryMsg> topic_a(domain_a);
  Topic<TelemetryMsg> topic_b(domain_b);
  Topic<TelemetryMsg> topic_c(domain_c);
  Writer<TelemetryMsg> writer(topic_a);
  Reader<TelemetryMsg> foreign(topic_b);
  Reader<TelemetryMsg> same(topic_c);
  ASSERT_TRUE(same.wait_for_publications(1, 10.0)) << "control: equal tags must match";
  EXPECT_FALSE(foreign.wait_for_publications(1, 1.5));
  EXPECT_EQ(writer.matched_subscriptions().current_count, 1);
}

struct UdpSocket {
  std::string local_ip;  // dotted quad
  unsigned port = 0;
};

// UDP sockets of this process, from /proc/self/fd and /proc/self/net/udp{,6}.
std::vector<UdpSocket> own_udp_sockets(bool ipv6) {
  std::set<std::string> inodes;
  if (DIR* dir = opendir("/proc/self/fd")) {
    while (dirent* e = readdir(dir)) {
      char target[128];
      const std::string path = std::string("/proc/self/fd/") + e->d_name;
      const ssize_t n = readlink(path.c_str(), target, sizeof target - 1);
      if (n <= 0) continue;
      target[n] = '\0';
      std::string t(target);
      if (t.rfind("socket:[", 0) == 0) inodes.insert(t.substr(8, t.size() - 9));
    }
    closedir(dir);
  }
  std::vector<UdpSocket> out;
  std::ifstream table(ipv6 ? "/proc/self/net/udp6" : "/proc/self/net/udp");
  std::string line;
  std::getline(table, line);  // header
  while (std::getline(table, line)) {
    std::istringstream fields(line);
    std::string slot, local, remote, state, queues, timer, retr, uid, timeout, inode;
    fields >> slot >> local >> remote >> state >> queues >> timer >> retr >> uid >> timeout >>
        inode;
    if (!inodes.count(inode)) continue;
    UdpSocket s;
    const auto colon = local.find(':');
    s.port = static_cast<unsigned>(std::stoul(local.substr(colon + 1), nullptr, 16));
    if (!ipv6) {
      const unsigned long ip = std::stoul(local.substr(0, colon), nullptr, 16);  // little endian
      char dotted[32];
      std::snprintf(dotted, sizeof dotted, "%lu.%lu.%lu.%lu", ip & 0xff, (ip >> 8) & 0xff,
                    (ip >> 16) & 0xff, (ip >> 24) & 0xff);
      s.local_ip = dotted;
    } else {
      s.local_ip = local.substr(0, colon);
    }
    out.push_back(s);
  }
  return out;
}

TEST(Domain, SocketsAreLoopbackForSendingAndWildcardOnlyForDomainPorts) {
  const LoopbackOptions options = test_loopback();
  Domain domain(options);
  const auto sockets = own_udp_sockets(false);
  EXPECT_TRUE(own_udp_sockets(true).empty()) << "no IPv6 sockets";
  ASSERT_FALSE(sockets.empty());
  // DDSI port mapping: 7400 + 250 * domain + {10, 11} + 2 * participant index.
  const unsigned base = 7400 + 250 * options.domain_id;
  int loopback = 0;
  for (const auto& s : sockets) {
    SCOPED_TRACE(s.local_ip + ":" + std::to_string(s.port));
    if (s.local_ip == "127.0.0.1") {
      ++loopback;
      continue;
    }
    // Cyclone 0.10 binds its receive sockets to the wildcard; nothing else is allowed.
    EXPECT_EQ(s.local_ip, "0.0.0.0");
    EXPECT_GE(s.port, base + 10);
    EXPECT_LE(s.port, base + 11 + 2 * options.max_participant_index);
  }
  EXPECT_GE(loopback, 1) << "the transmit socket is bound to 127.0.0.1";
  std::printf(
      "[ measure  ] %zu UDP sockets: %d bound to 127.0.0.1, the rest 0.0.0.0 on ports "
      "%u..%u\n",
      sockets.size(), loopback, base + 10, base + 11 + 2 * options.max_participant_index);
}

}  // namespace
}  // namespace stmarray::dds
