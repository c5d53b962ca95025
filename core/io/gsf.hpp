// gsf.hpp — Gwyddion Simple Field (.gsf) writer and reader.
//
// File layout (Gwyddion user guide, "Simple Field Files"):
//   "Gwyddion Simple Field 1.0\n"           magic line
//   "Key = Value\n" …                        XRes, YRes (mandatory), XReal, YReal, XOffset,
//                                            YOffset, Title, XYUnits, ZUnits, then extra keys
//   1–4 NUL bytes                            so that the data start is a multiple of 4
//   XRes·YRes float32, little-endian          row by row, first row = first scan line (top)
// Physical sizes: XReal = XRes·pixel size of the whole field (not of one pixel), in XYUnits; the
// guide asks for unprefixed base units, so stmarray writes metres ("m") and heights in metres.
// Doubles in the header are written in the shortest form that reads back bit-identical;
// float32 data are written byte-exact, so write → read returns the identical array.
// Writes are atomic (temporary file + rename): a reader never sees a half-written file.
// Errors: std::invalid_argument for metadata that would make an invalid file (non-positive or
// non-finite sizes, keys that are not identifiers, values containing a newline or NUL, or
// values starting or ending with a space or tab, which readers strip);
// std::runtime_error naming the file and the problem for unreadable or malformed files.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include "core/io/image.hpp"

namespace stmarray::io {

struct GsfMeta {
  double x_real_m = 1.0;    // physical width of the whole field, XRes pixels (XReal)
  double y_real_m = 1.0;    // physical height of the whole field, YRes pixels (YReal)
  double x_offset_m = 0.0;  // position of the field's left edge (XOffset)
  double y_offset_m = 0.0;  // position of the field's top edge (YOffset)
  std::string xy_units = "m";
  std::string z_units = "m";
  std::string title;
  // Further "Key = Value" lines, written in order after the standard keys. Keys must be
  // identifiers ([A-Za-z_][A-Za-z0-9_]*) and must not repeat a standard key.
  std::vector<std::pair<std::string, std::string>> extra;
};

struct GsfField {
  Image data;  // data(r, c) = value at row r, column c, in z_units
  GsfMeta meta;
};

// Serialises to the exact bytes of a GSF file (used by write_gsf; exposed for tests).
std::string encode_gsf(const Image& data, const GsfMeta& meta);
GsfField decode_gsf(const std::string& bytes, const std::string& name_for_errors = "<memory>");

void write_gsf(const std::string& path, const Image& data, const GsfMeta& meta);
GsfField read_gsf(const std::string& path);

}  // namespace stmarray::io
