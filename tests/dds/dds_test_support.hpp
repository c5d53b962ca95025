#pragma once
// Helpers shared by the tests/dds suites: a loopback domain per test (its own domain id and
// discovery tag derived from the test's name and the pid), and a monotonic clock.

#include <gtest/gtest.h>

#include <chrono>
#include <cstdint>
#include <string>

#include "core/dds/loopback_config.hpp"

namespace stmarray::dds::test {

// "Suite.Name" of the running test.
inline std::string current_test_name() {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  return info == nullptr ? std::string("no-test")
                         : std::string(info->test_suite_name()) + "." + info->name();
}

// Options for this test's domain. `local_index` > 0 gives a second (third, ...) Cyclone domain
// in this process that joins the same network domain as another host would.
inline LoopbackOptions test_loopback(std::uint32_t local_index = 0) {
  LoopbackOptions options = LoopbackOptions::for_name(current_test_name());
  if (local_index > 0) {
    options.local_domain_id = (options.domain_id + local_index) % (kMaxDomainId + 1);
  }
  return options;
}

inline double now_s() {
  using clock = std::chrono::steady_clock;
  return std::chrono::duration<double>(clock::now().time_since_epoch()).count();
}

}  // namespace stmarray::dds::test
