// ScanJobSpec: tile layout inside a tip's field and validation with clear messages.

#include "core/scan/scan_job.hpp"

#include <gtest/gtest.h>

#include <string>

namespace stmarray::scan {
namespace {

TEST(ScanJob, TilesAreCentredOnTheTipWithTheRequestedOverlap) {
  ScanJobSpec s;
  s.tile_nm = 20.0;
  s.pixels = 100;
  s.lines = 50;  // tile height 10 nm
  s.overlap = 0.25;
  s.tiles_x = 3;
  s.tiles_y = 2;
  EXPECT_DOUBLE_EQ(s.pixel_nm(), 0.2);
  EXPECT_DOUBLE_EQ(s.tile_height_nm(), 10.0);
  EXPECT_DOUBLE_EQ(s.step_x_nm(), 15.0);
  EXPECT_DOUBLE_EQ(s.step_y_nm(), 7.5);
  EXPECT_DOUBLE_EQ(s.span_nm().x(), 50.0);
  EXPECT_DOUBLE_EQ(s.span_nm().y(), 17.5);
  EXPECT_DOUBLE_EQ(s.tile_origin_nm(0).x(), -25.0);
  EXPECT_DOUBLE_EQ(s.tile_origin_nm(0).y(), -8.75);
  EXPECT_DOUBLE_EQ(s.tile_origin_nm(5).x(), 5.0);  // ix 2, iy 1
  EXPECT_DOUBLE_EQ(s.tile_origin_nm(5).y(), -1.25);
  // The last tile ends where the span ends, symmetric about the tip.
  EXPECT_DOUBLE_EQ(s.tile_origin_nm(5).x() + s.tile_nm, 25.0);
  EXPECT_DOUBLE_EQ(s.tile_origin_nm(5).y() + s.tile_height_nm(), 8.75);
  // Neighbouring tips at the seamless pitch continue the grid with the same overlap.
  EXPECT_DOUBLE_EQ(s.seamless_pitch_nm(), 45.0);
  EXPECT_DOUBLE_EQ(s.seamless_pitch_nm() + s.tile_origin_nm(0).x() - s.tile_origin_nm(2).x(),
                   s.step_x_nm());
  s.lines = 0;
  EXPECT_EQ(s.lines_per_tile(), 100);
}

std::string message(const ScanJobSpec& s, double field = 1e9, double fs = 1e5) {
  try {
    s.validate(field, fs);
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

TEST(ScanJob, ValidationSaysWhatIsWrong) {
  ScanJobSpec ok;
  EXPECT_EQ(message(ok), "");
  ScanJobSpec s = ok;
  s.pixels = 1;
  EXPECT_NE(message(s).find("pixels must be in [2, 16384]"), std::string::npos) << message(s);
  s = ok;
  s.overlap = 1.0;
  EXPECT_NE(message(s).find("overlap"), std::string::npos);
  s = ok;
  s.speed_nm_per_s = -3;
  EXPECT_NE(message(s).find("speed_nm_per_s"), std::string::npos);
  s = ok;
  s.tiles_x = 0;
  EXPECT_NE(message(s).find("tiles_x"), std::string::npos);
  s = ok;
  s.tips = {1, 1};
  EXPECT_NE(message(s).find("listed twice"), std::string::npos);
  s = ok;
  s.tiles_x = 4;  // 24 + 3 * 21.6 = 88.8 nm
  EXPECT_NE(message(s, 80.0).find("field of 80"), std::string::npos) << message(s, 80.0);
  EXPECT_EQ(message(s, 90.0), "");
  s = ok;
  s.speed_nm_per_s = 1e5;  // 0.094 nm in 0.94 us: shorter than one 10 us sample
  EXPECT_NE(message(s).find("scan slower"), std::string::npos) << message(s);
  s = ok;
  s.job_id = "";
  EXPECT_NE(message(s).find("job_id"), std::string::npos);
}

}  // namespace
}  // namespace stmarray::scan
