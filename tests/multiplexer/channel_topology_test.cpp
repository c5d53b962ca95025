#include "multiplexer/channel_topology.hpp"

#include <gtest/gtest.h>

namespace stmarray::mux {
namespace {

TEST(ChannelTopology, DedicatedIsOneChannelPerTip) {
  const auto t = ChannelTopology::dedicated(5);
  EXPECT_EQ(t.n_tips(), 5);
  EXPECT_EQ(t.n_channels(), 5);
  EXPECT_TRUE(t.is_dedicated());
  EXPECT_EQ(t.max_tips_per_channel(), 1);
  for (int k = 0; k < 5; ++k) {
    EXPECT_EQ(t.channel_of(k), k);
    EXPECT_EQ(t.tips_on(k), std::vector<int>{k});
  }
  EXPECT_NE(t.describe().find("dedicated"), std::string::npos);
}

TEST(ChannelTopology, SharedGroupsConsecutiveTipsAndTheLastChannelMayHoldFewer) {
  const auto t = ChannelTopology::shared(10, 4);
  EXPECT_EQ(t.n_channels(), 3);
  EXPECT_FALSE(t.is_dedicated());
  EXPECT_EQ(t.max_tips_per_channel(), 4);
  EXPECT_EQ(t.tips_on(0), (std::vector<int>{0, 1, 2, 3}));
  EXPECT_EQ(t.tips_on(2), (std::vector<int>{8, 9}));
  EXPECT_EQ(t.channel_of(7), 1);
  EXPECT_EQ(t.channel_of_tip().size(), 10u);
  const std::string d = t.describe();
  EXPECT_NE(d.find("10 tips on 3 channels"), std::string::npos) << d;
  EXPECT_NE(d.find("ch2 = {8,9}"), std::string::npos) << d;
  EXPECT_EQ(ChannelTopology::shared(16, 16).n_channels(), 1);
  EXPECT_EQ(ChannelTopology::shared(3, 8).tips_on(0).size(), 3u);
}

TEST(ChannelTopology, CustomAssignment) {
  const auto t = ChannelTopology::from_assignment({1, 0, 1, 2, 0});
  EXPECT_EQ(t.n_channels(), 3);
  EXPECT_EQ(t.tips_on(0), (std::vector<int>{1, 4}));
  EXPECT_EQ(t.tips_on(1), (std::vector<int>{0, 2}));
  EXPECT_EQ(t.tips_on(2), (std::vector<int>{3}));
  EXPECT_EQ(t.max_tips_per_channel(), 2);
}

TEST(ChannelTopology, RejectsInvalidAssignments) {
  EXPECT_THROW(ChannelTopology::from_assignment({0, 2}), std::invalid_argument);  // 1 empty
  EXPECT_THROW(ChannelTopology::from_assignment({0, -1}), std::invalid_argument);
  EXPECT_THROW(ChannelTopology::from_assignment({}), std::invalid_argument);
  EXPECT_THROW(ChannelTopology::shared(4, 0), std::invalid_argument);
  EXPECT_THROW(ChannelTopology::shared(0, 2), std::invalid_argument);
  EXPECT_THROW(ChannelTopology::dedicated(0), std::invalid_argument);
  const auto t = ChannelTopology::dedicated(2);
  EXPECT_THROW(t.channel_of(2), std::out_of_range);
  EXPECT_THROW(t.tips_on(5), std::out_of_range);
}

}  // namespace
}  // namespace stmarray::mux
