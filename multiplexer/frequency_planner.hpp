#pragma once
// Frequency plan for the tips that share one current channel (frequency-division multiplexing).
// The same set of tones is used on every channel, one tone per tip of a channel (the engine
// chooses which tip takes which tone, so that grid neighbours on different channels differ:
// ArrayEngine::apply_frequency_plan).
//
// Constraints on the tones f_1..f_N (N = tips_per_channel):
//   band_lo_hz <= f <= band_hi_hz;
//   f and, with resonance_guard_2f (the default, for every actuator), 2 f at least
//       resonance_guard_hz (>= lpf_cutoff_hz) from every k fs +- f_res when an actuator resonance f_res is
//       given: the sampled actuator responds at fold(f_res), so a resonance above Nyquist is
//       guarded at its alias, and 2 f above Nyquist at fs - 2 f (plan_search.hpp);
//   D(F) >= offset_for_rejection(min_rejection_db), D the closest interferer to any tip's
//       lock-in passband as InterferenceModel defines it (harmonics up to `harmonics`, two-tone
//       products up to `intermod_order`, the mixer image, all folded by aliasing at fs).
// Objective: maximise D, i.e. the rejection guaranteed for unit-amplitude interferers,
//   guaranteed_rejection_db = -20 log10 |H_lpf(D)|.
//
// Search (deterministic, no random draws). Tones are placed on integer grids q = fs / m, so
// every harmonic, product and alias is an integer number of steps and "an interferer within T
// steps of a tone" is an exact test; sieves over the folded axis make each candidate check cost
// O(products it creates), and a budgeted depth-first search (ascending first fit, with
// backtracking) finds N tones meeting a threshold T.
//   * Comb-structured sets first: tones on multiples of a base b = fs / m >= the required
//     offset, T = 1 step (no product exactly on a tone). Products of a comb pile onto the same
//     comb points, so this packs far more tones than an irregular set; bisection on m then
//     looks for the largest base that still fits (D >= b).
//   * A fine grid (q ~ 1/8 of the required offset) covers what a comb cannot (e.g. around an
//     actuator-resonance gap); T is raised by bisection while N tones still fit.
//   * The better set is polished off the grid by coordinate ascent (each tone moved within a few
//     grid steps to maximise the closest interferer).
// Feasibility is decided by the searches at the required threshold with fixed budgets, and with
// the modulation depth known a harmonic above `harmonics` that breaks the tones found makes the
// search run again keeping it clear too (plan_decision.hpp); so the outcome is a deterministic
// function of the request, and "largest feasible count" is exact with respect to this planner
// (it succeeds for that count and fails for one more: plan_refusal.hpp), not a proof.
// periodic_comb keeps the comb result (or uses comb_base_hz if given; comb_base / fs must be a
// ratio of integers) and reports the base.
//
// Trade-off it exposes: more tips on one channel need closer tones, so D shrinks; holding the
// rejection then needs a lower LPF cutoff, whose phase lag limits the di/dz loop bandwidth and
// with it the scan speed. The plan reports both the loop bandwidth of the requested LPF and the
// highest LPF cutoff (and loop bandwidth) this spacing would still allow.

#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "multiplexer/biquad.hpp"

namespace stmarray::mux {

// The most tones per channel a request may ask for.
inline constexpr int kMaxTonesPerChannel = 256;

struct FrequencyPlanRequest {
  int tips_per_channel = 4;  // tones per channel: 1..kMaxTonesPerChannel
  double band_lo_hz = 2000.0;
  double band_hi_hz = 9000.0;
  int lpf_order = 8;
  double lpf_cutoff_hz = 300.0;  // in [1e-6 fs, fs/2)
  LowpassKind lpf_kind = LowpassKind::butterworth;
  int harmonics = 5;               // [paper] notches up to 5 f
  double sample_rate_hz = 1e5;
  double actuator_resonance_hz = 0.0;  // 0 = none
  double resonance_guard_hz = 500.0;  // >= lpf_cutoff_hz with a resonance
  bool resonance_guard_2f = true;  // also keep every 2 f clear (false: opt out)
  int intermod_order = 3;          // products m f_i +- n f_j with 2 <= m + n <= intermod_order
  double min_rejection_db = 60.0;
  bool periodic_comb = false;
  double comb_base_hz = 0.0;       // periodic_comb only; 0 = choose
  // Modulation depth x = 2 kappa a (dimensionless) of the tips the plan is for, 0 = unknown.
  // The junction's exponential makes every harmonic, the h-th 20 log10(I_1(x) / I_h(x)) dB
  // below the di/dz signal; harmonics above `harmonics` are not kept clear, so with x known the
  // guarantee also counts them where the plan's tones put them, and tones one of them would
  // break are replaced by tones that keep it clear as well. ArrayEngine fills it in.
  double modulation_depth = 0.0;
  // Amplitude of an intermodulation product relative to a tone, for removal_rejection_db only
  // (the planner keeps every product clear regardless): 1 = unknown; a shared preamp adds the
  // tips' currents linearly, so products exist only through crosstalk, and ArrayEngine sets the
  // mechanical coupling times the most neighbours a tip has (0 without crosstalk).
  double intermod_level = 1.0;
  // Tips, when a channel needs more tones than it has tips (ArrayEngine::frequency_plan_request:
  // grid neighbours must differ, or a tone set per colour of the channel adjacency):
  // tones_for_tips[k - 1] is the tones channels of k tips need, k = 1 .. the largest channel's
  // tips (the last entry is tips_per_channel), and tones_reason says why, for the message
  // ("with disjoint_neighbour_channels"). A refusal then states its counts in tips, each one
  // the planner accepted (InfeasiblePlan::largest_feasible_tips_per_channel). Empty:
  // tips_per_channel counts tips.
  std::vector<int> tones_for_tips;
  std::string tones_reason;
  // Throws std::invalid_argument naming the bad field and the valid range.
  void validate() const;
};

struct FrequencyPlan {
  std::vector<double> frequencies_hz;  // ascending; each channel uses every tone once
  // Every modelled interferer (unit amplitude, i.e. relative to its own tone's level at the
  // junction, before the preamp: at the ADC a tip whose own tone reads weaker than a mate's sees
  // the ratio on top) is rejected by at least this; with the modulation depth known, also the
  // harmonics not kept clear, where they land (unmodelled_harmonic_db).
  double guaranteed_rejection_db = 0.0;
  // All modelled interferers at once, added in phase (InterferenceModel::aggregate_rejection_db).
  double aggregate_rejection_db = 0.0;
  // Everything one tone brings (its harmonics, weighted by the junction at the request's
  // modulation depth, its products and its DC) at once, for the worst pair of tips
  // (InterferenceModel::removal_rejection_db), capped like the guarantee: what removing or
  // adding any one tip's tone does to another's reading, relative to the interferer's level.
  // What it covers: the harmonics up to `harmonics` and the products, added in phase per pair;
  // the harmonics above `harmonics` only as the closest single one (unmodelled_harmonic_db), not
  // added. Where several of those fold onto the same offset (a low sample rate), they add, and a
  // measurement can fall a few dB short of this bound (75.8 dB measured against 78.3 dB with a
  // MEMS array sampled at 40 kHz).
  double removal_rejection_db = 0.0;
  // The harmonics above `harmonics` (not kept clear) where they land: a harmonic's level below
  // the di/dz signal plus the LPF's rejection at its offset from the nearest passband, the
  // closest of them (dB); +inf when the modulation depth is unknown.
  double unmodelled_harmonic_db = 0.0;
  double required_rejection_db = 0.0;
  double min_offset_hz = 0.0;          // closest interferer to any passband (D)
  std::string worst_interferer;        // e.g. "|2*f1 - f3| vs f2 at 412.5 Hz"
  // The LPF the request asked for, and the di/dz loop bandwidth it permits: the frequency where
  // its phase lag reaches 45 degrees (beyond that a PI loop runs out of phase margin).
  LowpassKind lpf_kind = LowpassKind::butterworth;
  int lpf_order = 8;
  double lpf_cutoff_hz = 0.0;
  double loop_bandwidth_limit_hz = 0.0;
  // The highest cutoff of the same LPF kind and order for which these tones still give
  // required_rejection_db, and the loop bandwidth that cutoff would permit (the trade-off).
  double max_lpf_cutoff_hz = 0.0;
  double max_loop_bandwidth_hz = 0.0;
  double comb_base_hz = 0.0;           // 0 unless periodic_comb
  double sample_rate_hz = 0.0;

  // A surface feature of period p passes the tip at v / p Hz; the loop follows it while that
  // stays below loop_bandwidth_limit_hz: v_max = loop_bandwidth_limit_hz * p.
  // Throws if feature_period_nm is not > 0.
  double max_scan_speed_nm_per_s(double feature_period_nm) const;
  std::string describe() const;
};

// One field of a FrequencyPlanRequest set to another value: what an InfeasiblePlan offers.
struct PlanChange {
  std::string field;   // the member's name, e.g. "lpf_cutoff_hz"
  double value = 0.0;  // integer fields hold whole numbers, periodic_comb 0 or 1
  // The request with this one field changed. Throws std::invalid_argument for a field that is
  // not a number of FrequencyPlanRequest (lpf_kind) or an unknown name.
  FrequencyPlanRequest applied_to(FrequencyPlanRequest request) const;
};

// Thrown when no set of tones fits. The message says how many were requested, the largest count
// the planner can fit with the same settings (plan_frequencies succeeds for that count and fails
// for one more), and what to change: every value it offers is one of suggested_changes(), each
// of which plan_frequencies was seen to accept (applied alone, everything else as requested)
// before it was offered; a knob for which no value in a sane range was accepted is named as
// not helping on its own. With tones_for_tips the message counts tips: the largest tip count
// whose tones the planner accepts, largest_feasible_tips_per_channel.
class InfeasiblePlan : public std::invalid_argument {
 public:
  InfeasiblePlan(const std::string& message, int requested_count, int largest_feasible_count,
                 double best_rejection_db, std::vector<PlanChange> suggested_changes = {},
                 std::optional<int> largest_feasible_tips_per_channel = std::nullopt);
  // Tones per channel.
  int requested_count() const noexcept { return requested_; }
  int largest_feasible_count() const noexcept { return largest_; }
  // For a request with tones_for_tips: the most tips per channel k whose tones (tones_for_tips[k - 1],
  // at most largest_feasible_count) the planner accepts, 0 if none. nullopt otherwise (the counts
  // above are tips then).
  std::optional<int> largest_feasible_tips_per_channel() const noexcept { return largest_tips_; }
  // Best rejection found for the requested count (-inf when spacing alone rules it out).
  double best_rejection_db() const noexcept { return best_db_; }
  // In the order the message names them; fewer tips (largest_feasible_count) is not repeated.
  const std::vector<PlanChange>& suggested_changes() const noexcept { return *changes_; }

 private:
  int requested_, largest_;
  std::optional<int> largest_tips_;
  double best_db_;
  // Shared so that copying the exception (as throw and catch may) cannot throw.
  std::shared_ptr<const std::vector<PlanChange>> changes_;
};

// Throws std::invalid_argument for an invalid request and InfeasiblePlan when it cannot be met.
FrequencyPlan plan_frequencies(const FrequencyPlanRequest& request);

// Rejection (dB) that a given set of tones guarantees under the request's model (band and
// resonance are not checked here; see plan_violations); +inf (or the harmonic cap) for none.
double guaranteed_rejection_db(const std::vector<double>& frequencies_hz,
                               const FrequencyPlanRequest& request);

// Empty if every tone lies in the band and clears the actuator resonance (f and 2 f), otherwise
// one line per violation.
std::string plan_violations(const std::vector<double>& frequencies_hz,
                            const FrequencyPlanRequest& request);

// Frequency where an LPF's phase lag reaches lag_rad (default 45 degrees).
double lpf_phase_lag_frequency_hz(LowpassKind kind, int order, double cutoff_hz,
                                  double sample_rate_hz, double lag_rad = 0.7853981633974483);

}  // namespace stmarray::mux
