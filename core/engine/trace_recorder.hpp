#pragma once
// Records the engine's block means as time series, one row per recorded block, one column per
// tip: the quantities a user plots after a run (DESIGN.md "Python": the record of .run()).
//
//   time_s[b]            end of block b
//   topography_nm        −u · (DC z sensitivity)            u_V  controller output
//   current_A            notch-filtered channel current (signed; the channel sum if shared)
//   didz_raw_A           raw lock-in amplitude (ADC volts / preamp DC gain)
//   didz_A_per_m         calibrated di/dz (preamp response at f and tip modulation removed)
//   barrier_eV           from the first harmonic and DC current (NaN on shared channels)
//   error                loop error (difference of natural logs)
//   mode, status         loop::ZMode, loop::TipStatus at the end of the block
//   gap_nm, height_nm    simulation truth, when the bank is a SimulatedTipBank
//
// Storage is row-major [block][tip] in contiguous vectors reserved up front.

#include <cstdint>
#include <vector>

#include "core/engine/array_engine.hpp"

namespace stmarray::engine {

class TraceRecorder final : public Observer {
 public:
  explicit TraceRecorder(Eigen::Index n_tips, std::int64_t expected_blocks = 0, bool truth = true);
  void on_run_start(ArrayEngine& engine) override;
  void on_block(const ArrayEngine& engine, std::int64_t sample) override;
  void clear();

  Eigen::Index n_tips() const noexcept { return n_; }
  std::int64_t n_blocks() const noexcept { return static_cast<std::int64_t>(time_s.size()); }
  bool has_truth() const noexcept { return has_truth_; }

  std::vector<double> time_s;
  std::vector<double> topography_nm, current_A, didz_raw_A, didz_A_per_m, barrier_eV, u_V, error;
  std::vector<std::uint8_t> mode, status;
  std::vector<double> gap_nm, height_nm;

 private:
  Eigen::Index n_;
  bool want_truth_;
  bool has_truth_ = false;
  Eigen::ArrayXd gap_tmp_, h_tmp_;
};

}  // namespace stmarray::engine
