#include "core/engine/trace_recorder.hpp"

#include <stdexcept>

#include "tips/simulated_tip_bank.hpp"

namespace stmarray::engine {

TraceRecorder::TraceRecorder(Eigen::Index n_tips, std::int64_t expected_blocks, bool truth)
    : n_(n_tips), want_truth_(truth) {
  if (n_tips < 1) throw std::invalid_argument("TraceRecorder: n_tips must be >= 1");
  if (expected_blocks < 0) throw std::invalid_argument("TraceRecorder: expected_blocks must be >= 0");
  const auto rows = static_cast<std::size_t>(expected_blocks);
  const auto cells = rows * static_cast<std::size_t>(n_);
  time_s.reserve(rows);
  for (auto* v : {&topography_nm, &current_A, &didz_raw_A, &didz_A_per_m, &barrier_eV, &u_V, &error})
    v->reserve(cells);
  mode.reserve(cells);
  status.reserve(cells);
  if (truth) {
    gap_nm.reserve(cells);
    height_nm.reserve(cells);
  }
}

void TraceRecorder::clear() {
  time_s.clear();
  for (auto* v : {&topography_nm, &current_A, &didz_raw_A, &didz_A_per_m, &barrier_eV, &u_V,
                  &error, &gap_nm, &height_nm})
    v->clear();
  mode.clear();
  status.clear();
}

void TraceRecorder::on_run_start(ArrayEngine& engine) {
  // Restart the bank's truth averages so the first block covers the same samples as the
  // engine's block means.
  if (auto* sim = want_truth_ ? dynamic_cast<tips::SimulatedTipBank*>(&engine.bank()) : nullptr)
    sim->take_block_means(gap_tmp_, h_tmp_);
}

void TraceRecorder::on_block(const ArrayEngine& engine, std::int64_t sample) {
  if (engine.n_tips() != n_) throw std::logic_error("TraceRecorder: tip count mismatch");
  time_s.push_back(static_cast<double>(sample) / engine.sample_rate_hz());
  const auto& u = engine.block_u_V();
  const auto& i = engine.block_current_A();
  const auto& a = engine.block_didz_raw_A();
  const auto& e = engine.block_error();
  const auto& loops = engine.loops();
  for (Eigen::Index k = 0; k < n_; ++k) {
    topography_nm.push_back(engine.topography_nm(k, u[k]));
    current_A.push_back(i[k]);
    didz_raw_A.push_back(a[k]);
    didz_A_per_m.push_back(engine.didz_A_per_m(k, a[k]));
    barrier_eV.push_back(engine.barrier_eV(k, a[k], engine.block_matched_current_A()[k]));
    u_V.push_back(u[k]);
    error.push_back(e[k]);
    mode.push_back(static_cast<std::uint8_t>(loops.mode(k)));
    status.push_back(static_cast<std::uint8_t>(loops.status(k)));
  }
  // The recorder is the bank's truth reader during a run: it takes (and restarts) the bank's
  // block means, so gap and height are averaged over the same samples as the measurements.
  auto* sim = want_truth_ ? dynamic_cast<tips::SimulatedTipBank*>(&const_cast<ArrayEngine&>(engine).bank())
                          : nullptr;
  if (sim) {
    has_truth_ = true;
    sim->take_block_means(gap_tmp_, h_tmp_);
    for (Eigen::Index k = 0; k < n_; ++k) {
      gap_nm.push_back(gap_tmp_[k]);
      height_nm.push_back(h_tmp_[k]);
    }
  }
}

}  // namespace stmarray::engine
