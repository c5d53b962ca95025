// Tests for core/stitch/sidecar and export_gsf: everything written reads back exactly.
#include "core/stitch/sidecar.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>

#include "core/io/atomic_file.hpp"
#include "core/io/gsf.hpp"
#include "core/stitch/export_gsf.hpp"
#include "core/stitch/synthetic_lattice.hpp"

namespace stmarray::stitch {
namespace {

class StitchFiles : public ::testing::Test {
 protected:
  void SetUp() override {
    SyntheticLatticeParams p;
    p.tips_x = 2;
    p.tips_y = 1;
    p.tiles_per_tip_x = 1;
    p.tiles_per_tip_y = 2;
    p.tile_cols = p.tile_rows = 160;
    p.overlap_fraction = 0.2;
    p.didz_channel = true;
    p.seed = 42;
    syn_ = make_synthetic_tiles(p);
    result_ = stitch(syn_.tiles);
    dir_ = std::filesystem::temp_directory_path() /
           ("stmarray_stitch_files_" + std::to_string(::getpid()));
    std::filesystem::create_directories(dir_);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  SyntheticTiles syn_;
  StitchResult result_;
  std::filesystem::path dir_;
};

TEST_F(StitchFiles, SidecarRoundTripsTransformsResidualsFlagsAndSeeds) {
  io::Json scan = io::Json::object();
  scan["tile_nm"] = 7.68;
  scan["speed_nm_per_s"] = 100;
  const std::string path = (dir_ / "mosaic.json").string();
  write_stitch_sidecar(path, result_, scan, {{"surface", 42}, {"noise", 18446744073709551615ull}});
  const io::Json doc = io::Json::parse(io::read_file(path));
  EXPECT_EQ(doc.at("format").as_string(), "stmarray.stitch/1");
  EXPECT_EQ(doc.at("scan_params").at("tile_nm").as_double(), 7.68);
  EXPECT_EQ(doc.at("seeds").at("noise").as_uint64(), 18446744073709551615ull);
  ASSERT_EQ(doc.at("tiles").size(), result_.transforms.size());
  for (std::size_t k = 0; k < result_.transforms.size(); ++k) {
    const io::Json& t = doc.at("tiles").at(k);
    EXPECT_EQ(t.at("scale").as_double(), result_.transforms[k].scale);  // bit-exact
    EXPECT_EQ(t.at("translation_nm").at(1).as_double(), result_.transforms[k].translation_nm.y());
    EXPECT_EQ(t.at("z_offset_nm").as_double(), result_.transforms[k].z_offset_nm);
  }
  ASSERT_EQ(doc.at("pairs").size(), result_.pairs.size());
  int ok = 0;
  for (std::size_t q = 0; q < result_.pairs.size(); ++q) {
    const io::Json& p = doc.at("pairs").at(q);
    EXPECT_EQ(p.at("flag").as_string(), to_string(result_.pairs[q].flag));
    EXPECT_EQ(p.at("residual_px").as_double(), result_.pairs[q].residual_px);
    ok += p.at("flag").as_string() == "ok";
  }
  EXPECT_EQ(ok, result_.summary.ok);
  EXPECT_EQ(doc.at("summary").at("ok").as_int64(), result_.summary.ok);
  EXPECT_GE(ok, 3) << "flags: " << to_string(result_.pairs[0].flag);
}

TEST_F(StitchFiles, GsfForEveryChannelOfEveryTileAndTheMosaic) {
  const auto paths = write_stitch_gsf(dir_.string(), "run", syn_.tiles, result_, {{"didz", "A/m"}});
  // mosaic: height, weight, didz; each of 4 tiles: height, didz
  EXPECT_EQ(paths.size(), 3u + 4u * 2u);
  const io::GsfField mh = io::read_gsf((dir_ / "run_mosaic_height.gsf").string());
  EXPECT_EQ(mh.data.cols(), result_.mosaic_height_nm.cols());
  EXPECT_EQ(mh.meta.z_units, "m");
  EXPECT_EQ(mh.meta.xy_units, "m");
  EXPECT_DOUBLE_EQ(mh.meta.x_real_m, result_.mosaic_height_nm.cols() * result_.pixel_nm * 1e-9);
  EXPECT_DOUBLE_EQ(mh.meta.x_offset_m, (result_.origin_nm.x() - 0.5 * result_.pixel_nm) * 1e-9);
  EXPECT_TRUE((mh.data == result_.mosaic_height_nm * 1e-9f).all());  // exactly what was written
  EXPECT_LT(((mh.data * 1e9f) - result_.mosaic_height_nm).abs().maxCoeff(),
            1e-6f * result_.mosaic_height_nm.abs().maxCoeff() + 1e-12f);
  const io::GsfField td = io::read_gsf((dir_ / "run_tile3_didz.gsf").string());
  EXPECT_EQ(td.meta.z_units, "A/m");
  EXPECT_TRUE((td.data == syn_.tiles[3].channels.at("didz")).all());
  bool has_scale = false;
  for (const auto& [k, v] : td.meta.extra) has_scale = has_scale || (k == "Scale" && !v.empty());
  EXPECT_TRUE(has_scale);
  const io::GsfField th = io::read_gsf((dir_ / "run_tile0_height.gsf").string());
  EXPECT_DOUBLE_EQ(th.meta.x_real_m, 160 * syn_.tiles[0].pixel_nm * 1e-9);
}

}  // namespace
}  // namespace stmarray::stitch
