// ArrayEngine: what bounds a tip's reading against a channel mate's tone beyond the frequency
// plan: the tones' tilt at the ADC, the converters' quantization, and the own tone a coupled
// neighbour on the same channel returns.
#include <algorithm>
#include <cmath>
#include <limits>

#include "core/engine/array_engine.hpp"
#include "multiplexer/interference_model.hpp"
#include "sim/units.hpp"

namespace stmarray::engine {

double ArrayEngine::tone_tilt_db() const {
  double worst = 0.0;
  for (Eigen::Index c = 0; c < n_channels_; ++c) {
    const auto& on = bank_->topology().tips_on(c);
    if (on.size() < 2) continue;
    double lo = std::numeric_limits<double>::infinity(), hi = 0.0;
    for (int k : on) {
      const double a = predicted_didz_raw_A(k, 1e-9);
      lo = std::min(lo, a);
      hi = std::max(hi, a);
    }
    if (lo > 0.0) worst = std::max(worst, 20.0 * std::log10(hi / lo));
  }
  return worst;
}

namespace {
double db_of(double ratio) {
  return ratio > 0.0 ? -20.0 * std::log10(ratio) : std::numeric_limits<double>::infinity();
}
}  // namespace

RejectionFloors ArrayEngine::rejection_floors() const {
  RejectionFloors f;
  const double two_kappa = nominal_two_kappa_per_nm();
  const double dac = bank_->dac_lsb_V(), adc = bank_->adc_lsb_V();
  const double c = bank_->mechanical_coupling();
  double worst_dac = 0.0, worst_adc = 0.0, worst_coupling = 0.0;
  for (Eigen::Index ch = 0; ch < n_channels_; ++ch) {
    const auto& on = bank_->topology().tips_on(ch);
    if (on.size() < 2) continue;
    for (int v : on) {
      const double a_v = tip_mod_nm_[v];
      if (!(a_v > 0.0)) continue;  // no tone, no reading to disturb
      const double f_v = frequency_hz_[v];
      // A mate's DAC error is at most half a step; with its tone on it is periodic, and its
      // power, mixed and low-passed by this tip's lock-in (|H| <= 1), reads at most one step
      // of amplitude. Through the mate's actuator that is a motion at f_v of at most
      // LSB |G_mate(f_v)|, against this tip's own a_v (mates at the same current).
      // The mate's junction also mixes its error motion with its own modulation (x_m): error
      // at f_v -+ k f_m lands on f_v with weight I_k(x_m), moved by the actuator's response
      // there (a resonance amplifies it): every such component counted at one step.
      if (dac > 0.0)
        for (int m : on) {
          if (m == v) continue;
          const double x_m = two_kappa * tip_mod_nm_[m], f_m = frequency_hz_[m];
          double moved = std::cyl_bessel_i(0.0, x_m) * std::abs(bank_->z_response_nm_per_V(m, f_v));
          for (int k = 1; k <= 4; ++k)
            for (double f : {f_v - k * f_m, f_v + k * f_m})
              moved += std::cyl_bessel_i(static_cast<double>(k), x_m) *
                       std::abs(bank_->z_response_nm_per_V(m, mux::fold_hz(f, fs_)));
          worst_dac = std::max(worst_dac, dac * moved * two_kappa / (2.0 * std::cyl_bessel_i(1.0, two_kappa * a_v)));
        }
      // The channel's ADC error changes by at most one step when a tone comes or goes, which
      // reads at most two steps, against this tip's tone at the ADC at its current set-point.
      if (adc > 0.0) {
        const double tone_V = predicted_didz_raw_A(v, loops_.cc_setpoint_A(v)) / inv_gain_V_per_A_[ch];
        if (tone_V > 0.0) worst_adc = std::max(worst_adc, 2.0 * adc / tone_V);
      }
      // A mate b's junction carries this tip's tone when a coupled neighbour n of b plays it
      // (this tip, or a tip on another channel with the same tone): b moves by c |M_b(f_v)| a_n
      // at f_v, and its junction returns that onto this channel, scaled by I0(x_b), the DC
      // factor of b's own modulation. b's tone coming or going changes the return by
      // I0(x_b) - 1, against the tip's own first harmonic 2 I1(x_v). Zero offset: no plan can
      // place it.
      if (c > 0.0) {
        const double band = lock_in_.params(v).lpf_cutoff_hz;
        double sum = 0.0;
        for (int b : on) {
          if (b == v) continue;
          double moved = 0.0;  // x of b's motion at f_v, per unit of c |M_b|
          for (int nb : bank_->neighbours(b))
            if (std::abs(frequency_hz_[nb] - f_v) <= band) moved += two_kappa * tip_mod_nm_[nb];
          if (moved > 0.0)
            sum += c * bank_->mechanical_gain(b, f_v) * moved *
                   (std::cyl_bessel_i(0.0, two_kappa * tip_mod_nm_[b]) - 1.0);
        }
        // First order in the coupling (the measured shift is 0.1-0.2 dB above it where the
        // paths add in phase): 1 dB for what that leaves out.
        constexpr double kMargin = 1.122;  // 1 dB
        worst_coupling = std::max(worst_coupling, kMargin * sum / (2.0 * std::cyl_bessel_i(1.0, two_kappa * a_v)));
      }
    }
  }
  f.dac_db = db_of(worst_dac);
  f.adc_db = db_of(worst_adc);
  f.coupling_db = db_of(worst_coupling);
  return f;
}

bool ArrayEngine::drive_leaks_across_channels() const {
  if (!(bank_->neighbour_capacitance_F() > 0.0)) return false;
  for (Eigen::Index k = 0; k < n_; ++k)
    for (int j : bank_->neighbours(k))
      if (channel_of_[j] != channel_of_[k]) return true;
  return false;
}

}  // namespace stmarray::engine
