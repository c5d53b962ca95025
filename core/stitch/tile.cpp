#include "core/stitch/tile.hpp"

#include <cmath>
#include <set>
#include <stdexcept>
#include <string>

namespace stmarray::stitch {

Eigen::Vector2d TileTransform::to_mosaic(const Eigen::Vector2d& u_px, double pixel_nm) const {
  const double a = scale * std::cos(rotation_rad), b = scale * std::sin(rotation_rad);
  return translation_nm +
         pixel_nm * Eigen::Vector2d(a * u_px.x() - b * u_px.y(), b * u_px.x() + a * u_px.y());
}

Eigen::Vector2d TileTransform::to_tile(const Eigen::Vector2d& p_nm, double pixel_nm) const {
  const double a = scale * std::cos(rotation_rad), b = scale * std::sin(rotation_rad);
  const Eigen::Vector2d q = (p_nm - translation_nm) / pixel_nm;
  const double det = a * a + b * b;
  return Eigen::Vector2d(a * q.x() + b * q.y(), -b * q.x() + a * q.y()) / det;
}

void validate_tile(const Tile& t, const std::string& who) {
  if (t.height_nm.rows() < 2 || t.height_nm.cols() < 2)
    throw std::invalid_argument(who + ": height image is " + std::to_string(t.height_nm.rows()) +
                                "x" + std::to_string(t.height_nm.cols()) +
                                "; need at least 2x2 pixels");
  if (!(std::isfinite(t.pixel_nm) && t.pixel_nm > 0))
    throw std::invalid_argument(who + ": pixel_nm = " + std::to_string(t.pixel_nm) +
                                "; must be positive and finite");
  if (!t.nominal_origin_nm.allFinite())
    throw std::invalid_argument(who + ": nominal_origin_nm is not finite");
  if (t.height_nm.isInf().any())
    throw std::invalid_argument(who +
                                ": height_nm contains inf; NaN marks a pixel without data, inf is "
                                "no height");
  if (!t.height_nm.isFinite().any())
    throw std::invalid_argument(who + ": height_nm has no finite pixel (all NaN); leave it out");
  for (const auto& [name, ch] : t.channels)
    if (ch.rows() != t.height_nm.rows() || ch.cols() != t.height_nm.cols())
      throw std::invalid_argument(who + ": channel '" + name + "' is " + std::to_string(ch.rows()) +
                                  "x" + std::to_string(ch.cols()) + ", height is " +
                                  std::to_string(t.height_nm.rows()) + "x" +
                                  std::to_string(t.height_nm.cols()) + "; they must match");
}

void validate_tiles(const std::vector<Tile>& tiles) {
  std::set<int> ids;
  for (std::size_t k = 0; k < tiles.size(); ++k) {
    const Tile& t = tiles[k];
    const std::string who = "tile " + std::to_string(k) + " (id " + std::to_string(t.id) + ")";
    validate_tile(t, who);
    if (!ids.insert(t.id).second)
      throw std::invalid_argument(who + ": id " + std::to_string(t.id) +
                                  " is used twice; tile ids must be unique");
  }
}

}  // namespace stmarray::stitch
