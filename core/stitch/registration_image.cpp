#include "core/stitch/registration_image.hpp"

#include <Eigen/Dense>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

namespace stmarray::stitch {

Image registration_image(const Image& z, double blur_px) {
  if (!(blur_px >= 0))
    throw std::invalid_argument("registration_image: blur_px must be >= 0 (0 = no blur)");
  const Eigen::Index rows = z.rows(), cols = z.cols();
  if (rows < 2 || cols < 2)
    throw std::invalid_argument("registration_image: the image must be at least 2x2 pixels");
  // Plane about the centre, so the normal equations are diagonal up to rounding.
  const double xc = 0.5 * (cols - 1), yc = 0.5 * (rows - 1);
  Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  for (Eigen::Index r = 0; r < rows; ++r)
    for (Eigen::Index c = 0; c < cols; ++c) {
      const Eigen::Vector3d f(1.0, c - xc, r - yc);
      A += f * f.transpose();
      b += static_cast<double>(z(r, c)) * f;
    }
  const Eigen::Vector3d p = A.ldlt().solve(b);
  Image out(rows, cols);
  for (Eigen::Index r = 0; r < rows; ++r)
    for (Eigen::Index c = 0; c < cols; ++c)
      out(r, c) = static_cast<float>(z(r, c) - (p(0) + p(1) * (c - xc) + p(2) * (r - yc)));
  if (blur_px > 0) {
    cv::Mat m(static_cast<int>(rows), static_cast<int>(cols), CV_32F, out.data());
    cv::GaussianBlur(m, m, cv::Size(0, 0), blur_px, blur_px, cv::BORDER_REFLECT);
  }
  return out;
}

}  // namespace stmarray::stitch
