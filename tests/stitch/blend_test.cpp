// Tests for core/stitch/blend: feather weights, levelling applied, coverage, channels.
#include "core/stitch/blend.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

namespace stmarray::stitch {
namespace {

Tile flat(float value, const Eigen::Vector2d& origin, int id) {
  Tile t;
  t.height_nm = Image::Constant(40, 50, value);
  t.channels["current"] = Image::Constant(40, 50, 10 * value);
  t.pixel_nm = 0.1;
  t.nominal_origin_nm = origin;
  t.id = id;
  return t;
}

TEST(Blend, FeatherWeightsAndCoverage) {
  std::vector<Tile> tiles{flat(1.f, {0, 0}, 0), flat(3.f, {3.0, 0.0}, 1)};  // 20 px overlap
  std::vector<TileTransform> tr(2);
  tr[0].translation_nm = {0, 0};
  tr[1].translation_nm = {3.0, 0.0};
  tr[1].z_offset_nm = 2.0;  // levelled tile 1 reads 3 − 2 = 1
  BlendOptions o;
  o.feather_px = 8;
  o.threads = 2;
  const Mosaic m = blend_mosaic(tiles, tr, o);
  EXPECT_EQ(m.height_nm.cols(), 80);  // 0 … 7.9 nm at 0.1 nm
  EXPECT_EQ(m.height_nm.rows(), 40);
  EXPECT_DOUBLE_EQ(m.origin_nm.x(), 0.0);
  // levelled heights agree, so the mosaic is 1 everywhere it is covered
  EXPECT_LT((m.height_nm - 1.f).abs().maxCoeff(), 1e-5f);
  EXPECT_TRUE((m.weight > 0).all());
  // channel (unlevelled 10 vs 30) blends with the feather: tile 0 dominates left of the seam
  const Image& ch = m.channels.at("current");
  EXPECT_NEAR(ch(20, 10), 10.f, 1e-4);
  EXPECT_NEAR(ch(20, 70), 30.f, 1e-4);
  EXPECT_GT(ch(20, 45), 10.f);
  EXPECT_LT(ch(20, 45), 30.f);
  EXPECT_GT(ch(20, 48), ch(20, 42));  // monotonic across the overlap
  // weights fall towards the edges: corner pixel weight = (0.5/8)²
  EXPECT_NEAR(m.weight(0, 0), (0.5 / 8) * (0.5 / 8), 1e-6);
}

TEST(Blend, UncoveredPixelsHaveZeroWeight) {
  std::vector<Tile> tiles{flat(1.f, {0, 0}, 0), flat(1.f, {10.0, 10.0}, 1)};
  std::vector<TileTransform> tr(2);
  tr[1].translation_nm = {10.0, 10.0};
  const Mosaic m = blend_mosaic(tiles, tr, BlendOptions{});
  EXPECT_EQ(m.weight(m.weight.rows() - 1, 0), 0.f);
  EXPECT_EQ(m.height_nm(m.weight.rows() - 1, 0), 0.f);
  EXPECT_GT(m.weight(0, 0), 0.f);
  EXPECT_THROW(blend_mosaic(tiles, {tr[0]}, BlendOptions{}), std::invalid_argument);
}

TEST(Blend, PixelsWithoutDataHaveNoWeightAndOtherTilesFillThem) {
  // Tile 0 lost scan line 20 (NaN) and its didz channel one pixel more; tile 1 covers
  // columns 30 … 79. Alone a lost line has weight 0; the lines beside it keep full weight
  // (the mosaic grid is the tiles' grid); where tile 1 overlaps, the line is tile 1's.
  std::vector<Tile> tiles{flat(1.f, {0, 0}, 0), flat(3.f, {3.0, 0.0}, 1)};
  tiles[0].height_nm.row(20).setConstant(std::nanf(""));
  tiles[0].channels["current"].row(20).setConstant(std::nanf(""));
  tiles[0].channels["current"](10, 5) = std::nanf("");
  std::vector<TileTransform> tr(2);
  tr[1].translation_nm = {3.0, 0.0};
  tr[1].z_offset_nm = 2.0;
  BlendOptions o;
  o.feather_px = 8;
  const Mosaic alone = blend_mosaic({tiles[0]}, {tr[0]}, o);
  for (int c = 0; c < 50; ++c) {
    EXPECT_EQ(alone.weight(20, c), 0.f);
    EXPECT_EQ(alone.height_nm(20, c), 0.f);
    EXPECT_GT(alone.weight(19, c), 0.f);
    EXPECT_GT(alone.weight(21, c), 0.f);
  }
  EXPECT_FLOAT_EQ(alone.weight(19, 25), alone.weight(18, 25));  // not eroded beyond the line
  EXPECT_TRUE(alone.height_nm.isFinite().all());
  EXPECT_LT((alone.height_nm - 1.f).abs().maxCoeff(), 1.0 + 1e-6);  // 1 or 0 (uncovered)
  EXPECT_TRUE(std::isnan(alone.channels.at("current")(10, 5)));     // covered, no didz there
  EXPECT_FLOAT_EQ(alone.channels.at("current")(10, 6), 10.f);

  const Mosaic m = blend_mosaic(tiles, tr, o);
  EXPECT_EQ(m.weight(20, 10), 0.f);  // tile 0 only
  for (int c = 30; c < 50; ++c) {    // the overlap: tile 1's
    EXPECT_GT(m.weight(20, c), 0.f);
    EXPECT_NEAR(m.height_nm(20, c), 1.f, 1e-5);
    EXPECT_NEAR(m.channels.at("current")(20, c), 30.f, 1e-4);
  }
  EXPECT_TRUE(m.height_nm.isFinite().all());
}

TEST(Blend, OneTileGivesItsOwnGridWhateverTheRounding) {
  // (hi − lo)/pixel for a tile of n pixels is n − 1 only up to rounding: 30·0.1/0.1 comes out
  // as 29.999…, and flooring it dropped the tile's last row (31x45 at origin (2, 3) gave a
  // 30x45 mosaic); the last column's u = cols − 1 + 1e-15 failed the strict inside test.
  std::mt19937_64 rng(2024);
  std::uniform_real_distribution<double> origin(-50.0, 50.0);
  std::uniform_int_distribution<int> side(2, 70);
  const double pixels[] = {0.06, 0.0625, 0.1, 0.125, 0.3, 0.0537};
  int checked = 0;
  for (int k = 0; k < 600; ++k) {
    const int rows = side(rng), cols = side(rng);
    Tile t;
    t.height_nm = Image::Constant(rows, cols, 1.f);
    t.pixel_nm = pixels[k % 6];
    // origins on a 1 pm grid, as typed or read from a file, and arbitrary doubles
    t.nominal_origin_nm = Eigen::Vector2d(origin(rng), origin(rng));
    if (k % 2 == 0) t.nominal_origin_nm = (t.nominal_origin_nm * 1000).array().round() / 1000;
    std::vector<TileTransform> tr(1);
    tr[0].translation_nm = t.nominal_origin_nm;
    const Mosaic m = blend_mosaic({t}, tr, BlendOptions{});
    ASSERT_EQ(m.height_nm.rows(), rows)
        << "pixel " << t.pixel_nm << " origin " << t.nominal_origin_nm.transpose();
    ASSERT_EQ(m.height_nm.cols(), cols)
        << "pixel " << t.pixel_nm << " origin " << t.nominal_origin_nm.transpose();
    ASSERT_TRUE((m.weight > 0).all())
        << "pixel " << t.pixel_nm << " origin " << t.nominal_origin_nm.transpose();
    ASSERT_LT((m.height_nm - 1.f).abs().maxCoeff(), 1e-6f);
    ++checked;
  }
  EXPECT_EQ(checked, 600);
}

}  // namespace
}  // namespace stmarray::stitch
