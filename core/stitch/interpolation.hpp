// interpolation.hpp — sampling an Image between pixel centres.
//
// Cubic convolution (Keys, a = −0.5), separable, taps at i−1 … i+2 for x = i + f, f ∈ [0, 1):
//   w0 = (−f³ + 2f² − f)/2, w1 = (3f³ − 5f² + 2)/2, w2 = (−3f³ + 4f² + f)/2, w3 = (f³ − f²)/2
// It reproduces quadratics exactly, so on band-limited lattice images (≥ 5 px per period) the
// shift bias of registration stays far below 0.01 px; bilinear would bias by several 0.01 px.
// Coordinates are in pixels: (x, y) = (column, row). Hot path: noexcept, no allocation.
// Callers check bounds with inside_cubic()/inside_linear() before sampling.
#pragma once

#include <algorithm>
#include <cmath>

#include "core/io/image.hpp"

namespace stmarray::stitch {

struct CubicWeights {
  float w[4];
  float dw[4];  // d/dx of the weights
};

inline CubicWeights cubic_weights(double f) noexcept {
  const float t = static_cast<float>(f), t2 = t * t, t3 = t2 * t;
  return CubicWeights{{0.5f * (-t3 + 2 * t2 - t), 0.5f * (3 * t3 - 5 * t2 + 2),
                       0.5f * (-3 * t3 + 4 * t2 + t), 0.5f * (t3 - t2)},
                      {0.5f * (-3 * t2 + 4 * t - 1), 0.5f * (9 * t2 - 10 * t),
                       0.5f * (-9 * t2 + 8 * t + 1), 0.5f * (3 * t2 - 2 * t)}};
}

inline bool inside_cubic(const io::Image& im, double x, double y) noexcept {
  return x >= 1.0 && y >= 1.0 && x < im.cols() - 2.0 && y < im.rows() - 2.0;
}
inline bool inside_linear(const io::Image& im, double x, double y) noexcept {
  return x >= 0.0 && y >= 0.0 && x <= im.cols() - 1.0 && y <= im.rows() - 1.0;
}

inline float sample_cubic(const io::Image& im, double x, double y) noexcept {
  const double fx = std::floor(x), fy = std::floor(y);
  const int ix = static_cast<int>(fx), iy = static_cast<int>(fy);
  const CubicWeights wx = cubic_weights(x - fx), wy = cubic_weights(y - fy);
  float acc = 0.f;
  for (int m = 0; m < 4; ++m) {
    const float* row = im.data() + static_cast<Eigen::Index>(iy - 1 + m) * im.cols() + (ix - 1);
    acc += wy.w[m] * (wx.w[0] * row[0] + wx.w[1] * row[1] + wx.w[2] * row[2] + wx.w[3] * row[3]);
  }
  return acc;
}

inline float sample_linear(const io::Image& im, double x, double y) noexcept {
  const int ix = std::min(static_cast<int>(x), static_cast<int>(im.cols()) - 2);
  const int iy = std::min(static_cast<int>(y), static_cast<int>(im.rows()) - 2);
  const float fx = static_cast<float>(x - ix), fy = static_cast<float>(y - iy);
  const float* r0 = im.data() + static_cast<Eigen::Index>(iy) * im.cols() + ix;
  const float* r1 = r0 + im.cols();
  return (1 - fy) * ((1 - fx) * r0[0] + fx * r0[1]) + fy * ((1 - fx) * r1[0] + fx * r1[1]);
}

// Cubic where the 4x4 support fits, bilinear in the outermost pixel ring.
inline float sample(const io::Image& im, double x, double y) noexcept {
  return inside_cubic(im, x, y) ? sample_cubic(im, x, y) : sample_linear(im, x, y);
}

// sample(), for images with pixels without data (NaN): where its support holds one, the
// bilinear mean of the finite neighbours instead, so one lost pixel does not take its whole
// cubic support with it. `share` is the part of the bilinear weight those neighbours carry
// (1 with full data; 0 with none, the result then meaningless): the caller's measure of how
// much the sample can be trusted (blend.hpp).
inline float sample_with_data(const io::Image& im, double x, double y, float& share) noexcept {
  const float v = sample(im, x, y);
  share = 1.f;
  if (std::isfinite(v)) return v;
  const int ix = std::min(static_cast<int>(x), static_cast<int>(im.cols()) - 2);
  const int iy = std::min(static_cast<int>(y), static_cast<int>(im.rows()) - 2);
  const float fx = static_cast<float>(x - ix), fy = static_cast<float>(y - iy);
  const float* r0 = im.data() + static_cast<Eigen::Index>(iy) * im.cols() + ix;
  const float* r1 = r0 + im.cols();
  const float w[4] = {(1 - fy) * (1 - fx), (1 - fy) * fx, fy * (1 - fx), fy * fx};
  const float z[4] = {r0[0], r0[1], r1[0], r1[1]};
  float sum = 0.f;
  share = 0.f;
  for (int k = 0; k < 4; ++k)
    if (std::isfinite(z[k]) && w[k] > 0.f) {
      sum += w[k] * z[k];
      share += w[k];
    }
  return share > 0.f ? sum / share : 0.f;
}

}  // namespace stmarray::stitch
