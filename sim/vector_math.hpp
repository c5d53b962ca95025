#pragma once
// exp and log that vectorise and are deterministic: plain arithmetic and bit manipulation with
// no table lookups and no branches in the common path, so GCC/Clang auto-vectorise loops over
// them, and a lane's result never depends on whether it ran in a SIMD packet or a scalar tail
// (every lane does the same operations in the same order; builds use -ffp-contract=off). So
// results do not depend on a tip's position in a batch, on thread count or on tip grouping,
// which std::exp (a library call, not vectorised) guaranteed at 5-10x the cost.
//
// Accuracy (tests/sim/vector_math_test.cpp): within 2 ulp of the correctly rounded result over
// the ranges below.
//   vexp(x): x in [-708, 709]; below -708 returns 0 (no subnormals), above 709 returns +inf.
//            NaN gives NaN.
//   vlog(x): x positive and normal (>= 2.2250738585072014e-308); callers floor their
//            arguments. x <= 0, subnormal, inf or NaN give meaningless finite values.
//
// Method. exp: x = n ln2 + r with n = round(x / ln2) (Cody-Waite, ln2 split in two), |r| <=
// 0.35, exp(r) by its Taylor series to r^13 (truncation < 1e-17 relative), times 2^n built in
// the exponent bits. log: x = m 2^e with m in [sqrt(1/2), sqrt(2)), log m = 2 atanh(f),
// f = (m - 1) / (m + 1), |f| <= 0.172, odd series to f^21; k ln2 with ln2 split in two.

#include <bit>
#include <cstdint>

// On a GCC build for AVX-512, kernels whose cost is vexp/vlog/sqrt arithmetic (a long serial
// polynomial per lane) ask for whole 512-bit registers: GCC otherwise prefers 256-bit vectors on
// these targets, which halves the lanes per instruction. Same operations per lane, same bits.
#if defined(__GNUC__) && !defined(__clang__) && defined(__AVX512F__)
#define STMARRAY_WIDE_SIMD __attribute__((target("prefer-vector-width=512")))
#else
#define STMARRAY_WIDE_SIMD
#endif

namespace stmarray::sim {

inline double vexp(double x) noexcept {
  constexpr double kLog2e = 1.4426950408889634;
  constexpr double kLn2Hi = 6.93147180369123816490e-01;  // ln 2 with its low 32 bits zero
  constexpr double kLn2Lo = 1.90821492927058770002e-10;
  constexpr double kShift = 6755399441055744.0;  // 1.5 * 2^52: adding it rounds to an integer
  constexpr double kLo = -708.0, kHi = 709.0;
  const double xc = x < kLo ? kLo : (x > kHi ? kHi : x);
  const double t = xc * kLog2e + kShift;
  const double n = t - kShift;  // round(xc / ln2), exactly an integer in [-1022, 1023]
  const double r = (xc - n * kLn2Hi) - n * kLn2Lo;
  // exp(r) = sum r^k / k!, k = 0..13, Horner.
  double p = 1.0 / 6227020800.0;  // 1/13!
  p = p * r + 1.0 / 479001600.0;
  p = p * r + 1.0 / 39916800.0;
  p = p * r + 1.0 / 3628800.0;
  p = p * r + 1.0 / 362880.0;
  p = p * r + 1.0 / 40320.0;
  p = p * r + 1.0 / 5040.0;
  p = p * r + 1.0 / 720.0;
  p = p * r + 1.0 / 120.0;
  p = p * r + 1.0 / 24.0;
  p = p * r + 1.0 / 6.0;
  p = p * r + 0.5;
  p = p * r + 1.0;
  p = p * r + 1.0;
  // 2^n: the integer n sits in the low mantissa bits of t.
  const std::int64_t ni = std::bit_cast<std::int64_t>(t) - std::bit_cast<std::int64_t>(kShift);
  const double scale = std::bit_cast<double>(static_cast<std::uint64_t>(ni + 1023) << 52);
  double y = p * scale;
  y = x < kLo ? 0.0 : y;
  y = x > kHi ? std::bit_cast<double>(0x7FF0000000000000ULL) : y;
  return x != x ? x : y;
}

inline double vlog(double x) noexcept {
  constexpr double kLn2Hi = 6.93147180369123816490e-01;
  constexpr double kLn2Lo = 1.90821492927058770002e-10;
  constexpr std::uint64_t kSqrtHalfBits = 0x3FE6A09E667F3BCDULL;  // sqrt(1/2)
  constexpr std::uint64_t kExponentField = 0xFFF0000000000000ULL;
  // Measured from sqrt(1/2), the exponent field of x's bits is k with x = m 2^k and m in
  // [sqrt(1/2), sqrt(2)); removing k from x's exponent leaves m.
  const std::uint64_t bits = std::bit_cast<std::uint64_t>(x);
  const std::uint64_t rel = bits - kSqrtHalfBits;
  const double k = static_cast<double>(static_cast<std::int64_t>(rel) >> 52);
  const double m = std::bit_cast<double>(bits - (rel & kExponentField));
  const double f = (m - 1.0) / (m + 1.0);
  const double f2 = f * f;
  // log m = 2 (f + f^3/3 + ... + f^21/21), Horner in f^2.
  double s = 1.0 / 21.0;
  s = s * f2 + 1.0 / 19.0;
  s = s * f2 + 1.0 / 17.0;
  s = s * f2 + 1.0 / 15.0;
  s = s * f2 + 1.0 / 13.0;
  s = s * f2 + 1.0 / 11.0;
  s = s * f2 + 1.0 / 9.0;
  s = s * f2 + 1.0 / 7.0;
  s = s * f2 + 1.0 / 5.0;
  s = s * f2 + 1.0 / 3.0;
  const double log_m = 2.0 * f + 2.0 * f * (f2 * s);
  return k * kLn2Hi + (log_m + k * kLn2Lo);
}

}  // namespace stmarray::sim
