#include "tips/simulated_tip_bank.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <memory>

#include "sim/junction.hpp"

namespace stmarray::tips {
namespace {

std::shared_ptr<sim::CorrugatedSurface> flat() {
  sim::CorrugatedSurface::Params p;
  p.amplitude_x_nm = p.amplitude_y_nm = 0.0;
  return std::make_shared<sim::CorrugatedSurface>(p);
}

SimulatedTipBankConfig quiet(Eigen::Index n) {
  SimulatedTipBankConfig c;
  c.n_tips = n;
  c.shot_noise = c.preamp_noise = c.thermal_noise = c.quantization = false;
  return c;
}

void hold(SimulatedTipBank& bank, const Eigen::ArrayXd& u, int samples, Eigen::ArrayXd& ch) {
  const Eigen::ArrayXd zero = Eigen::ArrayXd::Zero(bank.n_tips());
  for (int i = 0; i < samples; ++i) bank.step(u, zero, zero, ch);
}

TEST(SimulatedTipBank, StartsRetractedAtTheInitialGap) {
  SimulatedTipBankConfig c = quiet(2);
  c.initial_gap_nm = 700.0;
  SimulatedTipBank bank(c, flat());
  Eigen::ArrayXd ch(2);
  hold(bank, Eigen::ArrayXd::Constant(2, bank.z_command_min_V()), 10, ch);
  EXPECT_NEAR(bank.z_command_min_V(), -9.9, 1e-12);  // 0.1 V left for the modulation
  EXPECT_NEAR(bank.gap_nm()[0], 700.0, 1e-6);
  EXPECT_NEAR(bank.gap_nm()[1], 700.0, 1e-6);
  EXPECT_NEAR(bank.static_extension_nm(0, 10.0) - bank.static_extension_nm(0, -10.0), 2 * 10 * 13.5 * 3.5, 1e-6);
}

TEST(SimulatedTipBank, SharedChannelSumsTipCurrentsThroughOnePreamp) {
  SimulatedTipBankConfig c = quiet(4);
  c.topology = mux::ChannelTopology::shared(4, 2);
  c.initial_gap_nm = 1.0;
  SimulatedTipBank bank(c, flat());
  ASSERT_EQ(bank.n_channels(), 2);
  Eigen::ArrayXd u = Eigen::ArrayXd::Constant(4, -10.0), ch(2);
  // Bring the tips to different gaps via the coarse positioner, then let the preamp settle.
  for (int k = 0; k < 4; ++k) bank.coarse_step_nm(k, 0.1 * k);
  hold(bank, u, 20000, ch);
  const double R = std::abs(bank.current_response_V_per_A(0, 0.0));
  EXPECT_NEAR(ch[0], R * (bank.current_A()[0] + bank.current_A()[1]), 1e-9);
  EXPECT_NEAR(ch[1], R * (bank.current_A()[2] + bank.current_A()[3]), 1e-9);
  for (int k = 0; k < 4; ++k) {
    EXPECT_NEAR(bank.current_A()[k], sim::Junction::current_A(bank.gap_nm()[k], 2.0, 77.5e-6, -2.5), 1e-20);
    EXPECT_LT(bank.current_A()[k], 0.0);  // negative sample bias -> negative current
  }
}

TEST(SimulatedTipBank, TipNoiseDependsOnItsGlobalIdNotOnTheBankSize) {
  // Tip 3 of a 4-tip bank and a 1-tip bank hosting global tip 3 see identical noise.
  SimulatedTipBankConfig c4;
  c4.n_tips = 4;
  c4.seed = 99;
  c4.initial_gap_nm = 1.2;
  SimulatedTipBankConfig c1 = c4;
  c1.n_tips = 1;
  c1.first_tip_id = 3;
  SimulatedTipBank big(c4, flat()), one(c1, flat());
  Eigen::ArrayXd u4 = Eigen::ArrayXd::Constant(4, -10.0), u1 = Eigen::ArrayXd::Constant(1, -10.0);
  Eigen::ArrayXd z4 = Eigen::ArrayXd::Zero(4), z1 = Eigen::ArrayXd::Zero(1), ch4(4), ch1(1);
  double diff = 0, var = 0;
  for (int i = 0; i < 5000; ++i) {
    big.step(u4, z4, z4, ch4);
    one.step(u1, z1, z1, ch1);
    diff = std::max(diff, std::abs(ch4[3] - ch1[0]));
    var += ch4[3] * ch4[3];
  }
  EXPECT_EQ(diff, 0.0);
  EXPECT_GT(var, 0.0);
}

TEST(SimulatedTipBank, CoarseStepsMoveTheBaseAndBiasIsValidated) {
  SimulatedTipBank bank(quiet(1), flat());
  const double base = bank.base_nm()[0];
  bank.coarse_step_nm(0, 250.0);
  EXPECT_NEAR(bank.base_nm()[0], base - 250.0, 1e-12);
  EXPECT_THROW(bank.set_bias_V(0, 50.0), std::invalid_argument);
  EXPECT_THROW(bank.set_bias_V(1, 1.0), std::out_of_range);
  EXPECT_THROW(bank.coarse_step_nm(0, std::nan("")), std::invalid_argument);
}

TEST(SimulatedTipBank, MemsRangeStopsShortOfPullIn) {
  SimulatedTipBankConfig c = quiet(1);
  c.actuator = sim::ZActuatorParams::mems();
  SimulatedTipBank bank(c, flat());
  EXPECT_LT(bank.z_command_max_V(), 10.0);
  EXPECT_LE(bank.static_extension_nm(0, bank.z_command_max_V()), 0.8 * 2000.0 / 3.0 + 1.0);
  EXPECT_GT(bank.z_sensitivity_nm_per_V(0, bank.z_command_max_V()), bank.z_sensitivity_nm_per_V(0, -10.0));
}

TEST(SimulatedTipBank, RejectsBadConfiguration) {
  SimulatedTipBankConfig c;
  c.n_tips = 0;
  EXPECT_THROW(SimulatedTipBank(c, flat()), std::invalid_argument);
  c.n_tips = 2;
  c.topology = mux::ChannelTopology::dedicated(3);
  EXPECT_THROW(SimulatedTipBank(c, flat()), std::invalid_argument);
  c.topology = {};
  EXPECT_THROW(SimulatedTipBank(c, nullptr), std::invalid_argument);
  c.crosstalk.mechanical_coupling = 0.5;
  EXPECT_THROW(SimulatedTipBank(c, flat()), std::invalid_argument);
}

// TPDF dither linearises the DAC: a command 0.3 steps above a code is held on average where it
// was asked for (the tip 0.27 pm further out), undithered on the code below. The engine's
// rejection floors learn which error is a spur and which is noise from dac_lsb_V / adc_lsb_V.
TEST(SimulatedTipBank, DitheredDacHoldsACommandBetweenCodesOnAverage) {
  double mean_gap[2];
  for (int dither = 0; dither < 2; ++dither) {
    SimulatedTipBankConfig c = quiet(1);
    c.quantization = true;
    c.dac_dither = dither == 1;
    SimulatedTipBank bank(c, flat());
    const double lsb = c.dac.lsb_V();
    EXPECT_EQ(bank.dac_lsb_V(), dither ? 0.0 : lsb);
    EXPECT_EQ(bank.adc_lsb_V(), c.adc.lsb_V());  // no preamp noise to dither the ADC
    const Eigen::ArrayXd u = Eigen::ArrayXd::Constant(1, std::round(-5.0 / lsb) * lsb + 0.3 * lsb);
    Eigen::ArrayXd ch(1);
    hold(bank, u, 20000, ch);  // settle
    double sum = 0.0;
    const Eigen::ArrayXd zero = Eigen::ArrayXd::Zero(1);
    for (int i = 0; i < 40000; ++i) {
      bank.step(u, zero, zero, ch);
      sum += bank.gap_nm()[0];
    }
    mean_gap[dither] = sum / 40000;
  }
  const double step_nm = 0.3 * SimulatedTipBankConfig{}.dac.lsb_V() * 13.5 * 3.5;  // HV gain x nm/V
  EXPECT_NEAR(mean_gap[0] - mean_gap[1], step_nm, 0.1 * step_nm);
  // With its own noise above a step, the preamp dithers the ADC.
  SimulatedTipBankConfig n = quiet(1);
  n.quantization = n.preamp_noise = true;
  EXPECT_EQ(SimulatedTipBank(n, flat()).adc_lsb_V(), 0.0);
}

}  // namespace
}  // namespace stmarray::tips
