#include "multiplexer/frequency_planner.hpp"

#include <algorithm>
#include <cmath>
#include <iomanip>
#include <limits>
#include <numbers>
#include <sstream>
#include <tuple>
#include <utility>

#include "multiplexer/interference_model.hpp"
#include "multiplexer/plan_advice.hpp"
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

struct Interval {
  double lo, hi;
};

// [band_lo, band_hi] without the open neighbourhoods of the actuator resonance around f (and,
// with resonance_guard_2f, around 2 f).
std::vector<Interval> allowed_intervals(const FrequencyPlanRequest& r) {
  std::vector<Interval> out{{r.band_lo_hz, r.band_hi_hz}};
  if (r.actuator_resonance_hz <= 0.0 || r.resonance_guard_hz <= 0.0) return out;
  const double fr = r.actuator_resonance_hz, g = r.resonance_guard_hz;
  std::vector<Interval> cuts{{fr - g, fr + g}};
  if (r.resonance_guard_2f) {
    cuts.push_back({0.5 * (fr - g), 0.5 * (fr + g)});
    // 2f above Nyquist aliases to fs - 2f, and a sampled force pushes there too.
    const double fs = r.sample_rate_hz;
    cuts.push_back({0.5 * (fs - fr - g), 0.5 * (fs - fr + g)});
  }
  for (const Interval cut : cuts) {
    std::vector<Interval> next;
    for (const Interval& iv : out) {
      if (cut.hi <= iv.lo || cut.lo >= iv.hi) {
        next.push_back(iv);
        continue;
      }
      if (cut.lo >= iv.lo) next.push_back({iv.lo, cut.lo});
      if (cut.hi <= iv.hi) next.push_back({cut.hi, iv.hi});
    }
    out = std::move(next);
  }
  return out;
}

// Everything one planning run needs, derived once from the request.
struct Context {
  const FrequencyPlanRequest& req;
  InterferenceModel model;
  std::vector<Interval> allowed;
  double allowed_length = 0.0;
  double d_req = 0.0;     // offset that gives min_rejection_db
  double d_search = 0.0;  // the same with a hair of margin against rounding
  double grid_step = 1.0;  // scale of the polishing moves
  // Scales the budgets that decide feasibility: below 1 only for the advice's probes, which may
  // then refuse what the planner would accept, never the reverse (a depth-first search that
  // succeeds within a budget succeeds within any larger one).
  double budget_scale = 1.0;

  explicit Context(const FrequencyPlanRequest& r)
      : req(r),
        model(r.sample_rate_hz, r.harmonics, r.intermod_order, r.lpf_kind, r.lpf_order,
              r.lpf_cutoff_hz),
        allowed(allowed_intervals(r)) {
    for (const Interval& iv : allowed) allowed_length += iv.hi - iv.lo;
    d_req = model.offset_for_rejection_hz(r.min_rejection_db);
    d_search = d_req * (1.0 + 1e-9);
    grid_step = d_req > 0.0 ? d_req / 8.0 : (r.band_hi_hz - r.band_lo_hz) / 256.0;
  }

  // N tones at least d apart need room: the most that any spacing allows.
  long spacing_cap() const {
    if (d_req <= 0.0) return std::numeric_limits<long>::max();
    long cap = 0;
    for (const Interval& iv : allowed) {
      cap += static_cast<long>(std::floor((iv.hi - iv.lo) / d_req)) + 1;
    }
    return cap;
  }

  const Interval* interval_of(double x) const {
    for (const Interval& iv : allowed) {
      if (x >= iv.lo && x <= iv.hi) return &iv;
    }
    return nullptr;
  }

  bool feasible(double d) const { return model.rejection_db(d) >= req.min_rejection_db; }
};

// (global min, the moved tone's own worst): maximised lexicographically.
struct Score {
  double global, own;
};

bool better(const Score& a, const Score& b) {
  constexpr double eps = 1e-7;
  if (a.global > b.global + eps) return true;
  if (a.global < b.global - eps) return false;
  return a.own > b.own + eps;
}

struct Found {
  std::vector<double> tones;
  double d = -kInf;
};

// Candidate checks allowed for the decision that settles feasibility, and for each probe of
// the maximisation (larger thresholds; failing there only costs optimality).
constexpr long kDecisionBudget = 1'000'000;
constexpr long kImproveBudget = 150'000;

long decision_budget(const Context& c, long budget) {
  return std::max(1L, static_cast<long>(static_cast<double>(budget) * c.budget_scale));
}

// Grid slots s (tone s * fs / m) that lie in the allowed set and are multiples of stride.
std::vector<long> slots_in(const Context& c, long m, long stride) {
  const double q = c.req.sample_rate_hz / static_cast<double>(m);
  std::vector<long> out;
  const auto first = static_cast<long>(std::ceil(c.req.band_lo_hz / q / stride - 1e-9));
  const auto last = static_cast<long>(std::floor(c.req.band_hi_hz / q / stride + 1e-9));
  for (long k = std::max(1L, first); k <= last; ++k) {
    const long s = k * stride;
    const double x = static_cast<double>(s) * q;
    if (2 * s < m && c.interval_of(x) != nullptr) out.push_back(s);
  }
  return out;
}

std::vector<double> to_hz(const std::vector<long>& slots, double q) {
  std::vector<double> f;
  for (long s : slots) f.push_back(static_cast<double>(s) * q);
  return f;
}

// Moves one tone at a time to the best point of a fine grid (then refined) while the smallest
// offset improves; polishes a discrete solution off the grid.
Found polish(const Context& c, std::vector<double> f, int passes) {
  const std::size_t n = f.size();
  double d = c.model.min_offset_hz(f);
  for (int pass = 0; pass < passes; ++pass) {
    bool moved = false;
    for (std::size_t t = 0; t < n; ++t) {
      std::vector<double> others;
      for (std::size_t j = 0; j < n; ++j) {
        if (j != t) others.push_back(f[j]);
      }
      const InterferenceModel::Probe p(c.model, std::move(others));
      const double fixed = p.fixed_min_offset_hz();
      auto score = [&](double x) {
        const double own = p.offset_involving_hz(x);
        return Score{std::min(fixed, own), own};
      };
      const Score current = score(f[t]);
      double bx = f[t];
      Score bs = current;
      // Local window of +-2 grid steps around the tone, then refinements.
      double step = c.grid_step;
      for (int level = 0; level < 3; ++level) {
        const Interval* iv = c.interval_of(bx);
        if (iv == nullptr) break;
        const double centre = bx;
        for (int i = -32; i <= 32; ++i) {
          const double x = std::clamp(centre + i * step / 16.0, iv->lo, iv->hi);
          const Score s = score(x);
          if (better(s, bs)) {
            bs = s;
            bx = x;
          }
        }
        step /= 16.0;
      }
      if (better(bs, current)) {
        f[t] = bx;
        moved = true;
      }
    }
    const double nd = c.model.min_offset_hz(f);
    if (!moved || nd <= d) {
      d = std::max(d, nd);
      break;
    }
    d = nd;
  }
  const double final_d = c.model.min_offset_hz(f);
  return {std::move(f), final_d};
}

// fs / base as a ratio of integers: base = stride * fs / m. Throws if no small ratio exists.
std::pair<long, long> comb_grid(double fs, double base) {
  constexpr long kMaxM = 4'000'000;
  for (long m = 1; m <= kMaxM; ++m) {
    const double p = base * static_cast<double>(m) / fs;
    const double r = std::nearbyint(p);
    // Exact up to double rounding: a base that is only approximately commensurate would put
    // aliases off the comb.
    if (r >= 1.0 && std::abs(p - r) <= 1e-12 * r) return {m, static_cast<long>(r)};
  }
  std::ostringstream msg;
  msg << "FrequencyPlanRequest: comb_base_hz = " << base << " with sample_rate_hz = " << fs
      << " is invalid for a periodic comb: comb_base_hz / sample_rate_hz must be a ratio of "
         "integers p / m with m <= "
      << kMaxM << " (e.g. a divisor of the sample rate)";
  throw std::invalid_argument(msg.str());
}

struct Outcome {
  Found found;
  double comb_base = 0.0;
  bool feasible = false;
};

long need_steps(const Context& c, double q) {
  return std::max(1L, static_cast<long>(std::ceil(c.d_search / q - 1e-12)));
}

// n multiples of base = stride * fs / m with every interferer on a tone's slot kept out.
// t_steps = 0: the threshold the request needs on that grid.
bool comb_attempt(const Context& c, int n, long m, long stride, long budget, std::vector<long>& sol,
                  long t_steps = 0) {
  ToneSlotSearch s(m, slots_in(c, m, stride), c.req.harmonics, c.req.intermod_order);
  const double q = c.req.sample_rate_hz / static_cast<double>(m);
  const long t = t_steps > 0 ? t_steps : need_steps(c, q);
  return s.find(n, t, budget, sol);
}

// For the refusal message: the largest comb base (any size) on which n tones fit with no
// product on a tone, i.e. the best spacing this planner can offer n tones.
Found best_effort(const Context& c, int n) {
  Found out;
  const double fs = c.req.sample_rate_hz;
  const double band = c.req.band_hi_hz - c.req.band_lo_hz;
  const double b_max = n >= 2 ? band / (n - 1) : c.req.band_hi_hz;
  const long m_lo = std::max(ToneSlotSearch::kMinSlots, static_cast<long>(std::ceil(fs / b_max - 1e-9)));
  const long m_hi = std::min(4'000'000L, static_cast<long>(std::ceil(fs / (band / (16.0 * n)))));
  std::vector<long> sol;
  if (m_hi < m_lo || !comb_attempt(c, n, m_hi, 1, kImproveBudget, sol, 1)) return out;
  long good = m_hi, bad_m = m_lo - 1;
  while (good - bad_m > 1) {
    const long mid = bad_m + (good - bad_m) / 2;
    std::vector<long> trial;
    if (comb_attempt(c, n, mid, 1, kImproveBudget / 4, trial, 1)) {
      good = mid;
      sol = std::move(trial);
    } else {
      bad_m = mid;
    }
  }
  out.tones = to_hz(sol, fs / static_cast<double>(good));
  out.d = c.model.min_offset_hz(out.tones);
  return out;
}

// Largest base fs / m (m integer, base >= the required offset, so an interferer off a tone is far
// enough) that fits n tones. Feasibility is decided at the smallest such base; with `improve`,
// bisection on m finds the boundary (more slots fit more easily), and a short scan of larger
// bases picks up exceptions. Returns m (0 if none) and the slots.
long comb_auto(const Context& c, int n, bool improve, std::vector<long>& sol) {
  const double fs = c.req.sample_rate_hz;
  const double band = c.req.band_hi_hz - c.req.band_lo_hz;
  const double b_max = n >= 2 ? band / (n - 1) : c.req.band_hi_hz;
  const long m_lo = std::max(ToneSlotSearch::kMinSlots, static_cast<long>(std::ceil(fs / b_max - 1e-9)));
  long m_hi = c.d_search > 0.0 ? static_cast<long>(std::floor(fs / c.d_search)) : m_lo + 64L * n;
  m_hi = std::min(m_hi, 4'000'000L);
  if (m_hi < m_lo || !comb_attempt(c, n, m_hi, 1, decision_budget(c, kDecisionBudget), sol)) return 0;
  if (!improve) return m_hi;
  long good = m_hi, bad_m = m_lo - 1;
  while (good - bad_m > 1) {
    const long mid = bad_m + (good - bad_m) / 2;
    std::vector<long> trial;
    if (comb_attempt(c, n, mid, 1, kImproveBudget, trial)) {
      good = mid;
      sol = std::move(trial);
    } else {
      bad_m = mid;
    }
  }
  for (long mm = std::max(m_lo, good - 16); mm < good; ++mm) {
    std::vector<long> trial;
    if (comb_attempt(c, n, mm, 1, kImproveBudget / 4, trial)) {
      sol = std::move(trial);
      return mm;
    }
  }
  return good;
}

// Fine grid (about an eighth of the required offset): depth first at the required threshold,
// then the threshold raised while it still fits. Returns false if the threshold does not fit;
// `best_effort` then holds the best lower threshold found (for the refusal message).
bool fine_search(const Context& c, int n, bool improve, long decision_budget, Found& found,
                 Found* best_effort) {
  const double fs = c.req.sample_rate_hz;
  const double band = c.req.band_hi_hz - c.req.band_lo_hz;
  const double q_target = c.d_req > 0.0 ? std::min(c.d_req / 8.0, band / 8.0) : band / (32.0 * n);
  const long m = std::clamp(static_cast<long>(std::ceil(fs / q_target)), 16L, 4'000'000L);
  const double q = fs / static_cast<double>(m);
  ToneSlotSearch s(m, slots_in(c, m, 1), c.req.harmonics, c.req.intermod_order);
  std::vector<long> sol;
  long t_ok = need_steps(c, q);
  if (!s.find(n, t_ok, decision_budget, sol)) {
    if (best_effort) {
      long lo = 0, hi = t_ok;
      std::vector<long> best;
      while (hi - lo > 1) {
        const long t_try = lo + (hi - lo) / 2;
        std::vector<long> trial;
        if (s.find(n, t_try, kImproveBudget, trial)) {
          lo = t_try;
          best = std::move(trial);
        } else {
          hi = t_try;
        }
      }
      if (!best.empty()) {
        best_effort->tones = to_hz(best, q);
        best_effort->d = c.model.min_offset_hz(best_effort->tones);
      }
    }
    return false;
  }
  if (improve) {
    long t_bad = -1;
    while (t_bad < 0) {
      const long t_try = t_ok + std::max(1L, t_ok / 2);
      std::vector<long> trial;
      if (2 * t_try > m || !s.find(n, t_try, kImproveBudget, trial)) {
        t_bad = t_try;
      } else {
        t_ok = t_try;
        sol = std::move(trial);
      }
    }
    while (t_bad - t_ok > std::max(1L, t_ok / 64)) {
      const long t_try = t_ok + (t_bad - t_ok) / 2;
      std::vector<long> trial;
      if (s.find(n, t_try, kImproveBudget, trial)) {
        t_ok = t_try;
        sol = std::move(trial);
      } else {
        t_bad = t_try;
      }
    }
  }
  found.tones = to_hz(sol, q);
  found.d = c.model.min_offset_hz(found.tones);
  return true;
}

// One planning run for n tones. Feasibility is decided by budgeted depth-first searches at the
// required threshold, so the answer is a deterministic function of the request; `improve`
// then maximises the closest-interferer offset.
Outcome run_search(const Context& c, int n, bool improve) {
  Outcome out;
  if (c.allowed.empty() || static_cast<long>(n) > c.spacing_cap()) return out;
  const double fs = c.req.sample_rate_hz;

  if (c.req.periodic_comb) {
    std::vector<long> sol;
    long m = 0, stride = 1;
    if (c.req.comb_base_hz > 0.0) {
      std::tie(m, stride) = comb_grid(fs, c.req.comb_base_hz);
      if (!comb_attempt(c, n, m, stride, decision_budget(c, kDecisionBudget), sol)) return out;
    } else {
      m = comb_auto(c, n, improve, sol);
      if (m == 0) return out;
    }
    const double q = fs / static_cast<double>(m);
    out.found.tones = to_hz(sol, q);
    out.found.d = c.model.min_offset_hz(out.found.tones);
    out.comb_base = q * static_cast<double>(stride);
    out.feasible = c.feasible(out.found.d);
    return out;
  }

  // Free placement. Comb-structured sets are tried first because they are dense: on a comb
  // whose base divides fs, products pile onto the same few comb points instead of each ruling
  // out a window of its own. The fine grid covers what a comb cannot; the better one is
  // polished off the grid.
  Found best;
  std::vector<long> comb_sol;
  if (const long m = comb_auto(c, n, improve, comb_sol); m > 0) {
    best.tones = to_hz(comb_sol, fs / static_cast<double>(m));
    best.d = c.model.min_offset_hz(best.tones);
    if (!improve && c.feasible(best.d)) {
      out.found = std::move(best);
      out.feasible = true;
      return out;
    }
  }
  // When the comb found nothing the fine grid rarely does: it gets a smaller budget then, which
  // keeps refusals (and the largest-count bisection) fast.
  Found fine;
  const bool have_comb = !best.tones.empty();
  if (fine_search(c, n, improve, decision_budget(c, kImproveBudget * (have_comb ? 1 : 2)), fine, nullptr) &&
      fine.d > best.d) {
    best = std::move(fine);
  }
  if (best.tones.empty()) {
    if (improve) out.found = best_effort(c, n);  // infeasible; for the message
    return out;
  }
  if (improve) {
    Found p = polish(c, best.tones, 3);
    if (p.d > best.d) best = std::move(p);
  }
  out.found = std::move(best);
  out.feasible = c.feasible(out.found.d);
  return out;
}

std::string fmt(double v, int precision = 4) {
  std::ostringstream s;
  s << std::setprecision(precision) << v;
  return s.str();
}

}  // namespace

void FrequencyPlanRequest::validate() const {
  if (tips_per_channel < 1 || tips_per_channel > 256) {
    bad("tips_per_channel", tips_per_channel, "it must lie in 1..256");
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
  if (!(std::isfinite(lpf_cutoff_hz) && lpf_cutoff_hz > 0.0 && lpf_cutoff_hz < nyq)) {
    bad("lpf_cutoff_hz", lpf_cutoff_hz, "it must lie in (0, " + fmt(nyq, 10) + ") Hz");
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
    bad("resonance_guard_hz", resonance_guard_hz, "it must be finite and >= 0");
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

namespace {
// The fewest harmonics to keep clear so that every one left out is weaker than min_db below the
// signal, wherever it lands (at least `from`).
int harmonics_enough(double depth, double min_db, int from) {
  int h = from;
  while (h < 100 && harmonic_level_db(h + 1, depth) < min_db) ++h;
  return h;
}

// The harmonics above `harmonics`, which the model does not keep clear, where they land: for
// h = H+1, H+2, ... (each weaker than the last) while a harmonic's own level is below the best
// found, its level plus the LPF's rejection at its offset from every tone's passband.
struct Unkept {
  double db = kInf;
  int h = 0, j = -1, k = -1;
  double offset_hz = 0.0;
};
Unkept unkept_harmonics(const InterferenceModel& model, const std::vector<double>& tones, int harmonics,
                        double depth) {
  Unkept u;
  if (!(depth > 0.0)) return u;
  for (int h = harmonics + 1; h <= harmonics + 400; ++h) {
    const double level = harmonic_level_db(h, depth);
    if (!(level < u.db)) break;
    for (std::size_t j = 0; j < tones.size(); ++j) {
      for (std::size_t k = 0; k < tones.size(); ++k) {
        const double off = std::min(model.fold(h * tones[j] - tones[k]), model.fold(h * tones[j] + tones[k]));
        const double db = level + model.rejection_db(off);
        if (db < u.db) u = {db, h, static_cast<int>(j), static_cast<int>(k), off};
      }
    }
  }
  return u;
}
}  // namespace

InfeasiblePlan::InfeasiblePlan(const std::string& message, int requested_count,
                               int largest_feasible_count, double best_rejection_db,
                               std::vector<PlanChange> suggested_changes)
    : std::invalid_argument(message),
      requested_(requested_count),
      largest_(largest_feasible_count),
      best_db_(best_rejection_db),
      changes_(std::make_shared<const std::vector<PlanChange>>(std::move(suggested_changes))) {}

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
  for (std::size_t k = 0; k < frequencies_hz.size(); ++k) {
    const double f = frequencies_hz[k];
    if (!(f >= r.band_lo_hz && f <= r.band_hi_hz)) {
      s << "f" << k << " = " << f << " Hz is outside [" << r.band_lo_hz << ", " << r.band_hi_hz
        << "] Hz\n";
    }
    if (r.actuator_resonance_hz > 0.0) {
      if (std::abs(f - r.actuator_resonance_hz) < r.resonance_guard_hz) {
        s << "f" << k << " = " << f << " Hz is within " << r.resonance_guard_hz
          << " Hz of the actuator resonance " << r.actuator_resonance_hz << " Hz\n";
      }
      if (r.resonance_guard_2f && std::abs(2.0 * f - r.actuator_resonance_hz) < r.resonance_guard_hz) {
        s << "2*f" << k << " = " << 2.0 * f << " Hz (electrostatic drive) is within "
          << r.resonance_guard_hz << " Hz of the actuator resonance " << r.actuator_resonance_hz
          << " Hz\n";
      }
      const double alias = r.sample_rate_hz - 2.0 * f;
      if (r.resonance_guard_2f && 2.0 * f > 0.5 * r.sample_rate_hz &&
          std::abs(alias - r.actuator_resonance_hz) < r.resonance_guard_hz) {
        s << "2*f" << k << " = " << 2.0 * f << " Hz aliases to " << alias << " Hz, within "
          << r.resonance_guard_hz << " Hz of the actuator resonance " << r.actuator_resonance_hz
          << " Hz\n";
      }
    }
  }
  return s.str();
}

namespace {
// The plan for a search outcome that met the threshold. Throws std::invalid_argument when a
// harmonic above `harmonics` (not kept clear) would break it; with plan_frequencies' own
// feasibility this is the planner's whole verdict, which every suggested change is put through.
FrequencyPlan accepted_plan(const FrequencyPlanRequest& request, const Context& c, Outcome& o) {
  Found& f = o.found;
  const double comb_base = o.comb_base;
  std::sort(f.tones.begin(), f.tones.end());
  InterferenceModel::Worst worst;
  FrequencyPlan plan;
  plan.min_offset_hz = c.model.min_offset_hz(f.tones, &worst);
  plan.frequencies_hz = std::move(f.tones);
  plan.guaranteed_rejection_db = c.model.rejection_db(plan.min_offset_hz);
  const Unkept unkept = unkept_harmonics(c.model, plan.frequencies_hz, request.harmonics, request.modulation_depth);
  if (unkept.db < request.min_rejection_db) {
    std::ostringstream m;
    m << std::setprecision(6) << "plan_frequencies: harmonics = " << request.harmonics
      << " is too few for min_rejection_db = " << request.min_rejection_db
      << " dB at this modulation (depth 2 kappa a = " << request.modulation_depth << "): the junction's "
      << "harmonic " << unkept.h << " of " << plan.frequencies_hz[static_cast<std::size_t>(unkept.j)]
      << " Hz, " << std::setprecision(4) << harmonic_level_db(unkept.h, request.modulation_depth)
      << " dB below the di/dz signal, lands " << unkept.offset_hz << " Hz from the passband at "
      << std::setprecision(6) << plan.frequencies_hz[static_cast<std::size_t>(unkept.k)] << " Hz, giving "
      << std::setprecision(4) << unkept.db << " dB. Raise harmonics to "
      << harmonics_enough(request.modulation_depth, request.min_rejection_db, unkept.h) << " (the harmonics it then leaves out are weaker than min_rejection_db wherever they land; "
      << unkept.h << " keeps this one clear, but a new plan may put the next one near a passband), "
         "lower the modulation amplitude, or lower min_rejection_db";
    throw std::invalid_argument(m.str());
  }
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

// Whether a harmonic above `harmonics` can break a plan at all: unkept_harmonics' levels grow
// with the harmonic and the LPF only adds rejection, so if the first one left out is already
// weaker than min_rejection_db, no plan of this request is refused for it.
bool unkept_can_refuse(const FrequencyPlanRequest& r) {
  return r.modulation_depth > 0.0 &&
         !(harmonic_level_db(r.harmonics + 1, r.modulation_depth) > r.min_rejection_db + 1e-6);
}

// The planner's verdict on a request without building a refusal (PlanVerdict). Feasibility is
// decided at the required threshold (the maximising search plan_frequencies runs after that
// only moves tones further apart, so it decides alike; the largest-count bisection relies on
// the same); the maximising search and the unmodelled-harmonic check run only when those
// harmonics can refuse the plan.
bool accepts(const FrequencyPlanRequest& r, PlanCheck check) {
  try {
    r.validate();
    Context c(r);
    if (check == PlanCheck::probe) c.budget_scale = 1.0 / 16.0;
    if (!run_search(c, r.tips_per_channel, false).feasible) return false;
    if (check == PlanCheck::probe || !unkept_can_refuse(r)) return true;
    Outcome o = run_search(c, r.tips_per_channel, true);
    if (!o.feasible) return false;
    accepted_plan(r, c, o);
    return true;
  } catch (const std::invalid_argument&) {
    return false;  // an invalid value, or a harmonic the plan would leave in a passband
  }
}
}  // namespace

FrequencyPlan plan_frequencies(const FrequencyPlanRequest& request) {
  request.validate();
  const Context c(request);
  const int n = request.tips_per_channel;
  Outcome o = run_search(c, n, true);
  if (o.feasible) return accepted_plan(request, c, o);
  const Found& f = o.found;

  // Infeasible: the largest count that fits, by bisection between a count that fits (lo) and
  // one that does not (hi). Every probe is the same deterministic search, so the answer is
  // self-consistent: plan_frequencies succeeds for it and fails for one more.
  int lo = 0;
  int hi = static_cast<int>(std::min<long>(n, c.spacing_cap() + 1));
  while (hi - lo > 1) {
    const int mid = lo + (hi - lo) / 2;
    (run_search(c, mid, false).feasible ? lo : hi) = mid;
  }
  const int largest = lo;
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
  m << " with >= " << request.min_rejection_db << " dB rejection (" << kind_name(request.lpf_kind)
    << " LPF order " << request.lpf_order << " at " << request.lpf_cutoff_hz << " Hz, harmonics "
    << request.harmonics << ", intermodulation order " << request.intermod_order
    << (request.periodic_comb ? ", periodic comb" : "") << "): every interferer must stay >= "
    << c.d_req << " Hz from every passband. ";
  if (c.allowed.empty()) {
    m << "The guard around the actuator resonance leaves no room in the band. ";
  } else if (static_cast<long>(n) > c.spacing_cap()) {
    m << "Spacing alone rules it out: " << n << " tones " << c.d_req << " Hz apart need "
      << (n - 1) * c.d_req << " Hz of band, the allowed band offers " << c.allowed_length
      << " Hz. ";
  } else if (f.tones.empty()) {
    m << "No arrangement was found, even at a smaller spacing. ";
  } else {
    m << "The best arrangement found reaches " << best_db << " dB (closest interferer " << f.d
      << " Hz). ";
  }
  m << "Largest count that fits with these settings: " << largest << ". ";
  // A first guess for the cutoff the count needs: the best spacing found, or the spacing bound
  // (offset_for_rejection scales as tan(pi d / fs) = ratio * tan(pi fc / fs)). Only a guess: the
  // advice offers nothing the planner has not accepted (plan_advice.hpp).
  const double d_avail = !f.tones.empty() ? f.d
                         : n > 1          ? c.allowed_length / (n - 1)
                                          : 0.0;
  const double ratio = std::tan(kPi * c.d_req / fs) / std::tan(kPi * request.lpf_cutoff_hz / fs);
  const double fc_hint = d_avail > 0.0 && ratio > 0.0
                             ? fs / kPi * std::atan(std::tan(kPi * d_avail / fs) / ratio)
                             : std::numeric_limits<double>::quiet_NaN();
  const PlanAdvice advice = advise_plan_changes(request, largest, fc_hint, best_db, accepts);
  m << advice.text;
  throw InfeasiblePlan(m.str(), n, largest, best_db, advice.changes);
}

}  // namespace stmarray::mux
