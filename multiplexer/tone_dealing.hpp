#pragma once
// Which tip of a channel topology takes which tone of a frequency plan.
//
// A tip's actuator also moves its grid neighbours (mechanical crosstalk), which puts its tone on
// their junctions and so on their channels. Every channel's tips get distinct tones; beyond that:
//   disjoint  when the plan has a tone set per colour of the channel adjacency (channels are
//             adjacent when one holds a grid neighbour of a tip of the other; K >= colours x the
//             largest channel): adjacent channels share no tone, so a leak reaches another
//             channel only at a tone no tip there demodulates. Colour s takes tones s, s + C,
//             s + 2C, ... (interleaved across the band).
//   rotated   otherwise: every channel uses the same K tones, slot j of channel c taking tone
//             (j + r_c) mod K, r_c chosen channel by channel (in order) for the fewest grid
//             neighbours already dealt the same tone (the smallest such r_c: without neighbours
//             slot j takes tone j). A leak then still meets its tone at some tip of the other
//             channel, but never at the neighbour it moves.
// Deterministic; O(tips x neighbours x K).

#include <vector>

#include "multiplexer/channel_topology.hpp"

namespace stmarray::mux {

// neighbours[k]: tips next to tip k (indices into the topology), possibly empty.
using Neighbours = std::vector<std::vector<int>>;

// Greedy colouring of the channels (adjacent channels differ), in channel order.
std::vector<int> channel_colours(const ChannelTopology& topology, const Neighbours& neighbours,
                                 int& n_colours);

// The tone count a plan needs: the largest channel, at least 2 when any tip has a neighbour (one
// tone cannot differ between neighbours), and with `disjoint` colours x the largest channel.
int tones_needed(const ChannelTopology& topology, const Neighbours& neighbours, bool disjoint);

// For a refusal that counts tips: the tones channels of k = 1..per tips need (per the largest
// channel), each laid out as ChannelTopology::shared(n_tips, k) lays them (as Array.simulated
// builds them), the last the topology's own. Fewer tips per channel can need more tones: with
// disjoint sets, 9 tips on one channel need 9, but 4 per channel need 8. Empty when every k
// needs k tones (tones count tips), or past max_tones (the request is invalid anyway).
std::vector<int> tones_for_tip_counts(const ChannelTopology& topology, const Neighbours& neighbours,
                                      bool disjoint, int max_tones);

// Per tip, the index of its tone among n_tones (>= the largest channel; throws
// std::invalid_argument otherwise).
std::vector<int> deal_tones(const ChannelTopology& topology, const Neighbours& neighbours,
                            int n_tones);

}  // namespace stmarray::mux
