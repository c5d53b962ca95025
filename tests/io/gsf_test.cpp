// Tests for core/io/gsf: byte layout against the Gwyddion rules and exact round trips.
#include "core/io/gsf.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdint>
#include <cstring>
#include <filesystem>
#include <random>
#include <set>

#include "core/io/atomic_file.hpp"

namespace stmarray::io {
namespace {

std::string temp_path(const std::string& leaf) {
  const auto dir =
      std::filesystem::temp_directory_path() / ("stmarray_io_test_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  return (dir / leaf).string();
}

Image random_image(int rows, int cols, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> n(0.f, 1e-10f);
  Image im(rows, cols);
  for (Eigen::Index k = 0; k < im.size(); ++k) im.data()[k] = n(rng);
  return im;
}

TEST(Gsf, HeaderPaddingAndLittleEndianLayout) {
  Image im(2, 3);
  im << 1.f, -2.f, 0.5f, 3.25f, 1e-9f, -0.f;
  GsfMeta m;
  m.x_real_m = 3e-9;
  m.y_real_m = 2e-9;
  m.title = "topography";
  const std::string b = encode_gsf(im, m);
  ASSERT_EQ(b.rfind("Gwyddion Simple Field 1.0\n", 0), 0u);
  const std::size_t nul = b.find('\0');
  ASSERT_NE(nul, std::string::npos);
  const std::size_t start = b.size() - 4 * 6;
  EXPECT_EQ(start % 4, 0u);    // data aligned to 4
  EXPECT_GE(start - nul, 1u);  // at least one NUL
  EXPECT_LE(start - nul, 4u);  // at most four
  for (std::size_t k = nul; k < start; ++k) EXPECT_EQ(b[k], '\0');
  const std::string header = b.substr(0, nul);
  EXPECT_NE(header.find("\nXRes = 3\n"), std::string::npos);
  EXPECT_NE(header.find("\nYRes = 2\n"), std::string::npos);
  EXPECT_NE(header.find("\nXReal = 3e-09\n"), std::string::npos) << header;
  EXPECT_NE(header.find("\nXYUnits = m\n"), std::string::npos);
  EXPECT_NE(header.find("\nZUnits = m\n"), std::string::npos);
  EXPECT_NE(header.find("\nTitle = topography\n"), std::string::npos);
  // first value 1.0f = 0x3f800000 little-endian: 00 00 80 3f; fourth (row 1, col 0) = 3.25f
  const auto* d = reinterpret_cast<const unsigned char*>(b.data() + start);
  EXPECT_EQ(d[0], 0x00);
  EXPECT_EQ(d[1], 0x00);
  EXPECT_EQ(d[2], 0x80);
  EXPECT_EQ(d[3], 0x3f);
  float v3;
  std::memcpy(&v3, d + 12, 4);
  EXPECT_EQ(v3, 3.25f);
}

TEST(Gsf, PaddingIsOneToFourNulsForEveryHeaderLength) {
  Image im = Image::Zero(1, 1);
  std::set<std::size_t> pads;
  for (int len = 0; len < 8; ++len) {
    GsfMeta m;
    m.title = std::string(static_cast<std::size_t>(len + 1), 'a');
    const std::string b = encode_gsf(im, m);
    const std::size_t start = b.size() - 4;
    const std::size_t pad = start - b.find('\0');
    EXPECT_EQ(start % 4, 0u);
    pads.insert(pad);
    EXPECT_EQ(decode_gsf(b).meta.title, m.title);
  }
  EXPECT_EQ(pads, (std::set<std::size_t>{1, 2, 3, 4}));  // all four cases exercised
}

TEST(Gsf, FileRoundTripIsBitIdentical) {
  const Image im = random_image(37, 53, 11);
  GsfMeta m;
  m.x_real_m = 53 * 0.0789e-9;
  m.y_real_m = 37 * 0.0791e-9;
  m.x_offset_m = -1.234567890123e-8;
  m.y_offset_m = 4.5e-9;
  m.title = "tile 3 di/dz — Å";  // UTF-8 is allowed in the header
  m.z_units = "A/m";
  m.extra = {{"Tip", "7"}, {"Seed", "18446744073709551615"}};
  const std::string path = temp_path("roundtrip.gsf");
  write_gsf(path, im, m);
  const GsfField f = read_gsf(path);
  ASSERT_EQ(f.data.rows(), 37);
  ASSERT_EQ(f.data.cols(), 53);
  EXPECT_EQ(std::memcmp(f.data.data(), im.data(), sizeof(float) * im.size()), 0);
  EXPECT_EQ(f.meta.x_real_m, m.x_real_m);  // exact, 17 significant digits
  EXPECT_EQ(f.meta.y_real_m, m.y_real_m);
  EXPECT_EQ(f.meta.x_offset_m, m.x_offset_m);
  EXPECT_EQ(f.meta.y_offset_m, m.y_offset_m);
  EXPECT_EQ(f.meta.title, m.title);
  EXPECT_EQ(f.meta.xy_units, "m");
  EXPECT_EQ(f.meta.z_units, "A/m");
  EXPECT_EQ(f.meta.extra, m.extra);
  // re-encoding what was read gives the same bytes
  EXPECT_EQ(encode_gsf(f.data, f.meta), read_file(path));
  // no temporary left behind
  int files = 0;
  for (auto& e : std::filesystem::directory_iterator(std::filesystem::path(path).parent_path()))
    if (e.path().filename().string().rfind("roundtrip.gsf", 0) == 0) ++files;
  EXPECT_EQ(files, 1);
}

TEST(Gsf, NonFiniteValuesSurviveBitExact) {
  Image im(1, 3);
  im << std::numeric_limits<float>::quiet_NaN(), std::numeric_limits<float>::infinity(),
      std::numeric_limits<float>::denorm_min();
  const GsfField f = decode_gsf(encode_gsf(im, GsfMeta{}));
  EXPECT_EQ(std::memcmp(f.data.data(), im.data(), 12), 0);
}

TEST(Gsf, ReaderAcceptsForeignWhitespaceAndDefaults) {
  // A hand-made file as another program might write it: odd spacing, no optional keys.
  std::string b = "Gwyddion Simple Field 1.0\n  XRes=2 \nYRes =1\nCustom =  hello world  \n";
  b.append(4 - b.size() % 4, '\0');
  const float v[2] = {1.5f, -3.f};
  b.append(reinterpret_cast<const char*>(v), 8);
  const GsfField f = decode_gsf(b);
  EXPECT_EQ(f.data.cols(), 2);
  EXPECT_EQ(f.data(0, 1), -3.f);
  EXPECT_EQ(f.meta.x_real_m, 1.0);  // guide's default
  EXPECT_EQ(f.meta.x_offset_m, 0.0);
  ASSERT_EQ(f.meta.extra.size(), 1u);
  EXPECT_EQ(f.meta.extra[0].second, "hello world");
}

TEST(Gsf, BadFilesGiveClearErrors) {
  const std::string good = encode_gsf(Image::Zero(2, 2), GsfMeta{});
  auto message = [](const std::string& bytes) {
    try {
      decode_gsf(bytes, "x.gsf");
    } catch (const std::runtime_error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(message("Gwyddion Simple Field 2.0\n").find("magic"), std::string::npos);
  EXPECT_NE(message(good.substr(0, good.size() - 1)).find("data bytes"), std::string::npos);
  EXPECT_NE(message(good + "xxxx").find("data bytes"), std::string::npos);
  std::string no_nul = good.substr(0, good.find('\0'));
  EXPECT_NE(message(no_nul).find("NUL"), std::string::npos);
  std::string bad_res = good;
  bad_res.replace(bad_res.find("XRes = 2"), 8, "XRes = 0");
  EXPECT_NE(message(bad_res).find("XRes"), std::string::npos);
  std::string no_res = "Gwyddion Simple Field 1.0\nYRes = 1\n";
  no_res.append(4 - no_res.size() % 4, '\0');
  no_res.append(4, '\0');
  EXPECT_NE(message(no_res).find("missing"), std::string::npos);
  EXPECT_THROW(read_gsf(temp_path("does_not_exist.gsf")), std::runtime_error);
}

TEST(Gsf, InvalidMetadataIsRejectedBeforeWriting) {
  const Image im = Image::Zero(2, 2);
  GsfMeta m;
  m.x_real_m = 0;
  EXPECT_THROW(encode_gsf(im, m), std::invalid_argument);
  m = GsfMeta{};
  m.title = "two\nlines";
  EXPECT_THROW(encode_gsf(im, m), std::invalid_argument);
  m = GsfMeta{};
  m.extra = {{"9bad", "x"}};
  EXPECT_THROW(encode_gsf(im, m), std::invalid_argument);
  m.extra = {{"XRes", "3"}};
  EXPECT_THROW(encode_gsf(im, m), std::invalid_argument);
  EXPECT_THROW(encode_gsf(Image(0, 3), GsfMeta{}), std::invalid_argument);
}

TEST(Gsf, ValuesThatWouldNotReadBackAreRefused) {
  // The reader strips the blanks around '=' (as Gwyddion does): "  v  " would read back "v".
  const Image im = Image::Zero(1, 1);
  GsfMeta m;
  for (const char* v : {"  v  ", " v", "v ", "v\t", "\tv"}) {
    m.extra = {{"K", v}};
    EXPECT_THROW(encode_gsf(im, m), std::invalid_argument) << "'" << v << "'";
  }
  m.extra = {};
  m.title = "title ";
  EXPECT_THROW(encode_gsf(im, m), std::invalid_argument);
  m.title = "inner  spaces stay";
  m.extra = {{"K", "a = b"}, {"Empty", ""}};
  const GsfField f = decode_gsf(encode_gsf(im, m));
  EXPECT_EQ(f.meta.title, "inner  spaces stay");
  EXPECT_EQ(f.meta.extra, m.extra);
}

}  // namespace
}  // namespace stmarray::io
