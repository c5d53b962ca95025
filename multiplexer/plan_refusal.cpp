#include "multiplexer/plan_refusal.hpp"

#include <algorithm>
#include <cmath>
#include <iomanip>
#include <limits>
#include <memory>
#include <numbers>
#include <sstream>
#include <utility>

#include "multiplexer/plan_advice.hpp"
#include "multiplexer/plan_search.hpp"

namespace stmarray::mux {

InfeasiblePlan::InfeasiblePlan(const std::string& message, int requested_count, int largest_feasible_count,
                               double best_rejection_db, std::vector<PlanChange> suggested_changes)
    : std::invalid_argument(message),
      requested_(requested_count),
      largest_(largest_feasible_count),
      best_db_(best_rejection_db),
      changes_(std::make_shared<const std::vector<PlanChange>>(std::move(suggested_changes))) {}

namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kInf = std::numeric_limits<double>::infinity();

// The planner's verdict on a request, for the advice: the decision at the full
// budgets, or at a sixteenth of them for a cheap probe.
bool accepts(const FrequencyPlanRequest& r, PlanCheck check) {
  try {
    r.validate();
    return decide_plan(r, r.tips_per_channel, check == PlanCheck::probe ? 1.0 / 16.0 : 1.0).accepted;
  } catch (const std::invalid_argument&) {
    return false;  // an invalid value
  }
}

}  // namespace

void refuse_plan(const FrequencyPlanRequest& request, const PlanDecision& decision) {
  const int n = request.tips_per_channel;
  const SearchContext c(request);
  int lo = 0;
  int hi = static_cast<int>(std::min<long>(n, c.spacing_cap() + 1));
  while (hi - lo > 1) {
    const int mid = lo + (hi - lo) / 2;
    (decide_plan(request, mid).accepted ? lo : hi) = mid;
  }
  const int largest = lo;
  // The best arrangement for the message, with the harmonics the decision last
  // kept clear.
  FrequencyPlanRequest kept = request;
  kept.harmonics = decision.kept_harmonics > 0 ? decision.kept_harmonics : request.harmonics;
  const ToneSet f = search_tones(SearchContext(kept), n, true).found;
  const double best_db = f.tones.empty() ? -kInf : c.model.rejection_db(f.d);
  const double fs = request.sample_rate_hz;
  std::ostringstream m;
  m << std::setprecision(4);
  const char* tones_word = n == 1 ? " tone" : " tones";
  m << "plan_frequencies: cannot place " << n << tones_word << " per channel in [" << request.band_lo_hz
    << ", " << request.band_hi_hz << "] Hz";
  if (request.actuator_resonance_hz > 0.0) {
    m << " clear of the actuator resonance " << request.actuator_resonance_hz << " Hz (+-"
      << request.resonance_guard_hz << (request.resonance_guard_2f ? " Hz, for f and 2f)" : " Hz)");
  }
  m << " with >= " << request.min_rejection_db << " dB rejection ("
    << (request.lpf_kind == LowpassKind::butterworth ? "Butterworth" : "RC cascade") << " LPF order "
    << request.lpf_order << " at " << request.lpf_cutoff_hz << " Hz, harmonics " << request.harmonics
    << ", intermodulation order " << request.intermod_order
    << (request.periodic_comb ? ", periodic comb" : "") << "): every interferer must stay >= " << c.d_req
    << " Hz from every passband. ";
  if (const Unkept& u = decision.broke; u.h > 0) {
    m << "At this modulation (depth 2 kappa a = " << request.modulation_depth << ") the junction's harmonic "
      << u.h << ", " << harmonic_level_db(u.h, request.modulation_depth)
      << " dB below the di/dz signal, landed " << u.offset_hz << " Hz from a passband (giving " << u.db
      << " dB), so the search also kept harmonics up to " << kept.harmonics << " clear. ";
  }
  if (c.allowed.empty()) {
    m << "The guard around the actuator resonance leaves no room in the band. ";
  } else if (static_cast<long>(n) > c.spacing_cap()) {
    m << "Spacing alone rules it out: " << n << " tones " << c.d_req << " Hz apart need " << (n - 1) * c.d_req
      << " Hz of band, the allowed band offers " << c.allowed_length << " Hz. ";
  } else if (f.tones.empty()) {
    m << "No arrangement was found, even at a smaller spacing. ";
  } else {
    m << "The best arrangement found reaches " << best_db << " dB (closest interferer " << f.d << " Hz). ";
  }
  m << "Largest count that fits with these settings: " << largest << ". ";
  // A first guess for the cutoff the count needs: the best spacing found, or
  // the spacing bound (offset_for_rejection scales as tan(pi d / fs) = ratio *
  // tan(pi fc / fs)). Only a guess: the advice offers nothing the planner has
  // not accepted (plan_advice.hpp).
  const double d_avail = !f.tones.empty() ? f.d : n > 1 ? c.allowed_length / (n - 1) : 0.0;
  const double ratio = std::tan(kPi * c.d_req / fs) / std::tan(kPi * request.lpf_cutoff_hz / fs);
  const double fc_hint = d_avail > 0.0 && ratio > 0.0
                             ? fs / kPi * std::atan(std::tan(kPi * d_avail / fs) / ratio)
                             : std::numeric_limits<double>::quiet_NaN();
  const PlanAdvice advice = advise_plan_changes(request, largest, fc_hint, best_db, accepts);
  m << advice.text;
  throw InfeasiblePlan(m.str(), n, largest, best_db, advice.changes);
}

}  // namespace stmarray::mux
