#include "multiplexer/tone_dealing.hpp"

#include <algorithm>
#include <stdexcept>
#include <string>

namespace stmarray::mux {

namespace {
const std::vector<int>& around(const Neighbours& neighbours, int k) {
  static const std::vector<int> none;
  return static_cast<std::size_t>(k) < neighbours.size() ? neighbours[static_cast<std::size_t>(k)] : none;
}
}  // namespace

std::vector<int> channel_colours(const ChannelTopology& topology, const Neighbours& neighbours,
                                 int& n_colours) {
  const Eigen::Index n_ch = topology.n_channels();
  std::vector<int> colour(static_cast<std::size_t>(n_ch), -1);
  n_colours = 1;
  std::vector<char> taken;
  for (Eigen::Index c = 0; c < n_ch; ++c) {
    // Colours so far are below n_colours, so one more is always free (O(tips), not O(channels^2)).
    taken.assign(static_cast<std::size_t>(n_colours) + 1, 0);
    for (int k : topology.tips_on(c))
      for (int q : around(neighbours, k)) {
        const int d = topology.channel_of(q);
        if (d != c && colour[static_cast<std::size_t>(d)] >= 0)
          taken[static_cast<std::size_t>(colour[static_cast<std::size_t>(d)])] = 1;
      }
    int col = 0;
    while (taken[static_cast<std::size_t>(col)]) ++col;
    colour[static_cast<std::size_t>(c)] = col;
    n_colours = std::max(n_colours, col + 1);
  }
  return colour;
}

int tones_needed(const ChannelTopology& topology, const Neighbours& neighbours, bool disjoint) {
  const auto per = static_cast<int>(topology.max_tips_per_channel());
  int n = per;
  const bool any = std::any_of(neighbours.begin(), neighbours.end(),
                               [](const std::vector<int>& v) { return !v.empty(); });
  if (any) n = std::max(n, 2);
  if (disjoint) {
    int colours = 1;
    channel_colours(topology, neighbours, colours);
    n = std::max(n, colours * per);
  }
  return n;
}

std::vector<int> deal_tones(const ChannelTopology& topology, const Neighbours& neighbours,
                            int n_tones) {
  const auto per = static_cast<int>(topology.max_tips_per_channel());
  if (n_tones < per)
    throw std::invalid_argument("deal_tones: " + std::to_string(n_tones) +
                                " tones cannot give a channel of " + std::to_string(per) +
                                " tips distinct tones");
  const Eigen::Index n_ch = topology.n_channels();
  std::vector<int> tone(static_cast<std::size_t>(topology.n_tips()), -1);
  int n_colours = 1;
  const std::vector<int> colour = channel_colours(topology, neighbours, n_colours);
  if (n_colours > 1 && n_tones >= n_colours * per) {
    for (Eigen::Index c = 0; c < n_ch; ++c) {
      const std::vector<int>& on = topology.tips_on(c);
      for (std::size_t j = 0; j < on.size(); ++j)
        tone[static_cast<std::size_t>(on[j])] =
            colour[static_cast<std::size_t>(c)] + n_colours * static_cast<int>(j);
    }
    return tone;
  }
  for (Eigen::Index c = 0; c < n_ch; ++c) {
    const std::vector<int>& on = topology.tips_on(c);
    int best_r = 0, best_clash = -1;
    for (int r = 0; r < n_tones && best_clash != 0; ++r) {
      int clash = 0;
      for (std::size_t j = 0; j < on.size(); ++j) {
        const int t = (static_cast<int>(j) + r) % n_tones;
        for (int q : around(neighbours, on[j])) clash += tone[static_cast<std::size_t>(q)] == t;
      }
      if (best_clash < 0 || clash < best_clash) {
        best_clash = clash;
        best_r = r;
      }
    }
    for (std::size_t j = 0; j < on.size(); ++j)
      tone[static_cast<std::size_t>(on[j])] = (static_cast<int>(j) + best_r) % n_tones;
  }
  return tone;
}

std::vector<int> tones_for_tip_counts(const ChannelTopology& topology, const Neighbours& neighbours,
                                      bool disjoint, int max_tones) {
  const auto per = static_cast<int>(topology.max_tips_per_channel());
  const int tones = tones_needed(topology, neighbours, disjoint);
  if ((tones == per && !disjoint) || tones > max_tones) return {};
  std::vector<int> out;
  bool more = tones != per;
  for (int k = 1; k < per; ++k) {
    out.push_back(tones_needed(ChannelTopology::shared(topology.n_tips(), k), neighbours, disjoint));
    more = more || out.back() != k;
  }
  out.push_back(tones);
  if (!more) out.clear();
  return out;
}

}  // namespace stmarray::mux
