#include "multiplexer/frequency_planner.hpp"

#include <algorithm>
#include <cmath>
#include <iomanip>
#include <limits>
#include <numbers>
#include <sstream>
#include <utility>

#include "multiplexer/interference_model.hpp"
#include "multiplexer/plan_decision.hpp"
#include "multiplexer/plan_refusal.hpp"
#include "multiplexer/plan_search.hpp"
#include "multiplexer/tone_slot_search.hpp"

namespace stmarray::mux {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kInf = std::numeric_limits<double>::infinity();

const char* kind_name(LowpassKind k) {
  return k == LowpassKind::butterworth ? "Butterworth" : "RC cascade";
}

[[noreturn]] void bad(const std::string& field, double value, const std::string& valid) {
  std::ostringstream m;
  m << "FrequencyPlanRequest: " << field << " = " << value << " is invalid; " << valid;
  throw std::invalid_argument(m.str());
}

constexpr double kMinCutoffPerSampleRate = 1e-6;

std::string fmt(double v, int precision = 4) {
  std::ostringstream s;
  s << std::setprecision(precision) << v;
  return s.str();
}

}  // namespace

void FrequencyPlanRequest::validate() const {
  if (tips_per_channel < 1 || tips_per_channel > kMaxTonesPerChannel) {
    bad("tips_per_channel", tips_per_channel, "it must lie in 1.." + std::to_string(kMaxTonesPerChannel));
  }
  // Channels of k tips need k tones at least; the largest channel's are the request's.
  for (std::size_t k = 1; k <= tones_for_tips.size(); ++k) {
    if (tones_for_tips[k - 1] < static_cast<int>(k)) {
      throw std::invalid_argument("FrequencyPlanRequest: tones_for_tips[" + std::to_string(k - 1) + "] = " +
                                  std::to_string(tones_for_tips[k - 1]) + " is invalid; channels of " +
                                  std::to_string(k) + " tips need at least " + std::to_string(k) + " tones");
    }
  }
  if (!tones_for_tips.empty() && tones_for_tips.back() != tips_per_channel) {
    throw std::invalid_argument(
        "FrequencyPlanRequest: tones_for_tips ends with " + std::to_string(tones_for_tips.back()) +
        ", not tips_per_channel = " + std::to_string(tips_per_channel) +
        "; its last entry is the tones the largest channel's " + std::to_string(tones_for_tips.size()) +
        " tips need (clear tones_for_tips for tips_per_channel to count tips)");
  }
  if (!(std::isfinite(sample_rate_hz) && sample_rate_hz > 0.0)) {
    bad("sample_rate_hz", sample_rate_hz, "it must be finite and > 0");
  }
  const double nyq = 0.5 * sample_rate_hz;
  if (!(std::isfinite(band_lo_hz) && band_lo_hz > 0.0 && band_lo_hz < nyq)) {
    bad("band_lo_hz", band_lo_hz, "it must lie in (0, " + fmt(nyq, 10) + ") Hz (below Nyquist)");
  }
  if (!(std::isfinite(band_hi_hz) && band_hi_hz > band_lo_hz && band_hi_hz < nyq)) {
    bad("band_hi_hz", band_hi_hz,
        "it must lie in (band_lo_hz = " + fmt(band_lo_hz, 10) + ", " + fmt(nyq, 10) + ") Hz");
  }
  if (lpf_order < 1 || lpf_order > 8) bad("lpf_order", lpf_order, "valid orders are 1..8");
  // Below a millionth of the sample rate the LPF's poles sit within ~6e-6 of z = 1, where the
  // biquads lose precision, and the lock-in would take hours (at 100 kHz) to settle.
  const double fc_min = kMinCutoffPerSampleRate * sample_rate_hz;
  if (!(std::isfinite(lpf_cutoff_hz) && lpf_cutoff_hz >= fc_min && lpf_cutoff_hz < nyq)) {
    bad("lpf_cutoff_hz", lpf_cutoff_hz,
        "it must lie in [" + fmt(fc_min, 10) + ", " + fmt(nyq, 10) +
            ") Hz (at least 1e-6 of the sample rate, below Nyquist)");
  }
  if (lpf_kind != LowpassKind::butterworth && lpf_kind != LowpassKind::rc_cascade) {
    bad("lpf_kind", static_cast<int>(lpf_kind), "use butterworth or rc_cascade");
  }
  if (harmonics < 1 || harmonics > 100) bad("harmonics", harmonics, "it must lie in 1..100");
  if (intermod_order < 0 || intermod_order > 10) {
    bad("intermod_order", intermod_order, "it must lie in 0..10 (below 2: no products)");
  }
  if (!(std::isfinite(actuator_resonance_hz) && actuator_resonance_hz >= 0.0)) {
    bad("actuator_resonance_hz", actuator_resonance_hz, "it must be >= 0 (0 = none)");
  }
  if (!(std::isfinite(resonance_guard_hz) && resonance_guard_hz >= 0.0)) {
    bad("resonance_guard_hz", resonance_guard_hz, "it must be finite and > 0");
  }
  if (actuator_resonance_hz > 0.0 && !(resonance_guard_hz > 0.0)) {
    // A zero guard would allow a tone on the resonance itself, driving the tip (and, through
    // mechanical crosstalk, its neighbours) Q times harder.
    bad("resonance_guard_hz", resonance_guard_hz,
        "it must be > 0 with an actuator resonance (" + fmt(actuator_resonance_hz, 10) +
            " Hz): a tone on the resonance drives the tip Q times harder");
  } else if (actuator_resonance_hz > 0.0 && resonance_guard_hz < lpf_cutoff_hz && lpf_cutoff_hz >= fc_min) {
    // Closer, the resonance sits in the tone's lock-in passband: the thermal motion it rings up
    // is read as di/dz (a tone 116 Hz from a MEMS resonance read with 17 % noise).
    bad("resonance_guard_hz", resonance_guard_hz,
        "it must be at least lpf_cutoff_hz (" + fmt(lpf_cutoff_hz, 10) +
            " Hz) with an actuator resonance, or the resonance lies in a tone's lock-in passband");
  }
  if (!(std::isfinite(min_rejection_db) && min_rejection_db >= 0.0)) {
    bad("min_rejection_db", min_rejection_db, "it must be finite and >= 0");
  }
  if (!(std::isfinite(comb_base_hz) && comb_base_hz >= 0.0)) {
    bad("comb_base_hz", comb_base_hz, "it must be >= 0 (0 = choose)");
  }
  if (!periodic_comb && comb_base_hz != 0.0) {
    bad("comb_base_hz", comb_base_hz, "it is only used with periodic_comb = true; leave it 0");
  }
  if (periodic_comb && comb_base_hz > 0.0) {
    // The comb's aliases repeat every m slots of fs / m; with fewer than kMinSlots no tone sits
    // inside (0, fs/2) clear of its own aliases.
    if (!(comb_base_hz < 0.5 * sample_rate_hz))
      bad("comb_base_hz", comb_base_hz, "it must be below fs/2 (0 = choose)");
    const long m = comb_grid(sample_rate_hz, comb_base_hz).first;
    if (m < ToneSlotSearch::kMinSlots)
      bad("comb_base_hz", comb_base_hz,
          "its multiples fold onto only " + std::to_string(m) + " points per sample rate, and a comb needs " +
              std::to_string(ToneSlotSearch::kMinSlots) +
              " (choose a base whose ratio to fs, in lowest terms p/m, has m >= 4; 0 = choose)");
  }
  if (!(intermod_level >= 0.0 && intermod_level <= 1.0)) {
    bad("intermod_level", intermod_level, "it must lie in [0, 1] (1 = unknown)");
  }
  if (!(std::isfinite(modulation_depth) && modulation_depth >= 0.0 && modulation_depth < 50.0)) {
    bad("modulation_depth", modulation_depth, "it must lie in [0, 50) (2 kappa a; 0 = unknown)");
  }
}
double FrequencyPlan::max_scan_speed_nm_per_s(double feature_period_nm) const {
  if (!(std::isfinite(feature_period_nm) && feature_period_nm > 0.0)) {
    std::ostringstream m;
    m << "FrequencyPlan::max_scan_speed_nm_per_s: feature_period_nm = " << feature_period_nm
      << " is invalid; it must be finite and > 0";
    throw std::invalid_argument(m.str());
  }
  return loop_bandwidth_limit_hz * feature_period_nm;
}

std::string FrequencyPlan::describe() const {
  std::ostringstream s;
  s << std::setprecision(6);
  s << "Frequency plan: " << frequencies_hz.size() << " tone(s) per channel at fs "
    << sample_rate_hz << " Hz";
  if (comb_base_hz > 0.0) s << ", periodic comb on multiples of " << comb_base_hz << " Hz";
  s << "\n ";
  for (std::size_t j = 0; j < frequencies_hz.size(); ++j) {
    s << " f" << j << " = " << frequencies_hz[j] << " Hz";
  }
  s << std::setprecision(4);
  s << "\n  guaranteed rejection " << guaranteed_rejection_db << " dB per interferer (required "
    << required_rejection_db << " dB), " << aggregate_rejection_db
    << " dB for all of them at once, " << removal_rejection_db
    << " dB for all that one tone brings; closest interferer " << min_offset_hz
    << " Hz from a passband: " << worst_interferer << "\n";
  s << "  LPF " << kind_name(lpf_kind) << " order " << lpf_order << " at " << lpf_cutoff_hz
    << " Hz: di/dz loop bandwidth <= " << loop_bandwidth_limit_hz
    << " Hz (45 deg LPF lag), scan speed <= " << max_scan_speed_nm_per_s(1.0)
    << " nm/s per nm of feature period\n";
  s << "  trade-off: this spacing allows an LPF cutoff up to " << max_lpf_cutoff_hz
    << " Hz (loop bandwidth " << max_loop_bandwidth_hz << " Hz) at " << required_rejection_db
    << " dB; more tones per channel pack them closer and lower both";
  return s.str();
}

double lpf_phase_lag_frequency_hz(LowpassKind kind, int order, double cutoff_hz,
                                  double sample_rate_hz, double lag_rad) {
  const auto sections = design_lowpass(kind, order, cutoff_hz, sample_rate_hz);
  if (!(lag_rad > 0.0 && lag_rad < 0.5 * kPi * order)) {
    std::ostringstream m;
    m << "lpf_phase_lag_frequency_hz: lag_rad = " << lag_rad << " is invalid; it must lie in (0, "
      << 0.5 * kPi * order << ") for order " << order;
    throw std::invalid_argument(m.str());
  }
  // Sum of section phases: each stays inside (-pi, 0] below Nyquist, so no unwrapping needed.
  auto lag = [&](double f) {
    double a = 0.0;
    for (const Biquad& q : sections) a -= std::arg(q.response(f, sample_rate_hz));
    return a;
  };
  double lo = 0.0, hi = cutoff_hz;
  while (lag(hi) < lag_rad) {
    lo = hi;
    hi = std::min(2.0 * hi, 0.5 * sample_rate_hz * (1.0 - 1e-12));
    if (hi >= 0.5 * sample_rate_hz * (1.0 - 1e-12) && lag(hi) < lag_rad) return hi;
  }
  for (int i = 0; i < 100; ++i) {
    const double mid = 0.5 * (lo + hi);
    (lag(mid) < lag_rad ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

double guaranteed_rejection_db(const std::vector<double>& frequencies_hz,
                               const FrequencyPlanRequest& request) {
  request.validate();
  const InterferenceModel model(request.sample_rate_hz, request.harmonics, request.intermod_order,
                                request.lpf_kind, request.lpf_order, request.lpf_cutoff_hz);
  if (frequencies_hz.empty()) return kInf;
  const double unkept = unkept_harmonics(model, frequencies_hz, request.harmonics, request.modulation_depth).db;
  return std::min(model.rejection_db(frequencies_hz), unkept);
}


std::string plan_violations(const std::vector<double>& frequencies_hz,
                            const FrequencyPlanRequest& r) {
  r.validate();
  std::ostringstream s;
  s << std::setprecision(8);
  const double fr = r.actuator_resonance_hz, g = r.resonance_guard_hz, fs = r.sample_rate_hz;
  auto seen_as = [&](double x) {  // where x and the resonance meet, as sampling folds them
    std::ostringstream w;
    w << std::setprecision(8);
    if (const double fx = fold_hz(x, fs); fx != x) w << " (it aliases to " << fx << " Hz)";
    if (const double ff = fold_hz(fr, fs); ff != fr) {
      w << " (sampled at " << fs << " Hz, the resonance shows at " << ff << " Hz)";
    }
    return w.str();
  };
  for (std::size_t k = 0; k < frequencies_hz.size(); ++k) {
    const double f = frequencies_hz[k];
    if (!(f >= r.band_lo_hz && f <= r.band_hi_hz)) {
      s << "f" << k << " = " << f << " Hz is outside [" << r.band_lo_hz << ", " << r.band_hi_hz
        << "] Hz\n";
    }
    if (fr > 0.0) {
      if (resonance_distance_hz(f, fr, fs) < g) {
        s << "f" << k << " = " << f << " Hz is within " << g << " Hz of the actuator resonance "
          << fr << " Hz" << seen_as(f) << "\n";
      }
      if (r.resonance_guard_2f && resonance_distance_hz(2.0 * f, fr, fs) < g) {
        s << "2*f" << k << " = " << 2.0 * f << " Hz is within " << g
          << " Hz of the actuator resonance " << fr << " Hz" << seen_as(2.0 * f) << "\n";
      }
    }
  }
  return s.str();
}

namespace {
// The plan for tones the decision accepted (decide_plan: they meet the threshold, and no
// harmonic left out breaks it), rated under the request's own model.
FrequencyPlan accepted_plan(const FrequencyPlanRequest& request, SearchOutcome& o) {
  const SearchContext c(request);
  ToneSet& f = o.found;
  const double comb_base = o.comb_base;
  std::sort(f.tones.begin(), f.tones.end());
  InterferenceModel::Worst worst;
  FrequencyPlan plan;
  plan.min_offset_hz = c.model.min_offset_hz(f.tones, &worst);
  plan.frequencies_hz = std::move(f.tones);
  plan.guaranteed_rejection_db = c.model.rejection_db(plan.min_offset_hz);
  const Unkept unkept = unkept_harmonics(c.model, plan.frequencies_hz, request.harmonics, request.modulation_depth);
  plan.aggregate_rejection_db = c.model.aggregate_rejection_db(plan.frequencies_hz);
  plan.removal_rejection_db = std::min(
      c.model.removal_rejection_db(plan.frequencies_hz, request.modulation_depth, request.intermod_level),
      unkept.db);
  plan.unmodelled_harmonic_db = unkept.db;
  plan.required_rejection_db = request.min_rejection_db;
  {
    std::ostringstream w;
    w << std::setprecision(6) << worst.interferer << " (" << worst.interferer_hz << " Hz) vs f"
      << worst.victim;
    plan.worst_interferer = w.str();
  }
  if (unkept.db < plan.guaranteed_rejection_db) {
    // A harmonic the model does not keep clear lands closer than anything it does.
    plan.guaranteed_rejection_db = unkept.db;
    std::ostringstream w;
    w << std::setprecision(6) << unkept.h << "*f" << unkept.j << " ("
      << unkept.h * plan.frequencies_hz[static_cast<std::size_t>(unkept.j)] << " Hz, a harmonic above "
      << request.harmonics << ", not kept clear) vs f" << unkept.k;
    plan.worst_interferer = w.str();
  }
  if (std::isfinite(unkept.db)) {
    // Added in phase to the rest, as the aggregate is.
    plan.aggregate_rejection_db =
        -20.0 * std::log10(std::pow(10.0, -plan.aggregate_rejection_db / 20.0) + std::pow(10.0, -unkept.db / 20.0));
  }
  plan.lpf_kind = request.lpf_kind;
  plan.lpf_order = request.lpf_order;
  plan.lpf_cutoff_hz = request.lpf_cutoff_hz;
  plan.sample_rate_hz = request.sample_rate_hz;
  plan.comb_base_hz = request.periodic_comb ? comb_base : 0.0;
  plan.loop_bandwidth_limit_hz =
      lpf_phase_lag_frequency_hz(request.lpf_kind, request.lpf_order, request.lpf_cutoff_hz,
                                 request.sample_rate_hz);
  // offset_for_rejection scales as tan(pi d / fs) = ratio * tan(pi fc / fs) for any fc.
  const double fs = request.sample_rate_hz;
  const double ratio = std::tan(kPi * c.d_req / fs) / std::tan(kPi * request.lpf_cutoff_hz / fs);
  const double fc_cap = 0.499 * fs;
  const double t_d = std::tan(kPi * plan.min_offset_hz / fs);
  plan.max_lpf_cutoff_hz =
      ratio > 0.0 ? std::min(fc_cap, fs / kPi * std::atan(t_d / ratio)) : fc_cap;
  plan.max_loop_bandwidth_hz =
      plan.max_lpf_cutoff_hz > 0.0
          ? lpf_phase_lag_frequency_hz(request.lpf_kind, request.lpf_order,
                                       plan.max_lpf_cutoff_hz, fs)
          : 0.0;
  return plan;
}
}  // namespace

FrequencyPlan plan_frequencies(const FrequencyPlanRequest& request) {
  request.validate();
  const int n = request.tips_per_channel;
  PlanDecision d = decide_plan(request, n);
  if (!d.accepted) refuse_plan(request, d);
  // Maximise the spacing with the harmonics the decision kept clear. The spacing is what the
  // search maximises, not a harmonic left out that the tones found may put near a passband: while
  // one such harmonic breaks the request, or limits what the plan guarantees, keep it clear too
  // and maximise again (the decision's first fit, or a plan held to 60.4 dB by a 7th harmonic,
  // where keeping 8 clear gives 95.5). The plan guaranteeing more wins; a few rounds at most.
  FrequencyPlan best = accepted_plan(request, d.outcome);
  FrequencyPlanRequest kept = request;
  kept.harmonics = d.kept_harmonics;
  for (int round = 0; round < 12 && kept.harmonics <= 100; ++round) {
    const SearchContext c(kept);
    SearchOutcome o = search_tones(c, n, true);
    if (!o.feasible) break;
    const Unkept u = unkept_harmonics(c.model, o.found.tones, request.harmonics, request.modulation_depth);
    if (u.db >= request.min_rejection_db) {
      FrequencyPlan maximised = accepted_plan(request, o);
      const double got = maximised.guaranteed_rejection_db;
      if (got > best.guaranteed_rejection_db) best = std::move(maximised);
      if (!(u.db <= got + 1e-9)) break;  // no harmonic left out limits it
    }
    if (u.h <= kept.harmonics) break;
    kept.harmonics = u.h;
  }
  return best;
}

}  // namespace stmarray::mux
