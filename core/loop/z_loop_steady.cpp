// ZLoopBank's steady constant-di/dz path (see z_loop_bank.hpp, step_steady_didz).
#include "core/loop/z_loop_bank.hpp"

namespace stmarray::loop {

bool ZLoopBank::step_steady_didz(const Eigen::ArrayXd& ln_didz_A, const MaskArray& channel_saturated,
                                 const MaskArray& bank_fault, Eigen::ArrayXd& u_V,
                                 MaskArray& modulation_on, Eigen::ArrayXd& coarse_request_nm,
                                 Eigen::Index begin, Eigen::Index end) noexcept {
  // The general step restricted to what a tip in constant di/dz does when nothing happens to it
  // (no fault, no crash or blinding trip this sample): the same arithmetic in branch-free loops.
  // Any other tip in the range, or any trip, sends the whole range to the general step with
  // nothing written here.
  const Eigen::Index m = end - begin;
  if (m <= 0) return false;
  const auto didz = static_cast<std::uint8_t>(ZMode::constant_didz);
  const std::uint8_t* mode = mode_.data();
  const std::uint8_t* fault = bank_fault.data();
  const std::uint8_t* sat = channel_saturated.data();
  const double* ln = ln_didz_A.data();
  const double* sp = ln_dz_sp_.data();
  const double* margin = crash_margin_.data();
  const int* samples = crash_samples_.data();
  int* cc = crash_count_.data();
  int* sc = sat_count_.data();
  int other = 0;
  for (Eigen::Index k = begin; k < end; ++k) other |= (mode[k] != didz) | (fault[k] != 0);
  if (other) return false;
  int trips = 0;
  for (Eigen::Index k = begin; k < end; ++k) {
    const int c = ln[k] - sp[k] > margin[k] ? cc[k] + 1 : 0;
    const int s = sat[k];  // widened first: bytes beside ints and doubles keep GCC 12 scalar
    const int b = s ? sc[k] + 1 : 0;
    trips |= (c >= samples[k]) | (b >= kBlindSaturationSamples);
  }
  if (trips) return false;
  double* err = error_.data();
  for (Eigen::Index k = begin; k < end; ++k) {
    cc[k] = ln[k] - sp[k] > margin[k] ? cc[k] + 1 : 0;
    sc[k] = sat[k] ? sc[k] + 1 : 0;
    err[k] = sp[k] - ln[k];
  }
  coarse_request_nm.segment(begin, m).setZero();
  active_.segment(begin, m).setOnes();
  pi_.step_all(error_, u_, begin, end);
  const std::uint8_t* pi_sat = pi_.saturated_flags().data();
  std::uint8_t* status = status_.data();
  const auto saturated = static_cast<std::uint8_t>(TipStatus::saturated);
  const auto tracking = static_cast<std::uint8_t>(TipStatus::tracking);
  for (Eigen::Index k = begin; k < end; ++k) status[k] = pi_sat[k] ? saturated : tracking;
  modulation_.segment(begin, m).setOnes();
  u_V.segment(begin, m) = u_.segment(begin, m);
  modulation_on.segment(begin, m).setOnes();
  return true;
}

}  // namespace stmarray::loop
