// registration_image.hpp — the copy of a tile that pairwise registration correlates.
//
//   z_reg(c, r) = G_σ ∗ [ z(c, r) − (a + b·c + d·r) ]
// with (a, b, d) the least-squares plane of the tile (in double precision) and G_σ a Gaussian of
// σ = blur_px (none for 0). Why the plane: a scanned tile carries the controller's absolute z
// (hundreds of nm) plus sample tilt and creep, while the signal is tens of pm. NCC by FFT
// (cv::matchTemplate) works in float, where the cross term of a 450 nm offset swamps a 0.03 nm
// corrugation (measured on the demo's tiles: every NCC map came out 0), and the gain/offset
// columns of the Lucas–Kanade Jacobian become collinear. Why the blur: interpolating white noise
// changes its variance with the sub-pixel shift, which biases Lucas–Kanade towards half-pixel
// positions by ~0.1–0.2 px at STM noise levels; a Gaussian of ~1 px removes that bias and keeps
// the lattice (features of ≥ 1.5 px). Only registration sees this copy; levelling and blending
// use the tile as it is.
// Pixels without data (NaN, tile.hpp) stay NaN: the plane is fitted to the others and the blur
// is normalised over them, G_σ ∗ (m·z) / G_σ ∗ m with m = 1 where z is finite, so the pixels
// next to a lost scan line keep their values. Correlation sees NaN as the plane (0), Lucas–
// Kanade leaves out every residual that touches one (registration.hpp).
#pragma once

#include "core/stitch/tile.hpp"

namespace stmarray::stitch {

// Throws std::invalid_argument for blur_px < 0 or an image smaller than 2x2.
Image registration_image(const Image& z, double blur_px);

}  // namespace stmarray::stitch
