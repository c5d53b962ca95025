#pragma once
// Which tip's current sums into which current channel (preamp).
//   dedicated(n):    tip k -> channel k
//   shared(n, m):    tips [m c, m c + m) -> channel c (the last channel may hold fewer)
//   custom:          any assignment, every channel non-empty
//
// Not a per-sample object: the engine reads it once to build its channel sums. tips_on(c) lists
// tips in ascending order. dedicated / shared need n_tips >= 1 (and tips_per_channel >= 1);
// every factory throws std::invalid_argument naming the bad value.

#include <Eigen/Core>
#include <string>
#include <vector>

namespace stmarray::mux {

class ChannelTopology {
 public:
  ChannelTopology() = default;
  static ChannelTopology dedicated(Eigen::Index n_tips);
  static ChannelTopology shared(Eigen::Index n_tips, Eigen::Index tips_per_channel);
  // channel_of_tip[k] in [0, n_channels); throws if a channel is empty or an index is invalid.
  static ChannelTopology from_assignment(const std::vector<int>& channel_of_tip);

  Eigen::Index n_tips() const noexcept { return static_cast<Eigen::Index>(channel_of_.size()); }
  Eigen::Index n_channels() const noexcept { return static_cast<Eigen::Index>(tips_of_.size()); }
  int channel_of(Eigen::Index tip) const { return channel_of_.at(tip); }
  const std::vector<int>& channel_of_tip() const noexcept { return channel_of_; }
  const std::vector<int>& tips_on(Eigen::Index channel) const { return tips_of_.at(channel); }
  Eigen::Index max_tips_per_channel() const noexcept;
  bool is_dedicated() const noexcept { return n_channels() == n_tips(); }
  std::string describe() const;

 private:
  std::vector<int> channel_of_;
  std::vector<std::vector<int>> tips_of_;
};

}  // namespace stmarray::mux
