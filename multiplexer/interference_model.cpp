#include "multiplexer/interference_model.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <sstream>
#include <stdexcept>

namespace stmarray::mux {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kInf = std::numeric_limits<double>::infinity();

// 10 log10(1 + 10^x) without overflow for large x.
double db_one_plus_pow10(double x) {
  return x > 15.0 ? 10.0 * x + 10.0 * std::log10(1.0 + std::pow(10.0, -x))
                  : 10.0 * std::log10(1.0 + std::pow(10.0, x));
}

// One interferer of the from-scratch enumeration, kept as indices so that only the worst one is
// ever turned into text.
struct Term {
  enum Kind { dc, harmonic, sum, difference } kind;
  double g;
  int i = -1, j = -1, m = 0, n = 0;
  int excluded_victim = -1;  // the tone itself is not its own interferer
};

void coeff(std::ostringstream& s, int c, int idx) {
  if (c != 1) s << c << "*";
  s << "f" << idx;
}

// (ostringstream rather than string operator+: GCC 12 -O3 reports a false -Wrestrict there.)
std::string describe(const Term& t) {
  std::ostringstream s;
  switch (t.kind) {
    case Term::dc: s << "DC"; break;
    case Term::harmonic: coeff(s, t.m, t.i); break;
    case Term::sum:
      coeff(s, t.m, t.i);
      s << " + ";
      coeff(s, t.n, t.j);
      break;
    case Term::difference:
      s << "|";
      coeff(s, t.m, t.i);
      s << " - ";
      coeff(s, t.n, t.j);
      s << "|";
      break;
  }
  return s.str();
}

}  // namespace

InterferenceModel::InterferenceModel(double sample_rate_hz, int harmonics, int intermod_order,
                                     LowpassKind lpf_kind, int lpf_order, double lpf_cutoff_hz)
    : fs_(sample_rate_hz),
      harmonics_(harmonics),
      intermod_order_(intermod_order),
      kind_(lpf_kind),
      order_(lpf_order) {
  std::ostringstream m;
  if (!(std::isfinite(sample_rate_hz) && sample_rate_hz > 0.0)) {
    m << "InterferenceModel: sample_rate_hz = " << sample_rate_hz << " must be finite and > 0";
  } else if (harmonics < 1 || harmonics > 100) {
    m << "InterferenceModel: harmonics = " << harmonics << " is invalid; it must lie in 1..100";
  } else if (intermod_order < 0 || intermod_order > 10) {
    m << "InterferenceModel: intermod_order = " << intermod_order
      << " is invalid; it must lie in 0..10 (values below 2 model no intermodulation)";
  }
  if (!m.str().empty()) throw std::invalid_argument(m.str());
  // Same validation, same designs as the lock-in itself.
  (void)design_lowpass(lpf_kind, lpf_order, lpf_cutoff_hz, sample_rate_hz);
  k_ = std::tan(kPi * lpf_cutoff_hz / fs_);
  if (kind_ == LowpassKind::rc_cascade) k_ /= std::sqrt(std::pow(2.0, 1.0 / order_) - 1.0);
  for (int a = 1; a < intermod_order_; ++a) {
    for (int b = 1; a + b <= intermod_order_; ++b) combos_.emplace_back(a, b);
  }
}

double InterferenceModel::fold(double x) const noexcept { return fold_hz(x, fs_); }

double InterferenceModel::rejection_db(double offset_hz) const {
  const double d = fold(offset_hz);
  if (d == 0.0) return 0.0;
  const double lr = std::log10(std::tan(kPi * d / fs_) / k_);
  if (kind_ == LowpassKind::butterworth) return db_one_plus_pow10(2.0 * order_ * lr);
  return order_ * db_one_plus_pow10(2.0 * lr);
}

double InterferenceModel::offset_for_rejection_hz(double rejection_db) const {
  if (!(rejection_db > 0.0)) return 0.0;
  if (std::isinf(rejection_db)) return 0.5 * fs_;
  double log10_r;
  if (kind_ == LowpassKind::butterworth) {
    // r^(2n) = 10^(R/10) - 1
    const double x = rejection_db / 10.0;
    const double log10_pow = x > 15.0 ? x + std::log10(1.0 - std::pow(10.0, -x))
                                      : std::log10(std::pow(10.0, x) - 1.0);
    log10_r = log10_pow / (2.0 * order_);
  } else {
    // per section: r^2 = 10^(R / (10 n)) - 1
    const double x = rejection_db / (10.0 * order_);
    const double log10_pow = x > 15.0 ? x + std::log10(1.0 - std::pow(10.0, -x))
                                      : std::log10(std::pow(10.0, x) - 1.0);
    log10_r = 0.5 * log10_pow;
  }
  const double t = std::pow(10.0, log10_r) * k_;
  return std::isinf(t) ? 0.5 * fs_ : fs_ / kPi * std::atan(t);
}

namespace {
// Every modelled interferer of a tone set (see the header), and a check of the tones.
std::vector<Term> model_terms(const std::vector<double>& tones, double fs, int harmonics,
                              const std::vector<std::pair<int, int>>& combos, const char* who) {
  for (std::size_t k = 0; k < tones.size(); ++k) {
    if (!(std::isfinite(tones[k]) && tones[k] > 0.0 && tones[k] < 0.5 * fs)) {
      std::ostringstream m;
      m << "InterferenceModel::" << who << ": tone " << k << " = " << tones[k]
        << " Hz is invalid; tones must lie in (0, " << 0.5 * fs << ") Hz";
      throw std::invalid_argument(m.str());
    }
  }
  const int n = static_cast<int>(tones.size());
  std::vector<Term> terms;
  terms.push_back({Term::dc, 0.0});
  for (int j = 0; j < n; ++j) {
    for (int h = 1; h <= harmonics; ++h) {
      terms.push_back({Term::harmonic, h * tones[j], j, -1, h, 0, h == 1 ? j : -1});
    }
  }
  for (int i = 0; i < n; ++i) {
    for (int j = i + 1; j < n; ++j) {
      for (const auto& [a, b] : combos) {
        terms.push_back({Term::sum, a * tones[i] + b * tones[j], i, j, a, b});
        terms.push_back({Term::difference, std::abs(a * tones[i] - b * tones[j]), i, j, a, b});
      }
    }
  }
  return terms;
}
}  // namespace

double harmonic_level_db(int harmonic, double depth) {
  // From the series I_n(x) = sum_m (x/2)^(2m+n) / (m! (m+n)!), in logs so that high orders and
  // small depths neither overflow nor underflow.
  if (harmonic < 1 || !(depth >= 0.0 && std::isfinite(depth)))
    throw std::invalid_argument("harmonic_level_db: harmonic must be >= 1 and depth finite and >= 0, got " +
                                std::to_string(harmonic) + " and " + std::to_string(depth));
  if (harmonic == 1) return 0.0;
  if (depth == 0.0) return std::numeric_limits<double>::infinity();
  auto log_i = [&](int n) {
    const double lx = std::log(0.5 * depth);
    double sum = 1.0;
    for (int m = 1; m < 200; ++m) {
      const double t = std::exp(2.0 * m * lx - std::lgamma(m + 1.0) - std::lgamma(m + n + 1.0) +
                                std::lgamma(n + 1.0));
      sum += t;
      if (t < 1e-17 * sum) break;
    }
    return n * lx - std::lgamma(n + 1.0) + std::log(sum);
  };
  return 20.0 / std::log(10.0) * (log_i(1) - log_i(harmonic));
}

double InterferenceModel::mixer_gain(double g_hz, double fk_hz) const {
  // An interferer at g reaches the mixer output at g - f_k and at g + f_k: both, through the LPF.
  auto gain = [&](double offset_hz) { return std::pow(10.0, -rejection_db(offset_hz) / 20.0); };
  return gain(fold(g_hz - fk_hz)) + gain(fold(g_hz + fk_hz));
}

double InterferenceModel::removal_rejection_db(const std::vector<double>& tones, double modulation_depth,
                                               double intermod_level) const {
  const std::vector<Term> terms = model_terms(tones, fs_, harmonics_, combos_, "removal_rejection_db");
  const int n = static_cast<int>(tones.size());
  double worst = 0.0;
  for (int k = 0; k < n; ++k) {
    const double fk = tones[k];
    for (int j = 0; j < n; ++j) {
      if (j == k) continue;
      double sum = 0.0;
      for (const Term& t : terms) {
        const bool involves = t.kind == Term::dc || t.i == j || t.j == j;
        if (!involves || t.excluded_victim == k) continue;
        double w = 1.0;
        if (t.kind == Term::harmonic) w = std::pow(10.0, -harmonic_level_db(t.m, modulation_depth) / 20.0);
        if (t.kind == Term::sum || t.kind == Term::difference) w = intermod_level;
        if (w == 0.0) continue;
        sum += w * mixer_gain(t.g, fk);
      }
      worst = std::max(worst, sum);
    }
  }
  return worst > 0.0 ? -20.0 * std::log10(worst) : kInf;
}

double InterferenceModel::aggregate_rejection_db(const std::vector<double>& tones) const {
  // Each interferer reaches the mixer output at g - f_k and at g + f_k (and the wanted tone's
  // image at 2 f_k): all of them at unit amplitude, added in phase, for the worst victim.
  const std::vector<Term> terms = model_terms(tones, fs_, harmonics_, combos_, "aggregate_rejection_db");
  double worst = 0.0;
  for (std::size_t k = 0; k < tones.size(); ++k) {
    const double fk = tones[k];
    double sum = std::pow(10.0, -rejection_db(fold(2.0 * fk)) / 20.0);  // the mixer's image
    for (const Term& t : terms) {
      if (t.excluded_victim == static_cast<int>(k)) continue;
      sum += mixer_gain(t.g, fk);
    }
    worst = std::max(worst, sum);
  }
  return worst > 0.0 ? -20.0 * std::log10(worst) : kInf;
}

double InterferenceModel::min_offset_hz(const std::vector<double>& tones, Worst* worst) const {
  const std::vector<Term> terms = model_terms(tones, fs_, harmonics_, combos_, "min_offset_hz");
  const int n = static_cast<int>(tones.size());
  double best = kInf;
  const Term* best_term = nullptr;
  int best_victim = -1;
  for (int k = 0; k < n; ++k) {
    const double fk = tones[k];
    const double image = fold(2.0 * fk);
    if (image < best) {
      best = image;
      best_term = nullptr;
      best_victim = k;
    }
    for (const Term& t : terms) {
      if (t.excluded_victim == k) continue;
      const double off = std::min(fold(t.g - fk), fold(t.g + fk));
      if (off < best) {
        best = off;
        best_term = &t;
        best_victim = k;
      }
    }
  }
  if (worst) {
    worst->victim = best_victim;
    worst->offset_hz = best;
    if (best_victim < 0) {
      worst->interferer = "none";
      worst->interferer_hz = 0.0;
    } else if (best_term == nullptr) {
      std::ostringstream s;
      s << "mixer image 2*f" << best_victim;
      worst->interferer = s.str();
      worst->interferer_hz = 2.0 * tones[best_victim];
    } else {
      worst->interferer = describe(*best_term);
      worst->interferer_hz = best_term->g;
    }
  }
  return best;
}

InterferenceModel::Probe::Probe(const InterferenceModel& model, std::vector<double> others_hz)
    : m_(&model), others_(std::move(others_hz)) {
  std::sort(others_.begin(), others_.end());
  fixed_ = m_->min_offset_hz(others_);
  const int n = static_cast<int>(others_.size());
  fixed_aliases_.push_back(0.0);  // DC
  for (int j = 0; j < n; ++j) {
    for (int h = 1; h <= m_->harmonics_; ++h) fixed_aliases_.push_back(m_->fold(h * others_[j]));
  }
  for (int i = 0; i < n; ++i) {
    for (int j = i + 1; j < n; ++j) {
      for (const auto& [a, b] : m_->combos_) {
        fixed_aliases_.push_back(m_->fold(a * others_[i] + b * others_[j]));
        fixed_aliases_.push_back(m_->fold(a * others_[i] - b * others_[j]));
      }
    }
  }
  std::sort(fixed_aliases_.begin(), fixed_aliases_.end());
}

double InterferenceModel::Probe::offset_involving_hz(double x) const noexcept {
  const InterferenceModel& m = *m_;
  const double fs = m.fs_;
  // An interferer at g, folded to a in [0, fs/2], reaches victim v at min(|a - v|, fold(a + v));
  // with a, v in [0, fs/2], fold(a + v) = min(a + v, fs - a - v).
  auto nearest = [](const std::vector<double>& sorted, double target) {
    const auto it = std::lower_bound(sorted.begin(), sorted.end(), target);
    double d = kInf;
    if (it != sorted.end()) d = *it - target;
    if (it != sorted.begin()) d = std::min(d, target - *(it - 1));
    return d;
  };
  const bool have_others = !others_.empty();
  const double v_min = have_others ? others_.front() : 0.0;
  const double v_max = have_others ? others_.back() : 0.0;
  auto to_others = [&](double g) {
    if (!have_others) return kInf;
    const double a = m.fold(g);
    return std::min({nearest(others_, a), a + v_min, fs - a - v_max});
  };
  auto to_x = [&](double g) { return std::min(m.fold(g - x), m.fold(g + x)); };

  // x as victim of the fixed interferers.
  double best = std::min({nearest(fixed_aliases_, x), x + fixed_aliases_.front(),
                          fs - x - fixed_aliases_.back()});
  best = std::min(best, m.fold(2.0 * x));  // mixer image
  for (int h = 1; h <= m.harmonics_; ++h) {
    const double g = h * x;
    best = std::min(best, to_others(g));
    if (h >= 2) best = std::min(best, to_x(g));
  }
  for (const double fj : others_) {
    for (const auto& [a, b] : m.combos_) {
      const double s = a * x + b * fj, d = std::abs(a * x - b * fj);
      best = std::min({best, to_others(s), to_others(d), to_x(s), to_x(d)});
    }
  }
  return best;
}

}  // namespace stmarray::mux
