// Message validation: what the wire format cannot express is checked before sending, and the
// error names the field, the value and what would be valid.

#include "core/dds/messages.hpp"

#include <gtest/gtest.h>

#include <limits>
#include <string>

#include "tests/dds/sample_messages.hpp"

namespace stmarray::dds {
namespace {

template <class Msg>
std::string error_of(const Msg& msg) {
  try {
    validate(msg);
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return {};
}

bool contains(const std::string& text, const std::string& part) {
  return text.find(part) != std::string::npos;
}

TEST(Messages, FactoryMessagesAreValid) {
  test::MessageFactory f(1);
  EXPECT_NO_THROW(validate(f.node_info("n", 16)));
  EXPECT_NO_THROW(validate(f.job_command("j")));
  EXPECT_NO_THROW(validate(f.job_status("j", "n")));
  EXPECT_NO_THROW(validate(f.scan_line("j", 0, 0, 0, ScanDirection::forward, 128)));
  EXPECT_NO_THROW(validate(f.telemetry("n", 1, 16)));
  EXPECT_NO_THROW(validate(f.litho_record("j", 0, 0)));
}

TEST(Messages, EmptyKeysAreRejected) {
  test::MessageFactory f(2);
  auto info = f.node_info("", 4);
  EXPECT_TRUE(contains(error_of(info), "NodeInfo.node_id is a key"));
  auto status = f.job_status("job", "");
  EXPECT_TRUE(contains(error_of(status), "JobStatus.node_id"));
  auto command = f.job_command("");
  EXPECT_TRUE(contains(error_of(command), "JobCommand.job_id"));
}

TEST(Messages, PerTipArraysMustMatchTheTipCount) {
  test::MessageFactory f(3);
  auto info = f.node_info("n", 4);
  info.tip_positions.pop_back();
  const std::string e = error_of(info);
  EXPECT_TRUE(contains(e, "tip_positions has 3 entries")) << e;
  EXPECT_TRUE(contains(e, "tip_ids.size() = 4")) << e;
  info = f.node_info("n", 4);
  info.channel_of_tip[2] = 2;  // n_channels = 2
  EXPECT_TRUE(contains(error_of(info), "channel_of_tip[2] = 2 is outside [0, n_channels = 2)"));
  info.tip_positions.clear();  // empty is allowed
  info.channel_of_tip.clear();
  EXPECT_NO_THROW(validate(info));

  auto telemetry = f.telemetry("n", 0, 16);
  telemetry.mode.resize(15);
  EXPECT_TRUE(contains(error_of(telemetry), "Telemetry.mode has 15 entries"));
  telemetry.mode.clear();
  EXPECT_NO_THROW(validate(telemetry));
}

TEST(Messages, ScanLineChannelsAreEmptyOrOneValuePerPixel) {
  test::MessageFactory f(4);
  auto line = f.scan_line("j", 1, 0, 3, ScanDirection::backward, 64);
  line.didz_A_per_m.resize(63);
  const std::string e = error_of(line);
  EXPECT_TRUE(contains(e, "ScanLine.didz_A_per_m has 63 entries")) << e;
  EXPECT_TRUE(contains(e, "pixels = 64")) << e;
  line.didz_A_per_m.clear();
  EXPECT_NO_THROW(validate(line));
}

TEST(Messages, RangesAreChecked) {
  test::MessageFactory f(5);
  auto status = f.job_status("j", "n");
  status.progress = 1.01;
  EXPECT_TRUE(contains(error_of(status), "progress = 1.01"));
  status.progress = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(error_of(status).empty());
  auto command = f.job_command("j");
  command.scan.overlap = 1.0;
  EXPECT_TRUE(contains(error_of(command), "overlap = 1.0"));
  command = f.job_command("j");
  command.values.push_back({"", 1.0});
  EXPECT_TRUE(contains(error_of(command), "empty key"));
  auto record = f.litho_record("j", 0, 1);
  record.dose_C = -1e-12;
  EXPECT_TRUE(contains(error_of(record), "dose_C"));
  record = f.litho_record("j", 0, 1);
  record.end_time_s = record.start_time_s - 1.0;
  EXPECT_TRUE(contains(error_of(record), "before start_time_s"));
}

}  // namespace
}  // namespace stmarray::dds
