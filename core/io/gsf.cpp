#include "core/io/gsf.hpp"

#include <bit>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <stdexcept>

#include "core/io/atomic_file.hpp"

namespace stmarray::io {

namespace {

constexpr std::string_view kMagic = "Gwyddion Simple Field 1.0\n";
constexpr const char* kStandardKeys[] = {"XRes",    "YRes",  "XReal",   "YReal", "XOffset",
                                         "YOffset", "Title", "XYUnits", "ZUnits"};

bool is_identifier(const std::string& k) {
  if (k.empty()) return false;
  auto alpha = [](char c) { return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || c == '_'; };
  if (!alpha(k[0])) return false;
  for (char c : k)
    if (!alpha(c) && !(c >= '0' && c <= '9')) return false;
  return true;
}

bool is_blank(char c) { return c == ' ' || c == '\t'; }

void check_value(const std::string& key, const std::string& v) {
  if (v.find('\n') != std::string::npos || v.find('\0') != std::string::npos ||
      v.find('\r') != std::string::npos) {
    throw std::invalid_argument("GSF: value of '" + key +
                                "' contains a line break or NUL; header values must be one line");
  }
  // Readers (this one and Gwyddion's) strip the blanks around "=", so they would not come back.
  if (!v.empty() && (is_blank(v.front()) || is_blank(v.back()))) {
    throw std::invalid_argument("GSF: value of '" + key + "' ('" + v +
                                "') starts or ends with a space or tab, which GSF readers "
                                "strip (it would read back without them); strip it first");
  }
}

std::string format_double(double v) {
  char buf[40];
  const auto r = std::to_chars(buf, buf + sizeof(buf), v);
  return std::string(buf, r.ptr);
}

std::string trim(std::string_view s) {
  std::size_t b = 0, e = s.size();
  while (b < e && (s[b] == ' ' || s[b] == '\t' || s[b] == '\r')) ++b;
  while (e > b && (s[e - 1] == ' ' || s[e - 1] == '\t' || s[e - 1] == '\r')) --e;
  return std::string(s.substr(b, e - b));
}

[[noreturn]] void bad_file(const std::string& name, const std::string& what) {
  throw std::runtime_error("GSF '" + name + "': " + what);
}

double parse_double(const std::string& name, const std::string& key, const std::string& v) {
  double d = 0;
  const auto r = std::from_chars(v.data(), v.data() + v.size(), d);
  if (r.ec != std::errc() || r.ptr != v.data() + v.size() || !std::isfinite(d))
    bad_file(name, key + " = '" + v + "' is not a finite number");
  return d;
}

long parse_res(const std::string& name, const std::string& key, const std::string& v) {
  long n = 0;
  const auto r = std::from_chars(v.data(), v.data() + v.size(), n);
  if (r.ec != std::errc() || r.ptr != v.data() + v.size() || n <= 0 || n > (1L << 30))
    bad_file(name, key + " = '" + v + "' is not a positive integer");
  return n;
}

}  // namespace

std::string encode_gsf(const Image& data, const GsfMeta& meta) {
  if (data.rows() <= 0 || data.cols() <= 0)
    throw std::invalid_argument("GSF: image is empty (" + std::to_string(data.rows()) + "x" +
                                std::to_string(data.cols()) + "); need at least 1x1 pixels");
  for (double v : {meta.x_real_m, meta.y_real_m})
    if (!(std::isfinite(v) && v > 0))
      throw std::invalid_argument("GSF: XReal/YReal must be positive and finite, got " +
                                  format_double(v));
  for (double v : {meta.x_offset_m, meta.y_offset_m})
    if (!std::isfinite(v))
      throw std::invalid_argument("GSF: XOffset/YOffset must be finite, got " + format_double(v));
  check_value("Title", meta.title);
  check_value("XYUnits", meta.xy_units);
  check_value("ZUnits", meta.z_units);

  std::string h(kMagic);
  auto line = [&h](const std::string& k, const std::string& v) { h += k + " = " + v + "\n"; };
  line("XRes", std::to_string(data.cols()));
  line("YRes", std::to_string(data.rows()));
  line("XReal", format_double(meta.x_real_m));
  line("YReal", format_double(meta.y_real_m));
  line("XOffset", format_double(meta.x_offset_m));
  line("YOffset", format_double(meta.y_offset_m));
  if (!meta.title.empty()) line("Title", meta.title);
  line("XYUnits", meta.xy_units);
  line("ZUnits", meta.z_units);
  for (const auto& [k, v] : meta.extra) {
    if (!is_identifier(k))
      throw std::invalid_argument("GSF: extra key '" + k +
                                  "' is not an identifier ([A-Za-z_][A-Za-z0-9_]*)");
    for (const char* s : kStandardKeys)
      if (k == s) throw std::invalid_argument("GSF: extra key '" + k + "' repeats a standard key");
    check_value(k, v);
    line(k, v);
  }
  // 1–4 NULs: at least one terminates the header, the rest align the data to 4 bytes.
  const std::size_t pad = 4 - (h.size() % 4);
  h.append(pad, '\0');

  const std::size_t n = static_cast<std::size_t>(data.size());
  const std::size_t start = h.size();
  h.resize(start + 4 * n);
  char* out = h.data() + start;
  const float* src = data.data();  // row-major: file order
  for (std::size_t k = 0; k < n; ++k) {
    std::uint32_t u = std::bit_cast<std::uint32_t>(src[k]);
    if constexpr (std::endian::native == std::endian::big) u = __builtin_bswap32(u);
    std::memcpy(out + 4 * k, &u, 4);  // little-endian on disk
  }
  return h;
}

GsfField decode_gsf(const std::string& bytes, const std::string& name) {
  if (bytes.compare(0, kMagic.size(), kMagic) != 0)
    bad_file(name, "does not start with the magic line 'Gwyddion Simple Field 1.0'");
  const std::size_t nul = bytes.find('\0', kMagic.size());
  if (nul == std::string::npos) bad_file(name, "header is not terminated by a NUL byte");
  const std::size_t data_start = (nul / 4 + 1) * 4;
  if (data_start > bytes.size()) bad_file(name, "file ends inside the NUL padding");
  for (std::size_t k = nul; k < data_start; ++k)
    if (bytes[k] != '\0') bad_file(name, "header padding contains a non-NUL byte");

  GsfField f;
  f.meta = GsfMeta{};
  f.meta.xy_units.clear();
  f.meta.z_units.clear();
  long xres = -1, yres = -1;
  std::string_view header(bytes.data() + kMagic.size(), nul - kMagic.size());
  std::size_t pos = 0;
  while (pos < header.size()) {
    std::size_t eol = header.find('\n', pos);
    if (eol == std::string_view::npos) eol = header.size();
    const std::string_view raw = header.substr(pos, eol - pos);
    pos = eol + 1;
    if (trim(raw).empty()) continue;
    const std::size_t eq = raw.find('=');
    if (eq == std::string_view::npos)
      bad_file(name, "header line '" + std::string(raw) + "' has no '='");
    const std::string key = trim(raw.substr(0, eq));
    const std::string value = trim(raw.substr(eq + 1));
    if (key == "XRes")
      xres = parse_res(name, key, value);
    else if (key == "YRes")
      yres = parse_res(name, key, value);
    else if (key == "XReal")
      f.meta.x_real_m = parse_double(name, key, value);
    else if (key == "YReal")
      f.meta.y_real_m = parse_double(name, key, value);
    else if (key == "XOffset")
      f.meta.x_offset_m = parse_double(name, key, value);
    else if (key == "YOffset")
      f.meta.y_offset_m = parse_double(name, key, value);
    else if (key == "Title")
      f.meta.title = value;
    else if (key == "XYUnits")
      f.meta.xy_units = value;
    else if (key == "ZUnits")
      f.meta.z_units = value;
    else
      f.meta.extra.emplace_back(key, value);
  }
  if (xres < 0 || yres < 0) bad_file(name, "mandatory XRes or YRes is missing");
  if (!(f.meta.x_real_m > 0) || !(f.meta.y_real_m > 0))
    bad_file(name, "XReal and YReal must be positive");
  const std::size_t n = static_cast<std::size_t>(xres) * static_cast<std::size_t>(yres);
  const std::size_t expected = data_start + 4 * n;
  if (bytes.size() != expected)
    bad_file(name, "holds " + std::to_string(bytes.size() - data_start) +
                       " data bytes, XRes*YRes=" + std::to_string(n) + " float32 need " +
                       std::to_string(4 * n));
  f.data.resize(yres, xres);
  const char* in = bytes.data() + data_start;
  float* dst = f.data.data();
  for (std::size_t k = 0; k < n; ++k) {
    std::uint32_t u;
    std::memcpy(&u, in + 4 * k, 4);
    if constexpr (std::endian::native == std::endian::big) u = __builtin_bswap32(u);
    dst[k] = std::bit_cast<float>(u);
  }
  return f;
}

void write_gsf(const std::string& path, const Image& data, const GsfMeta& meta) {
  write_file_atomic(path, encode_gsf(data, meta));
}

GsfField read_gsf(const std::string& path) { return decode_gsf(read_file(path), path); }

}  // namespace stmarray::io
