#include "multiplexer/plan_refusal.hpp"

#include <algorithm>
#include <cmath>
#include <iomanip>
#include <limits>
#include <memory>
#include <numbers>
#include <optional>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "multiplexer/plan_advice.hpp"
#include "multiplexer/plan_search.hpp"

namespace stmarray::mux {

InfeasiblePlan::InfeasiblePlan(const std::string& message, int requested_count, int largest_feasible_count,
                               double best_rejection_db, std::vector<PlanChange> suggested_changes,
                               std::optional<int> largest_feasible_tips_per_channel)
    : std::invalid_argument(message),
      requested_(requested_count),
      largest_(largest_feasible_count),
      largest_tips_(largest_feasible_tips_per_channel),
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

// The most tips per channel whose tones the decision accepts, given that it accepts `largest`
// tones and refuses one more (0 if none). Tones do not grow evenly with tips (channels of 4 tips
// on a 5-column grid touch two others, need 3 sets, 12 tones, where 6 tips need 2 sets, 12 too),
// so each count is checked for its own tones, none above `largest`.
int largest_tips(const FrequencyPlanRequest& r, int largest) {
  const std::vector<int>& tones = r.tones_for_tips;
  for (int k = static_cast<int>(tones.size()) - 1; k >= 1; --k) {
    const int t = tones[static_cast<std::size_t>(k - 1)];
    if (t <= largest && (t == largest || decide_plan(r, t).accepted)) return k;
  }
  return 0;
}

std::string counted(int n, const char* one, const char* many) {
  return std::to_string(n) + (n == 1 ? one : many);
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
  // With tones_for_tips the counts a reader can change are tips; the tones explain them.
  const bool in_tips = !request.tones_for_tips.empty();
  const int tips = static_cast<int>(request.tones_for_tips.size());
  m << "plan_frequencies: cannot place " << counted(n, " tone", " tones") << " per channel";
  if (in_tips) {
    m << " (channels of " << counted(tips, " tip", " tips") << " need " << n
      << (request.tones_reason.empty() ? "" : " " + request.tones_reason) << ")";
  }
  m << " in [" << request.band_lo_hz << ", " << request.band_hi_hz << "] Hz";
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
  const int fit = in_tips ? largest_tips(request, largest) : largest;
  if (in_tips) {
    // tones(k): the tones channels of k tips need.
    auto tones = [&](int k) { return request.tones_for_tips[static_cast<std::size_t>(k - 1)]; };
    auto need = [&](int k) { return counted(k, " tip needs ", " tips need ") + std::to_string(tones(k)); };
    m << "Largest count that fits with these settings: " << counted(fit, " tip", " tips") << " per channel (";
    if (fit >= 1) {
      m << counted(tones(fit), " tone", " tones");
      if (tones(fit) < largest) {
        m << "; up to " << largest << " fit";
        if (fit + 1 < tips && tones(fit + 1) > largest) m << ", " << need(fit + 1);
      }
      // Fewer tips can need more tones (another colouring): say so rather than imply they fit.
      std::string more;
      for (int k = 1; k < fit; ++k) {
        if (tones(k) > largest) more += (more.empty() ? "; " : ", ") + need(k);
      }
      if (!more.empty()) m << more << ", more than fit";
    } else {
      m << (largest >= 1 ? counted(largest, " tone fits", " tones fit") : "no tone fits");
      if (largest >= 1 && tones(1) > largest) m << "; " << need(1);
    }
    m << "). ";
  } else {
    m << "Largest count that fits with these settings: " << largest << ". ";
  }
  // A first guess for the cutoff the count needs: the best spacing found, or
  // the spacing bound (offset_for_rejection scales as tan(pi d / fs) = ratio *
  // tan(pi fc / fs)). Only a guess: the advice offers nothing the planner has
  // not accepted (plan_advice.hpp).
  const double d_avail = !f.tones.empty() ? f.d : n > 1 ? c.allowed_length / (n - 1) : 0.0;
  const double ratio = std::tan(kPi * c.d_req / fs) / std::tan(kPi * request.lpf_cutoff_hz / fs);
  const double fc_hint = d_avail > 0.0 && ratio > 0.0
                             ? fs / kPi * std::atan(std::tan(kPi * d_avail / fs) / ratio)
                             : std::numeric_limits<double>::quiet_NaN();
  const PlanAdvice advice = advise_plan_changes(request, fit, fc_hint, best_db, accepts);
  m << advice.text;
  throw InfeasiblePlan(m.str(), n, largest, best_db, advice.changes,
                       in_tips ? std::optional<int>(fit) : std::nullopt);
}

}  // namespace stmarray::mux
