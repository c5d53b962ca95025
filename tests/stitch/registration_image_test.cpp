// Tests for core/stitch/registration_image: the copy registration correlates has the tile's
// least-squares plane removed (a scanned tile sits ~450 nm up in controller z, with a tilt),
// keeps the corrugation to float precision, and is then blurred by blur_px.
#include "core/stitch/registration_image.hpp"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <cstdio>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

#include "core/stitch/synthetic_lattice.hpp"

namespace stmarray::stitch {
namespace {

// The least-squares plane a + b·c + d·r of z, in double precision.
Eigen::Vector3d plane_of(const Eigen::ArrayXXd& z) {
  Eigen::MatrixXd A(z.size(), 3);
  Eigen::VectorXd y(z.size());
  Eigen::Index i = 0;
  for (Eigen::Index r = 0; r < z.rows(); ++r)
    for (Eigen::Index c = 0; c < z.cols(); ++c, ++i) {
      A.row(i) << 1.0, static_cast<double>(c), static_cast<double>(r);
      y(i) = z(r, c);
    }
  return A.colPivHouseholderQr().solve(y);
}

Image lattice_tile() {
  SyntheticLatticeParams p;
  p.tips_x = p.tips_y = p.tiles_per_tip_x = p.tiles_per_tip_y = 1;
  return make_synthetic_tiles(p).tiles[0].height_nm;
}

TEST(RegistrationImage, RemovesControllerZAndTiltKeepingTheCorrugation) {
  const Image lattice = lattice_tile();
  const Eigen::ArrayXXd l = lattice.cast<double>();
  Image raw(lattice.rows(), lattice.cols());
  for (Eigen::Index r = 0; r < raw.rows(); ++r)
    for (Eigen::Index c = 0; c < raw.cols(); ++c)
      raw(r, c) = static_cast<float>(450.0 + 0.02 * c - 0.01 * r + l(r, c));
  // What is left must be the corrugation minus its own plane, to the float resolution of
  // 450 nm (3e-5 nm), far below the ~0.03 nm corrugation.
  const Eigen::Vector3d q = plane_of(l);
  Eigen::ArrayXXd expected(l.rows(), l.cols());
  for (Eigen::Index r = 0; r < l.rows(); ++r)
    for (Eigen::Index c = 0; c < l.cols(); ++c)
      expected(r, c) = l(r, c) - (q(0) + q(1) * c + q(2) * r);
  const Image out = registration_image(raw, 0.0);
  const double err = (out.cast<double>() - expected).abs().maxCoeff();
  const double range = expected.maxCoeff() - expected.minCoeff();
  std::printf("[registration image] corrugation range %.4f nm, max error %.2e nm\n", range, err);
  EXPECT_GT(range, 0.01);
  EXPECT_LT(err, 1e-4);
  EXPECT_LT(plane_of(out.cast<double>()).cwiseAbs().maxCoeff(), 1e-6);
}

TEST(RegistrationImage, BlursThePlaneRemovedCopy) {
  const Image lattice = lattice_tile();
  Image expected = registration_image(lattice, 0.0);
  cv::Mat m(static_cast<int>(expected.rows()), static_cast<int>(expected.cols()), CV_32F,
            expected.data());
  cv::GaussianBlur(m, m, cv::Size(0, 0), 1.0, 1.0, cv::BORDER_REFLECT);
  const Image out = registration_image(lattice, 1.0);
  EXPECT_LT((out - expected).abs().maxCoeff(), 1e-6f);
  EXPECT_GT((out - registration_image(lattice, 0.0)).abs().maxCoeff(), 1e-3f);
}

TEST(RegistrationImage, PixelsWithoutDataStayNaNAndDoNotBendTheRest) {
  // A lost scan line (NaN) at 450 nm would take the plane and the whole blur with it. The
  // plane is fitted to the other pixels, the blur normalised over them: a constant image minus
  // its plane is 0 everywhere but the line, including the lines beside it.
  Image raw = Image::Constant(40, 50, 450.f);
  raw.row(17).setConstant(std::nanf(""));
  const Image out = registration_image(raw, 1.0);
  for (Eigen::Index r = 0; r < out.rows(); ++r)
    for (Eigen::Index c = 0; c < out.cols(); ++c)
      if (r == 17)
        EXPECT_TRUE(std::isnan(out(r, c)));
      else
        ASSERT_NEAR(out(r, c), 0.f, 1e-4f) << r << ", " << c;
  EXPECT_THROW(registration_image(Image::Constant(8, 8, std::nanf("")), 0.0),
               std::invalid_argument);
}

TEST(RegistrationImage, RejectsBadArguments) {
  EXPECT_THROW(registration_image(Image::Zero(8, 8), -1.0), std::invalid_argument);
  EXPECT_THROW(registration_image(Image::Zero(1, 8), 0.0), std::invalid_argument);
}

}  // namespace
}  // namespace stmarray::stitch
