// Which tip takes which tone of a frequency plan (ArrayEngine::apply_frequency_plan). An
// actuator's motion reaches its grid neighbours' junctions, so its tone appears on their
// channels: neighbours on different channels must not share a tone, and with enough tones
// (frequency_plan_request(true)) channels holding neighbours share no tone at all.

#include <gtest/gtest.h>

#include <algorithm>
#include <memory>
#include <set>
#include <vector>

#include "core/engine/array_engine.hpp"
#include "multiplexer/frequency_planner.hpp"
#include "sim/surface.hpp"
#include "tips/simulated_tip_bank.hpp"

namespace stmarray::engine {
namespace {

struct Rig {
  std::shared_ptr<tips::SimulatedTipBank> bank;
  std::unique_ptr<ArrayEngine> engine;
};

Rig make(Eigen::Index n, Eigen::Index per_channel, int grid_cols) {
  tips::SimulatedTipBankConfig c;
  c.n_tips = n;
  c.topology = per_channel > 1 ? mux::ChannelTopology::shared(n, per_channel)
                               : mux::ChannelTopology::dedicated(n);
  c.grid_cols = grid_cols;
  c.seed = 5;
  Rig r;
  r.bank = std::make_shared<tips::SimulatedTipBank>(
      c, std::make_shared<sim::CorrugatedSurface>(sim::CorrugatedSurface::Params{}));
  r.engine = std::make_unique<ArrayEngine>(r.bank);
  return r;
}

mux::FrequencyPlan plan_for(const ArrayEngine& e, bool disjoint, double band_hi_hz) {
  mux::FrequencyPlanRequest q = e.frequency_plan_request(disjoint);
  q.band_lo_hz = 2000.0;
  q.band_hi_hz = band_hi_hz;
  return mux::plan_frequencies(q);
}

// Every channel's tips have distinct tones, all from the plan.
void expect_distinct_per_channel(const Rig& r, const mux::FrequencyPlan& plan) {
  const mux::ChannelTopology& topo = r.bank->topology();
  for (Eigen::Index c = 0; c < topo.n_channels(); ++c) {
    std::set<double> seen;
    for (int k : topo.tips_on(c)) {
      const double f = r.engine->modulation_frequency_hz(k);
      EXPECT_NE(std::find(plan.frequencies_hz.begin(), plan.frequencies_hz.end(), f),
                plan.frequencies_hz.end());
      EXPECT_TRUE(seen.insert(f).second) << "channel " << c << " uses " << f << " Hz twice";
    }
  }
}

int neighbour_pairs_sharing_a_tone(const Rig& r) {
  int n = 0;
  for (Eigen::Index k = 0; k < r.bank->n_tips(); ++k)
    for (int q : r.bank->neighbours(k))
      n += r.engine->modulation_frequency_hz(k) == r.engine->modulation_frequency_hz(q);
  return n;
}

TEST(ToneAssignment, NeighboursOnDifferentChannelsGetDifferentTones) {
  // 16 tips, channels of 4 along the rows of a 4-column grid: tip j of a channel sits right
  // above tip j of the next one, so "slot j gets tone j" would pair every vertical neighbour.
  Rig r = make(16, 4, 4);
  const mux::FrequencyPlan plan = plan_for(*r.engine, false, 9000.0);
  ASSERT_EQ(plan.frequencies_hz.size(), 4u);
  r.engine->apply_frequency_plan(plan);
  expect_distinct_per_channel(r, plan);
  EXPECT_EQ(neighbour_pairs_sharing_a_tone(r), 0);
  EXPECT_EQ(r.bank->neighbours(5), (std::vector<int>{1, 9, 4, 6}));
}

TEST(ToneAssignment, DisjointToneSetsForChannelsHoldingNeighbours) {
  Rig r = make(16, 4, 4);
  const mux::FrequencyPlanRequest q = r.engine->frequency_plan_request(true);
  EXPECT_EQ(q.tips_per_channel, 8);  // rows alternate between two colours
  const mux::FrequencyPlan plan = plan_for(*r.engine, true, 20000.0);
  r.engine->apply_frequency_plan(plan);
  expect_distinct_per_channel(r, plan);
  const mux::ChannelTopology& topo = r.bank->topology();
  for (Eigen::Index k = 0; k < 16; ++k)
    for (int q2 : r.bank->neighbours(k)) {
      if (topo.channel_of(q2) == topo.channel_of(static_cast<int>(k))) continue;
      for (int m : topo.tips_on(topo.channel_of(q2)))
        EXPECT_NE(r.engine->modulation_frequency_hz(m), r.engine->modulation_frequency_hz(k))
            << "tip " << k << "'s tone reaches tip " << q2 << "'s channel, where tip " << m
            << " demodulates it";
    }
}

TEST(ToneAssignment, DedicatedNeighboursAlternateAndALoneTipKeepsOneTone) {
  Rig r = make(9, 1, 3);
  const mux::FrequencyPlan plan = plan_for(*r.engine, false, 9000.0);
  ASSERT_EQ(plan.frequencies_hz.size(), 2u);  // one tone per channel cannot alternate
  r.engine->apply_frequency_plan(plan);
  EXPECT_EQ(neighbour_pairs_sharing_a_tone(r), 0);  // a checkerboard

  Rig one = make(1, 1, 0);
  EXPECT_EQ(one.engine->frequency_plan_request(false).tips_per_channel, 1);
  EXPECT_EQ(one.engine->frequency_plan_request(true).tips_per_channel, 1);
}

}  // namespace
}  // namespace stmarray::engine
