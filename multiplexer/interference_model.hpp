#pragma once
// Which components of a shared current channel reach a tip's lock-in, and how close to its
// passband they land. The frequency planner optimises this; tests check plans against it.
//
// For tip k (tone f_k) on a channel carrying the tones F = {f_1 .. f_N}, the interferers g are
//   DC (the channel's mean current),
//   h f_j for h = 1..H (H = harmonics) -- every other tone and its harmonics, and tip k's own
//       harmonics h >= 2 (h = 1, j = k is the wanted tone itself),
//   m f_i + n f_j and |m f_i - n f_j| for i != j, m, n >= 1, 2 <= m + n <= M (M = intermod
//       order), products involving f_k included (crosstalk puts f_j onto tip k's junction),
// and the mixer's own image of the wanted tone at 2 f_k. All are given unit amplitude
// (conservative). The mixer moves g to g - f_k and g + f_k; sampled at fs, a frequency x
// behaves as fold(x) = |x - fs round(x / fs)| in [0, fs/2] (aliasing), so
//
//   offset(g, k) = min(fold(g - f_k), fold(g + f_k)),    image: fold(2 f_k)
//   D(F)         = min over k and g of offset(g, k)      ("closest interferer to any passband")
//   rejection    = -20 log10 |H_lpf(D)|                  (|H_lpf| falls monotonically to fs/2)
//
// |H_lpf| is the exact magnitude of the bilinear designs in biquad.hpp:
//   butterworth: |H|^2 = 1 / (1 + r^(2n)),   rc_cascade: |H|^2 = (1 + (r sqrt(2^(1/n) - 1))^2)^-n,
//   r = tan(pi d / fs) / tan(pi fc / fs).
// Only two-tone products are modelled: three-tone products need two crosstalk paths at once and
// sit a crosstalk factor (1e-3..1e-2) lower still.

#include <cmath>
#include <string>
#include <vector>

#include "multiplexer/biquad.hpp"

namespace stmarray::mux {

// 20 log10(I_1(x) / I_h(x)): how far the junction current's h-th harmonic lies below its first
// at modulation depth x = 2 kappa a; 0 for h = 1, +inf for x = 0 (unknown) and h > 1. Throws
// std::invalid_argument for h < 1 or a depth that is negative or not finite.
double harmonic_level_db(int harmonic, double depth);

// Where a sampled signal at frequency_hz shows: |x - fs round(x / fs)|, in [0, fs/2].
inline double fold_hz(double frequency_hz, double sample_rate_hz) noexcept {
  return std::abs(frequency_hz - sample_rate_hz * std::nearbyint(frequency_hz / sample_rate_hz));
}

class InterferenceModel {
 public:
  // Throws std::invalid_argument: fs > 0; harmonics 1..100; intermod_order 0..10 (< 2: none);
  // lpf order 1..8; 0 < lpf_cutoff_hz < fs/2.
  InterferenceModel(double sample_rate_hz, int harmonics, int intermod_order, LowpassKind lpf_kind,
                    int lpf_order, double lpf_cutoff_hz);

  double sample_rate_hz() const noexcept { return fs_; }
  int harmonics() const noexcept { return harmonics_; }
  int intermod_order() const noexcept { return intermod_order_; }

  // Attenuation of the lock-in LPF at an offset (dB, >= 0; +inf at Nyquist).
  double rejection_db(double offset_hz) const;
  // The smallest offset in [0, fs/2] with at least rejection_db of attenuation.
  double offset_for_rejection_hz(double rejection_db) const;
  // fold(x) = |x - fs round(x / fs)| (fold_hz at this model's fs).
  double fold(double frequency_hz) const noexcept;

  struct Worst {
    int victim = -1;            // index into the tone vector
    std::string interferer;     // e.g. "2*f1 - f3", "3*f0", "DC", "mixer image 2*f2"
    double interferer_hz = 0;   // unfolded frequency of the interferer
    double offset_hz = 0;       // D
  };
  // D(F) from scratch. Throws if a tone is not in (0, fs/2). An empty set gives +inf.
  double min_offset_hz(const std::vector<double>& tones_hz, Worst* worst = nullptr) const;
  double rejection_db(const std::vector<double>& tones_hz) const {
    return rejection_db(min_offset_hz(tones_hz));
  }
  // All modelled interferers at once, each at unit amplitude and both of its mixer products
  // (g - f_k, g + f_k) counted, added in phase, for the worst victim: -20 log10 max_k sum |H|.
  // A bound for a tip whose every mate is on; never above rejection_db(tones) (+inf for none).
  double aggregate_rejection_db(const std::vector<double>& tones_hz) const;
  // What removing one tone j does to another tip k: every modelled component that involves f_j
  // (its harmonics, its products with any tone, and the DC it carries), both mixer products of
  // each, added in phase; the worst (k, j). Harmonic h of a tone weighs I_h(x) / I_1(x) at
  // modulation depth x = 2 kappa a (the junction's own harmonics), 1 when x = 0 (unknown);
  // products weigh intermod_level (1: as strong as a tone; a shared preamp adds currents
  // linearly, so products need crosstalk to exist). Never above rejection_db(tones) when x = 0
  // and intermod_level = 1 (+inf for < 2 tones).
  double removal_rejection_db(const std::vector<double>& tones_hz, double modulation_depth,
                              double intermod_level = 1.0) const;

  // Incremental evaluation for the planner's search: tones `others` are fixed and one more tone
  // x is tried at many places. min(fixed_min_offset_hz(), offset_involving_hz(x)) equals
  // min_offset_hz(others + {x}) up to rounding. No allocation per call of offset_involving_hz.
  class Probe {
   public:
    Probe(const InterferenceModel& model, std::vector<double> others_hz);
    double fixed_min_offset_hz() const noexcept { return fixed_; }
    // Smallest offset among constraints that involve x (as victim, as interferer or both).
    double offset_involving_hz(double x_hz) const noexcept;

   private:
    const InterferenceModel* m_;
    std::vector<double> others_;          // fixed tones, ascending
    std::vector<double> fixed_aliases_;   // fold(g) of interferers without x, ascending
    double fixed_ = 0.0;
  };

 private:
  double mixer_gain(double g_hz, double fk_hz) const;  // |H| at both mixer products of g
  double fs_;
  int harmonics_, intermod_order_;
  LowpassKind kind_;
  int order_;
  double k_;  // tan(pi fc / fs), scaled for rc_cascade to the per-section pole
  std::vector<std::pair<int, int>> combos_;  // (m, n), m, n >= 1, 2 <= m + n <= M
};

}  // namespace stmarray::mux
