// Tests for core/stitch/tile: the placement model (1) and input validation.
#include "core/stitch/tile.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

namespace stmarray::stitch {
namespace {

TEST(Tile, ToMosaicAndBackAreInverse) {
  TileTransform t;
  t.scale = 1.003;
  t.rotation_rad = 0.0035;
  t.translation_nm = Eigen::Vector2d(12.5, -3.25);
  const double px = 0.06;
  const Eigen::Vector2d u(200.25, 17.5);
  const Eigen::Vector2d p = t.to_mosaic(u, px);
  // p = T + s·R(θ)·u·px by hand
  const Eigen::Vector2d expect =
      t.translation_nm +
      px * t.scale *
          Eigen::Vector2d(std::cos(t.rotation_rad) * u.x() - std::sin(t.rotation_rad) * u.y(),
                          std::sin(t.rotation_rad) * u.x() + std::cos(t.rotation_rad) * u.y());
  EXPECT_NEAR((p - expect).norm(), 0.0, 1e-12);
  EXPECT_NEAR((t.to_tile(p, px) - u).norm(), 0.0, 1e-10);
}

TEST(Tile, ValidationNamesTheProblem) {
  Tile a;
  a.height_nm = Image::Zero(8, 8);
  a.pixel_nm = 0.1;
  std::vector<Tile> v{a};
  EXPECT_NO_THROW(validate_tiles(v));
  v[0].pixel_nm = -1;
  EXPECT_THROW(validate_tiles(v), std::invalid_argument);
  v[0].pixel_nm = 0.1;
  v[0].channels["didz"] = Image::Zero(8, 7);
  try {
    validate_tiles(v);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("didz"), std::string::npos);
  }
  v[0].channels.clear();
  v[0].height_nm = Image::Zero(1, 8);
  EXPECT_THROW(validate_tiles(v), std::invalid_argument);
}

TEST(Tile, NanMarksMissingDataInfAndNoDataAtAllAreRefused) {
  Tile a;
  a.height_nm = Image::Zero(8, 8);
  a.pixel_nm = 0.1;
  std::vector<Tile> v{a, a, a};
  for (int k = 0; k < 3; ++k) v[k].id = 10 + k;
  v[2].height_nm.row(5).setConstant(std::nanf(""));  // a line where the tip was not tracking
  EXPECT_NO_THROW(validate_tiles(v));
  auto message = [&] {
    try {
      validate_tiles(v);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  v[2].height_nm(1, 1) = std::numeric_limits<float>::infinity();
  EXPECT_EQ(message().rfind("tile 2 (id 12): height_nm contains inf", 0), 0u) << message();
  v[2].height_nm.setConstant(std::nanf(""));
  EXPECT_NE(message().find("no finite pixel"), std::string::npos) << message();
  EXPECT_THROW(validate_tile(v[2], "Tile"), std::invalid_argument);
}

}  // namespace
}  // namespace stmarray::stitch
