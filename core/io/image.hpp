// image.hpp — the one raster type shared by io and stitch.
//
// Image(r, c): row r is scan line r (y grows with r), column c is pixel c along the fast axis x.
// Row-major float32, so a row is contiguous exactly as a GSF file stores it.
#pragma once

#include <Eigen/Core>

namespace stmarray::io {

using Image = Eigen::Array<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

}  // namespace stmarray::io
