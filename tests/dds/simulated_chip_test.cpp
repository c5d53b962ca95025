// SimulatedChip (a node's part of a simulated array) deals shared-channel tones over the whole
// chip, like ArrayEngine deals a plan: grid neighbours on different channels get different
// tones, tones stay off the actuator's resonance, and every split of the chip across nodes gives
// its tips the tones of the whole chip. Channels of more than 8 tips get a scaled preamp gain.

#include "core/dds/simulated_chip.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <set>
#include <vector>

namespace stmarray::dds {
namespace {

SimulatedChipSpec shared_chip(int n, int per_channel, int cols) {
  SimulatedChipSpec s;
  s.n_tips_total = n;
  s.grid_cols = cols;
  s.channels = ChipChannels::shared;
  s.tips_per_channel = per_channel;
  s.seed = 3;
  return s;
}

std::vector<double> tones_of(const SimulatedChip& chip) {
  std::vector<double> f;
  for (Eigen::Index k = 0; k < chip.engine().n_tips(); ++k) f.push_back(chip.engine().modulation_frequency_hz(k));
  return f;
}

TEST(SimulatedChip, SharedTonesAreDealtAroundNeighboursAndOffTheResonanceOnEveryNode) {
  const SimulatedChipSpec spec = shared_chip(16, 4, 4);  // channels along the grid's rows
  const SimulatedChip whole(spec, 0, 16);
  const std::vector<double> f = tones_of(whole);
  const mux::Neighbours nb = tips::grid_neighbours(0, 16, 4);
  int shared_pairs = 0;
  for (int k = 0; k < 16; ++k) {
    EXPECT_GE(std::abs(f[static_cast<std::size_t>(k)] - 4000.0), 500.0) << "tip " << k;  // piezotube
    for (int q : nb[static_cast<std::size_t>(k)]) shared_pairs += f[static_cast<std::size_t>(k)] == f[static_cast<std::size_t>(q)];
  }
  EXPECT_EQ(shared_pairs, 0);
  for (int c = 0; c < 4; ++c) {
    std::set<double> on(f.begin() + 4 * c, f.begin() + 4 * c + 4);
    EXPECT_EQ(on.size(), 4u) << "channel " << c;
  }
  // Two nodes of 8 tips each: the same tones as the whole chip.
  const std::vector<double> a = tones_of(SimulatedChip(spec, 0, 8)), b = tones_of(SimulatedChip(spec, 8, 8));
  for (int k = 0; k < 8; ++k) {
    EXPECT_EQ(a[static_cast<std::size_t>(k)], f[static_cast<std::size_t>(k)]);
    EXPECT_EQ(b[static_cast<std::size_t>(k)], f[static_cast<std::size_t>(8 + k)]);
  }
}

TEST(SimulatedChip, ChannelsOfMoreThanEightTipsGetAScaledPreampGain) {
  SimulatedChipSpec spec = shared_chip(16, 16, 4);
  spec.band_hi_hz = 40000.0;
  spec.lock_in.lpf_cutoff_hz = 100.0;
  const SimulatedChip chip(spec, 0, 16);
  EXPECT_DOUBLE_EQ(chip.bank().config().preamp.gain_V_per_A, 4.0 / (16 * 1e-9));
  const SimulatedChip small(shared_chip(8, 4, 4), 0, 8);
  EXPECT_DOUBLE_EQ(small.bank().config().preamp.gain_V_per_A, 1e9);
}

TEST(SimulatedChip, EverySplitOfAChipGivesItsTipsTheSameGains) {
  // Channels of 12 and a last one of 6: a node holding only the 6 must not get another gain.
  SimulatedChipSpec spec = shared_chip(30, 12, 6);
  spec.band_hi_hz = 45000.0;
  spec.lock_in.lpf_cutoff_hz = 60.0;
  const SimulatedChip whole(spec, 0, 30), tail(spec, 24, 6);
  EXPECT_DOUBLE_EQ(tail.bank().config().preamp.gain_V_per_A, whole.bank().config().preamp.gain_V_per_A);
  EXPECT_DOUBLE_EQ(whole.bank().config().preamp.gain_V_per_A, 4.0 / (12 * 1e-9));
}

// A MEMS chip takes the paper's modulation at the tip (0.05 nm), not its 0.8 mV, which moves
// a MEMS tip ~1.4 pm; modulation_nm = 0 keeps the volts, > 0 sets the tip's amplitude.
TEST(SimulatedChip, MemsChipsModulateTheTipByThePapersAmplitude) {
  SimulatedChipSpec s;
  s.n_tips_total = 2;
  s.actuator = ChipActuator::mems;
  EXPECT_NEAR(SimulatedChip(s, 0, 2).engine().tip_modulation_nm(1), engine::kPaperModulation_nm, 1e-12);
  s.modulation_nm = 0.0;
  const SimulatedChip volts(s, 0, 2);
  // As on the command at full retraction, where the range table's scale is 1 (to ~1e-6).
  EXPECT_NEAR(volts.engine().modulation_amplitude_V(0), s.modulation_V, 1e-5 * s.modulation_V);
  EXPECT_LT(volts.engine().tip_modulation_nm(0), 0.005);
  s.modulation_nm = 0.02;
  EXPECT_NEAR(SimulatedChip(s, 0, 2).engine().tip_modulation_nm(0), 0.02, 1e-12);
  s.modulation_nm = 2.0;
  EXPECT_THROW(SimulatedChip(s, 0, 2), std::invalid_argument);
  s.actuator = ChipActuator::piezotube;
  s.modulation_nm = -1.0;
  EXPECT_DOUBLE_EQ(SimulatedChip(s, 0, 2).engine().modulation_amplitude_V(0), s.modulation_V);
}

}  // namespace
}  // namespace stmarray::dds
