#pragma once
// The frequency planner's search: a set of tones for one request that meets its
// threshold, and optionally as far apart (in closest-interferer offset D) as
// the search can push them. The method (integer grids fs / m, comb first, then
// a fine grid, then polishing off the grid) is described in
// frequency_planner.hpp; this is the part that only looks for tones, with no
// verdict on the harmonics it leaves out (plan_decision.hpp) and no plan built
// (frequency_planner.cpp). Deterministic: no random draws, fixed budgets.
//
// The actuator resonance f_r, sampled at fs, responds wherever a frequency
// folds onto it:
//   resonance_distance(x) = min(fold(x - f_r), fold(x + f_r)),  fold as in
//   InterferenceModel,
// i.e. the distance from x to the nearest of k fs +- f_r. A tone f is kept at
// least resonance_guard_hz from it, and so is 2 f (an electrostatic drive
// pushes at 2 f; any drive with a non-linearity or a DAC staircase does too),
// which covers f_r above Nyquist (seen at fs - f_r) and 2 f above Nyquist (seen
// at fs - 2 f).

#include <limits>
#include <utility>
#include <vector>

#include "multiplexer/frequency_planner.hpp"
#include "multiplexer/interference_model.hpp"

namespace stmarray::mux {

struct ToneInterval {
  double lo, hi;
};

// Distance (Hz) from x to the nearest frequency that samples like the resonance
// f_r at fs.
double resonance_distance_hz(double x_hz, double resonance_hz, double sample_rate_hz) noexcept;

// [band_lo, band_hi] without the open neighbourhoods (radius
// resonance_guard_hz) of the actuator resonance, as sampling folds it, around f
// and, with resonance_guard_2f, around 2 f.
std::vector<ToneInterval> allowed_intervals(const FrequencyPlanRequest& r);

// fs / base as a ratio of integers (m, p): base = p fs / m. Throws
// std::invalid_argument naming comb_base_hz if no small ratio exists.
std::pair<long, long> comb_grid(double fs, double base);

// Everything one search needs, derived once from the request (held by value:
// the planner searches with derived requests, e.g. more harmonics kept clear).
struct SearchContext {
  FrequencyPlanRequest req;
  InterferenceModel model;
  std::vector<ToneInterval> allowed;
  double allowed_length = 0.0;
  double d_req = 0.0;      // offset that gives min_rejection_db
  double d_search = 0.0;   // the same with a hair of margin against rounding
  double grid_step = 1.0;  // scale of the polishing moves
  // Scales the budgets that decide feasibility: below 1 only for the advice's
  // cheap probes, which may then refuse what the planner would accept.
  double budget_scale = 1.0;

  explicit SearchContext(const FrequencyPlanRequest& r);

  // N tones at least d_req apart need room: the most that any spacing allows.
  long spacing_cap() const;
  const ToneInterval* interval_of(double x) const;
  bool feasible(double d) const { return model.rejection_db(d) >= req.min_rejection_db; }
};

struct ToneSet {
  std::vector<double> tones;
  double d = -std::numeric_limits<double>::infinity();  // closest interferer (D), Hz
};

struct SearchOutcome {
  ToneSet found;  // when not feasible and improve: the best effort, for the
                  // refusal's message
  double comb_base = 0.0;
  bool feasible = false;
};

// One search for n tones. Feasibility is decided by budgeted depth-first
// searches at the required threshold; `improve` then maximises D (which may
// move tones, never below the threshold).
SearchOutcome search_tones(const SearchContext& c, int n, bool improve);

}  // namespace stmarray::mux
