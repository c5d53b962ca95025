// TileAssembler: lines land in their rows once; duplicates, stale and unexpected lines are
// counted and dropped; reopening hands tiles to a re-run.

#include "core/dds/tile_assembler.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace stmarray::dds {
namespace {

ScanLayout layout() {
  ScanLayout l;
  l.job_id = "scan";
  l.tip_ids = {3, 5};
  l.n_tiles = 2;
  l.pixels = 4;
  l.lines = 3;
  l.pixel_nm = 0.5;
  return l;
}

ScanLineMsg line(const std::string& job, int tip, int tile, int row, ScanDirection d, float v) {
  ScanLineMsg m;
  m.job_id = job;
  m.tip_id = tip;
  m.tile = static_cast<std::uint32_t>(tile);
  m.line = static_cast<std::uint32_t>(row);
  m.direction = d;
  m.pixels = 4;
  m.x_start_nm = 10.0 + tile;
  m.y_start_nm = 20.0 + 0.5 * row;
  m.start_time_s = 0.1 * row;
  m.topography_nm = {v, v + 1, v + 2, v + 3};
  m.current_A = {1e-9f, 1e-9f, 1e-9f, 1e-9f};
  return m;
}

void fill(TileAssembler& a, const std::string& job, int tip, int tile) {
  for (int r = 0; r < 3; ++r)
    for (auto d : {ScanDirection::forward, ScanDirection::backward})
      ASSERT_EQ(a.add(line(job, tip, tile, r, d, static_cast<float>(10 * r))), LineVerdict::added);
}

TEST(TileAssembler, EveryLineOnceInItsRow) {
  TileAssembler a(layout());
  EXPECT_EQ(a.counts().lines_expected, 2u * 3u * 2u * 2u);
  EXPECT_EQ(a.missing().size(), 4u);
  fill(a, "scan", 5, 1);
  const AssembledTile* t = a.find(5, 1);
  ASSERT_NE(t, nullptr);
  EXPECT_TRUE(t->complete(3));
  EXPECT_FLOAT_EQ(t->forward.topography_nm(2, 3), 23.f);
  EXPECT_TRUE(std::isnan(t->forward.didz_raw_A(0, 0)));  // channel not sent
  EXPECT_EQ(t->nominal_origin_nm, Eigen::Vector2d(11.0, 20.0));
  EXPECT_EQ(a.add(line("scan", 5, 1, 1, ScanDirection::backward, 0.f)), LineVerdict::duplicate);
  EXPECT_FLOAT_EQ(t->backward.topography_nm(1, 0), 10.f);  // first copy kept
  EXPECT_EQ(a.add(line("scan", 4, 0, 0, ScanDirection::forward, 0.f)), LineVerdict::unexpected);
  EXPECT_EQ(a.add(line("scan", 3, 2, 0, ScanDirection::forward, 0.f)), LineVerdict::unexpected);
  EXPECT_EQ(a.add(line("other", 3, 0, 0, ScanDirection::forward, 0.f)), LineVerdict::stale);
  const AssemblyCounts c = a.counts();
  EXPECT_EQ(c.added, 6u);
  EXPECT_EQ(c.duplicates, 1u);
  EXPECT_EQ(c.unexpected, 2u);
  EXPECT_EQ(c.stale, 1u);
  EXPECT_EQ(c.complete_tiles, 1);
  EXPECT_EQ(a.missing(), (std::vector<TileKey>{{3, 0}, {3, 1}, {5, 0}}));
  const auto tiles = a.stitch_tiles();
  ASSERT_EQ(tiles.size(), 1u);
  EXPECT_EQ(tiles[0].id, 5 * 2 + 1);
  EXPECT_EQ(tiles[0].tip, 5);
  EXPECT_DOUBLE_EQ(tiles[0].pixel_nm, 0.5);
}

TEST(TileAssembler, ReopenedTilesAreFilledByTheRerunOnly) {
  TileAssembler a(layout());
  fill(a, "scan", 3, 0);
  ASSERT_EQ(a.add(line("scan", 3, 1, 0, ScanDirection::forward, 0.f)), LineVerdict::added);
  a.reopen({{3, 1}, {3, 0}}, "rerun");
  EXPECT_EQ(a.counts().complete_tiles, 0);
  EXPECT_EQ(a.add(line("scan", 3, 1, 1, ScanDirection::forward, 0.f)), LineVerdict::stale);
  fill(a, "rerun", 3, 1);
  EXPECT_TRUE(a.find(3, 1)->complete(3));
  EXPECT_EQ(a.find(3, 1)->owner_job, "rerun");
  EXPECT_EQ(a.find(5, 0)->owner_job, "scan");
  EXPECT_EQ(a.counts().complete_tiles, 1);
}

TEST(TileAssembler, InvalidLayoutsAreRefused) {
  ScanLayout l = layout();
  l.pixels = 0;
  EXPECT_THROW(TileAssembler{l}, std::invalid_argument);
  l = layout();
  l.tip_ids = {1, 1};
  EXPECT_THROW(TileAssembler{l}, std::invalid_argument);
}

}  // namespace
}  // namespace stmarray::dds
