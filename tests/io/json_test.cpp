// Tests for core/io/json: escaping, UTF-8, exact number round trips, strict parsing.
#include "core/io/json.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <limits>
#include <random>

namespace stmarray::io {
namespace {

TEST(Json, DoublesRoundTripBitExact) {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(-1, 1);
  for (int k = 0; k < 2000; ++k) {
    const double v = u(rng) * std::pow(10.0, static_cast<int>(rng() % 60) - 30);
    const Json back = Json::parse(Json(v).dump());
    ASSERT_EQ(back.as_double(), v) << Json(v).dump();
  }
  for (double v : {0.1, 1.0 / 3.0, 5e-324, 1.7976931348623157e308, -0.0})
    EXPECT_EQ(Json::parse(Json(v).dump()).as_double(), v);
  EXPECT_EQ(Json(std::nan("")).dump(), "null");  // JSON has no NaN
}

TEST(Json, SixtyFourBitIntegersAreExact) {
  const std::uint64_t seed = 18446744073709551615ull;
  EXPECT_EQ(Json(seed).dump(), "18446744073709551615");
  EXPECT_EQ(Json::parse("18446744073709551615").as_uint64(), seed);
  EXPECT_EQ(Json::parse("-9223372036854775808").as_int64(),
            std::numeric_limits<std::int64_t>::min());
  EXPECT_EQ(Json::parse("9007199254740993").as_int64(), 9007199254740993LL);  // not a double
  EXPECT_THROW(Json::parse("-1").as_uint64(), std::invalid_argument);
}

TEST(Json, StringEscapingAndUtf8) {
  const std::string s =
      "quote\" back\\ nl\n tab\t bell\x07 \xC3\x85ngstr\xC3\xB6m \xF0\x9F\x98\x80";
  const std::string d = Json(s).dump();
  EXPECT_EQ(
      d, "\"quote\\\" back\\\\ nl\\n tab\\t bell\\u0007 \xC3\x85ngstr\xC3\xB6m \xF0\x9F\x98\x80\"");
  EXPECT_EQ(Json::parse(d).as_string(), s);
  // \u escapes incl. a surrogate pair decode to UTF-8
  EXPECT_EQ(Json::parse("\"\\u00c5\\ud83d\\ude00\\/\"").as_string(), "\xC3\x85\xF0\x9F\x98\x80/");
  EXPECT_THROW(Json(std::string("bad \xC3")).dump(), std::invalid_argument);
  EXPECT_THROW(Json(std::string("overlong \xC0\xAF")).dump(), std::invalid_argument);
  EXPECT_THROW(Json::parse("\"\\ud83d\""), std::invalid_argument);
}

TEST(Json, NestedDocumentRoundTripKeepsOrder) {
  Json doc = Json::object();
  doc["zeta"] = 1;
  doc["alpha"] = Json::array();
  doc["alpha"].push_back(1.5);
  doc["alpha"].push_back(nullptr);
  doc["alpha"].push_back(true);
  doc["nested"]["pixel_nm"] = 0.078125;
  doc["nested"]["name"] = "tile";
  for (int indent : {-1, 2}) {
    const Json back = Json::parse(doc.dump(indent));
    EXPECT_EQ(back, doc);
    EXPECT_EQ(back.as_object().front().first, "zeta");  // insertion order kept
  }
  EXPECT_EQ(doc.dump(),
            "{\"zeta\":1,\"alpha\":[1.5,null,true],\"nested\":{\"pixel_nm\":0.078125,\"name\":"
            "\"tile\"}}");
  EXPECT_EQ(doc.at("nested").at("pixel_nm").as_double(), 0.078125);
  EXPECT_THROW(doc.at("missing"), std::out_of_range);
  EXPECT_THROW(doc.at("zeta").as_string(), std::invalid_argument);
}

TEST(Json, StrictParserRejectsInvalidText) {
  for (const char* bad : {"", "{", "[1,]", "{\"a\":1,}", "01", "1.", ".5", "tru", "\"a", "[1] x",
                          "{'a':1}", "\"tab\there\"", "+1", "1e", "nan"}) {
    EXPECT_THROW(Json::parse(bad), std::invalid_argument) << bad;
  }
  EXPECT_THROW(Json::parse(std::string(600, '[') + std::string(600, ']')), std::invalid_argument);
  EXPECT_EQ(Json::parse(" [ 1 , -2.5e3 , \"x\" ] ").at(1).as_double(), -2500.0);
}

}  // namespace
}  // namespace stmarray::io
