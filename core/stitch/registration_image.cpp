#include "core/stitch/registration_image.hpp"

#include <Eigen/Dense>
#include <cmath>
#include <limits>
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
  if (!z.isFinite().any())
    throw std::invalid_argument("registration_image: the image has no finite pixel");
  // Plane about the centre, so the normal equations are diagonal up to rounding.
  const double xc = 0.5 * (cols - 1), yc = 0.5 * (rows - 1);
  Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  for (Eigen::Index r = 0; r < rows; ++r)
    for (Eigen::Index c = 0; c < cols; ++c) {
      if (!std::isfinite(z(r, c))) continue;
      const Eigen::Vector3d f(1.0, c - xc, r - yc);
      A += f * f.transpose();
      b += static_cast<double>(z(r, c)) * f;
    }
  Eigen::Vector3d p = A.ldlt().solve(b);
  if (!p.allFinite()) p = Eigen::Vector3d(b(0) / A(0, 0), 0, 0);  // too few pixels for a plane
  Image out(rows, cols);
  for (Eigen::Index r = 0; r < rows; ++r)
    for (Eigen::Index c = 0; c < cols; ++c)
      out(r, c) = static_cast<float>(z(r, c) - (p(0) + p(1) * (c - xc) + p(2) * (r - yc)));
  if (blur_px > 0) {
    const cv::Size size(static_cast<int>(cols), static_cast<int>(rows));
    cv::Mat m(size, CV_32F, out.data());
    const bool holes = !out.isFinite().all();
    cv::Mat valid;
    if (holes) {
      valid = cv::Mat(size, CV_32F);
      for (int r = 0; r < size.height; ++r)
        for (int c = 0; c < size.width; ++c) {
          const bool ok = std::isfinite(m.at<float>(r, c));
          valid.at<float>(r, c) = ok ? 1.f : 0.f;
          if (!ok) m.at<float>(r, c) = 0.f;
        }
      cv::GaussianBlur(valid, valid, cv::Size(0, 0), blur_px, blur_px, cv::BORDER_REFLECT);
    }
    cv::GaussianBlur(m, m, cv::Size(0, 0), blur_px, blur_px, cv::BORDER_REFLECT);
    if (holes)
      for (Eigen::Index r = 0; r < rows; ++r)
        for (Eigen::Index c = 0; c < cols; ++c)
          out(r, c) = std::isfinite(z(r, c))
                          ? out(r, c) / valid.at<float>(static_cast<int>(r), static_cast<int>(c))
                          : std::numeric_limits<float>::quiet_NaN();
  }
  return out;
}

}  // namespace stmarray::stitch
