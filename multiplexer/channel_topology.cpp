#include "multiplexer/channel_topology.hpp"

#include <algorithm>
#include <sstream>
#include <stdexcept>

namespace stmarray::mux {

ChannelTopology ChannelTopology::dedicated(Eigen::Index n_tips) {
  if (n_tips < 1) {
    std::ostringstream m;
    m << "ChannelTopology::dedicated: n_tips = " << n_tips << " is invalid; it must be >= 1";
    throw std::invalid_argument(m.str());
  }
  return shared(n_tips, 1);
}

ChannelTopology ChannelTopology::shared(Eigen::Index n_tips, Eigen::Index tips_per_channel) {
  if (n_tips < 1) {
    std::ostringstream m;
    m << "ChannelTopology::shared: n_tips = " << n_tips << " is invalid; it must be >= 1";
    throw std::invalid_argument(m.str());
  }
  if (tips_per_channel < 1) {
    std::ostringstream m;
    m << "ChannelTopology::shared: tips_per_channel = " << tips_per_channel
      << " is invalid; it must be >= 1";
    throw std::invalid_argument(m.str());
  }
  std::vector<int> assignment(static_cast<std::size_t>(n_tips));
  for (Eigen::Index k = 0; k < n_tips; ++k) {
    assignment[static_cast<std::size_t>(k)] = static_cast<int>(k / tips_per_channel);
  }
  return from_assignment(assignment);
}

ChannelTopology ChannelTopology::from_assignment(const std::vector<int>& channel_of_tip) {
  if (channel_of_tip.empty()) {
    throw std::invalid_argument(
        "ChannelTopology::from_assignment: channel_of_tip is empty; give one channel per tip");
  }
  int max_channel = -1;
  for (std::size_t k = 0; k < channel_of_tip.size(); ++k) {
    if (channel_of_tip[k] < 0) {
      std::ostringstream m;
      m << "ChannelTopology::from_assignment: tip " << k << " has channel " << channel_of_tip[k]
        << "; channel indices must be >= 0";
      throw std::invalid_argument(m.str());
    }
    max_channel = std::max(max_channel, channel_of_tip[k]);
  }
  ChannelTopology t;
  t.channel_of_ = channel_of_tip;
  t.tips_of_.assign(static_cast<std::size_t>(max_channel) + 1, {});
  for (std::size_t k = 0; k < channel_of_tip.size(); ++k) {
    t.tips_of_[static_cast<std::size_t>(channel_of_tip[k])].push_back(static_cast<int>(k));
  }
  for (std::size_t c = 0; c < t.tips_of_.size(); ++c) {
    if (t.tips_of_[c].empty()) {
      std::ostringstream m;
      m << "ChannelTopology::from_assignment: channel " << c << " of 0.." << max_channel
        << " has no tips; channels must be numbered 0..n_channels-1 without gaps";
      throw std::invalid_argument(m.str());
    }
  }
  return t;
}

Eigen::Index ChannelTopology::max_tips_per_channel() const noexcept {
  std::size_t m = 0;
  for (const auto& tips : tips_of_) m = std::max(m, tips.size());
  return static_cast<Eigen::Index>(m);
}

std::string ChannelTopology::describe() const {
  std::ostringstream s;
  s << n_tips() << " tips on " << n_channels() << " channel" << (n_channels() == 1 ? "" : "s");
  if (n_tips() == 0) return s.str();
  if (is_dedicated()) {
    s << " (dedicated: one preamp per tip)";
    return s.str();
  }
  s << " (shared, up to " << max_tips_per_channel() << " tips per channel):";
  constexpr std::size_t kShown = 8;
  for (std::size_t c = 0; c < tips_of_.size() && c < kShown; ++c) {
    s << (c ? "; " : " ") << "ch" << c << " = {";
    for (std::size_t i = 0; i < tips_of_[c].size(); ++i) s << (i ? "," : "") << tips_of_[c][i];
    s << "}";
  }
  if (tips_of_.size() > kShown) s << "; ... (" << tips_of_.size() - kShown << " more)";
  return s.str();
}

}  // namespace stmarray::mux
