#include "core/io/json.hpp"

#include <charconv>
#include <cmath>
#include <cstring>
#include <limits>
#include <stdexcept>

namespace stmarray::io {

const char* json_type_name(Json::Type t) noexcept {
  switch (t) {
    case Json::Type::kNull:
      return "null";
    case Json::Type::kBool:
      return "bool";
    case Json::Type::kInt:
      return "integer";
    case Json::Type::kUint:
      return "unsigned integer";
    case Json::Type::kDouble:
      return "double";
    case Json::Type::kString:
      return "string";
    case Json::Type::kArray:
      return "array";
    case Json::Type::kObject:
      return "object";
  }
  return "?";
}

namespace {

[[noreturn]] void wrong_type(const char* wanted, Json::Type actual) {
  throw std::invalid_argument(std::string("Json: expected ") + wanted + ", value is " +
                              json_type_name(actual));
}

// Returns the length of the valid UTF-8 sequence starting at s[i], or 0 if it is invalid
// (overlong forms, surrogates and code points above U+10FFFF are invalid).
std::size_t utf8_sequence_length(std::string_view s, std::size_t i) {
  const auto b0 = static_cast<unsigned char>(s[i]);
  if (b0 < 0x80) return 1;
  std::size_t n = 0;
  std::uint32_t cp = 0;
  if ((b0 & 0xE0) == 0xC0) {
    n = 2;
    cp = b0 & 0x1F;
  } else if ((b0 & 0xF0) == 0xE0) {
    n = 3;
    cp = b0 & 0x0F;
  } else if ((b0 & 0xF8) == 0xF0) {
    n = 4;
    cp = b0 & 0x07;
  } else {
    return 0;
  }
  if (i + n > s.size()) return 0;
  for (std::size_t k = 1; k < n; ++k) {
    const auto b = static_cast<unsigned char>(s[i + k]);
    if ((b & 0xC0) != 0x80) return 0;
    cp = (cp << 6) | (b & 0x3F);
  }
  static constexpr std::uint32_t kMin[5] = {0, 0, 0x80, 0x800, 0x10000};
  if (cp < kMin[n] || cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF)) return 0;
  return n;
}

void append_utf8(std::string& out, std::uint32_t cp) {
  if (cp < 0x80) {
    out.push_back(static_cast<char>(cp));
  } else if (cp < 0x800) {
    out.push_back(static_cast<char>(0xC0 | (cp >> 6)));
    out.push_back(static_cast<char>(0x80 | (cp & 0x3F)));
  } else if (cp < 0x10000) {
    out.push_back(static_cast<char>(0xE0 | (cp >> 12)));
    out.push_back(static_cast<char>(0x80 | ((cp >> 6) & 0x3F)));
    out.push_back(static_cast<char>(0x80 | (cp & 0x3F)));
  } else {
    out.push_back(static_cast<char>(0xF0 | (cp >> 18)));
    out.push_back(static_cast<char>(0x80 | ((cp >> 12) & 0x3F)));
    out.push_back(static_cast<char>(0x80 | ((cp >> 6) & 0x3F)));
    out.push_back(static_cast<char>(0x80 | (cp & 0x3F)));
  }
}

void dump_string(std::string& out, std::string_view s) {
  out.push_back('"');
  std::size_t i = 0;
  while (i < s.size()) {
    const char c = s[i];
    const auto uc = static_cast<unsigned char>(c);
    if (uc >= 0x80) {
      const std::size_t n = utf8_sequence_length(s, i);
      if (n == 0) {
        throw std::invalid_argument("Json: string is not valid UTF-8 at byte " + std::to_string(i) +
                                    "; only UTF-8 text can be written");
      }
      out.append(s.substr(i, n));
      i += n;
      continue;
    }
    switch (c) {
      case '"':
        out += "\\\"";
        break;
      case '\\':
        out += "\\\\";
        break;
      case '\b':
        out += "\\b";
        break;
      case '\f':
        out += "\\f";
        break;
      case '\n':
        out += "\\n";
        break;
      case '\r':
        out += "\\r";
        break;
      case '\t':
        out += "\\t";
        break;
      default:
        if (uc < 0x20) {
          static constexpr char kHex[] = "0123456789abcdef";
          out += "\\u00";
          out.push_back(kHex[uc >> 4]);
          out.push_back(kHex[uc & 0xF]);
        } else {
          out.push_back(c);
        }
    }
    ++i;
  }
  out.push_back('"');
}

template <typename T>
void dump_number(std::string& out, T v) {
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof(buf), v);
  out.append(buf, r.ptr);
}

void newline(std::string& out, int indent, int level) {
  if (indent < 0) return;
  out.push_back('\n');
  out.append(static_cast<std::size_t>(indent * level), ' ');
}

class Parser {
 public:
  explicit Parser(std::string_view t) : t_(t) {}

  Json parse_document() {
    skip_ws();
    Json v = parse_value(0);
    skip_ws();
    if (p_ != t_.size()) fail("unexpected trailing characters");
    return v;
  }

 private:
  [[noreturn]] void fail(const std::string& what) const {
    throw std::invalid_argument("Json::parse: " + what + " at byte " + std::to_string(p_));
  }
  void skip_ws() {
    while (p_ < t_.size() && (t_[p_] == ' ' || t_[p_] == '\t' || t_[p_] == '\n' || t_[p_] == '\r'))
      ++p_;
  }
  bool consume_literal(std::string_view lit) {
    if (t_.substr(p_, lit.size()) == lit) {
      p_ += lit.size();
      return true;
    }
    return false;
  }
  Json parse_value(int depth) {
    if (depth > 512) fail("nesting deeper than 512 levels");
    if (p_ >= t_.size()) fail("unexpected end of input, expected a value");
    const char c = t_[p_];
    if (c == '{') return parse_object(depth);
    if (c == '[') return parse_array(depth);
    if (c == '"') return Json(parse_string());
    if (c == 't') {
      if (consume_literal("true")) return Json(true);
      fail("invalid literal");
    }
    if (c == 'f') {
      if (consume_literal("false")) return Json(false);
      fail("invalid literal");
    }
    if (c == 'n') {
      if (consume_literal("null")) return Json(nullptr);
      fail("invalid literal");
    }
    if (c == '-' || (c >= '0' && c <= '9')) return parse_number();
    fail(std::string("unexpected character '") + c + "'");
  }
  Json parse_object(int depth) {
    ++p_;  // '{'
    Json::Object obj;
    skip_ws();
    if (p_ < t_.size() && t_[p_] == '}') {
      ++p_;
      return Json(std::move(obj));
    }
    while (true) {
      skip_ws();
      if (p_ >= t_.size() || t_[p_] != '"') fail("expected a string key");
      std::string key = parse_string();
      skip_ws();
      if (p_ >= t_.size() || t_[p_] != ':') fail("expected ':'");
      ++p_;
      skip_ws();
      Json value = parse_value(depth + 1);
      obj.emplace_back(std::move(key), std::move(value));
      skip_ws();
      if (p_ < t_.size() && t_[p_] == ',') {
        ++p_;
        continue;
      }
      if (p_ < t_.size() && t_[p_] == '}') {
        ++p_;
        return Json(std::move(obj));
      }
      fail("expected ',' or '}'");
    }
  }
  Json parse_array(int depth) {
    ++p_;  // '['
    Json::Array arr;
    skip_ws();
    if (p_ < t_.size() && t_[p_] == ']') {
      ++p_;
      return Json(std::move(arr));
    }
    while (true) {
      skip_ws();
      arr.push_back(parse_value(depth + 1));
      skip_ws();
      if (p_ < t_.size() && t_[p_] == ',') {
        ++p_;
        continue;
      }
      if (p_ < t_.size() && t_[p_] == ']') {
        ++p_;
        return Json(std::move(arr));
      }
      fail("expected ',' or ']'");
    }
  }
  std::uint32_t parse_hex4() {
    if (p_ + 4 > t_.size()) fail("truncated \\u escape");
    std::uint32_t v = 0;
    for (int k = 0; k < 4; ++k) {
      const char h = t_[p_++];
      v <<= 4;
      if (h >= '0' && h <= '9')
        v |= static_cast<std::uint32_t>(h - '0');
      else if (h >= 'a' && h <= 'f')
        v |= static_cast<std::uint32_t>(h - 'a' + 10);
      else if (h >= 'A' && h <= 'F')
        v |= static_cast<std::uint32_t>(h - 'A' + 10);
      else
        fail("invalid hex digit in \\u escape");
    }
    return v;
  }
  std::string parse_string() {
    ++p_;  // opening quote
    std::string out;
    while (true) {
      if (p_ >= t_.size()) fail("unterminated string");
      const char c = t_[p_];
      const auto uc = static_cast<unsigned char>(c);
      if (c == '"') {
        ++p_;
        return out;
      }
      if (uc < 0x20) fail("unescaped control character in string");
      if (c == '\\') {
        ++p_;
        if (p_ >= t_.size()) fail("truncated escape");
        const char e = t_[p_++];
        switch (e) {
          case '"':
            out.push_back('"');
            break;
          case '\\':
            out.push_back('\\');
            break;
          case '/':
            out.push_back('/');
            break;
          case 'b':
            out.push_back('\b');
            break;
          case 'f':
            out.push_back('\f');
            break;
          case 'n':
            out.push_back('\n');
            break;
          case 'r':
            out.push_back('\r');
            break;
          case 't':
            out.push_back('\t');
            break;
          case 'u': {
            std::uint32_t cp = parse_hex4();
            if (cp >= 0xD800 && cp <= 0xDBFF) {
              if (!consume_literal("\\u")) fail("high surrogate without a low surrogate");
              const std::uint32_t lo = parse_hex4();
              if (lo < 0xDC00 || lo > 0xDFFF) fail("invalid low surrogate");
              cp = 0x10000 + ((cp - 0xD800) << 10) + (lo - 0xDC00);
            } else if (cp >= 0xDC00 && cp <= 0xDFFF) {
              fail("lone low surrogate");
            }
            append_utf8(out, cp);
            break;
          }
          default:
            fail("invalid escape character");
        }
        continue;
      }
      if (uc >= 0x80) {
        const std::size_t n = utf8_sequence_length(t_, p_);
        if (n == 0) fail("invalid UTF-8 in string");
        out.append(t_.substr(p_, n));
        p_ += n;
        continue;
      }
      out.push_back(c);
      ++p_;
    }
  }
  Json parse_number() {
    const std::size_t start = p_;
    if (t_[p_] == '-') ++p_;
    if (p_ >= t_.size()) fail("truncated number");
    if (t_[p_] == '0') {
      ++p_;
    } else if (t_[p_] >= '1' && t_[p_] <= '9') {
      while (p_ < t_.size() && t_[p_] >= '0' && t_[p_] <= '9') ++p_;
    } else {
      fail("invalid number");
    }
    bool integral = true;
    if (p_ < t_.size() && t_[p_] == '.') {
      integral = false;
      ++p_;
      if (p_ >= t_.size() || t_[p_] < '0' || t_[p_] > '9') fail("digit expected after '.'");
      while (p_ < t_.size() && t_[p_] >= '0' && t_[p_] <= '9') ++p_;
    }
    if (p_ < t_.size() && (t_[p_] == 'e' || t_[p_] == 'E')) {
      integral = false;
      ++p_;
      if (p_ < t_.size() && (t_[p_] == '+' || t_[p_] == '-')) ++p_;
      if (p_ >= t_.size() || t_[p_] < '0' || t_[p_] > '9') fail("digit expected in exponent");
      while (p_ < t_.size() && t_[p_] >= '0' && t_[p_] <= '9') ++p_;
    }
    const char* b = t_.data() + start;
    const char* e = t_.data() + p_;
    if (integral) {
      if (*b == '-') {
        std::int64_t i = 0;
        if (std::from_chars(b, e, i).ec == std::errc()) return Json(static_cast<long long>(i));
      } else {
        std::uint64_t u = 0;
        if (std::from_chars(b, e, u).ec == std::errc()) {
          if (u <= static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max()))
            return Json(static_cast<long long>(u));
          return Json(static_cast<unsigned long long>(u));
        }
      }
    }
    double d = 0;
    const auto r = std::from_chars(b, e, d);
    if (r.ec == std::errc::result_out_of_range) fail("number out of double range");
    if (r.ec != std::errc() || r.ptr != e) fail("invalid number");
    return Json(d);
  }

  std::string_view t_;
  std::size_t p_ = 0;
};

}  // namespace

bool Json::as_bool() const {
  if (type() != Type::kBool) wrong_type("bool", type());
  return std::get<bool>(v_);
}

double Json::as_double() const {
  switch (type()) {
    case Type::kInt:
      return static_cast<double>(std::get<std::int64_t>(v_));
    case Type::kUint:
      return static_cast<double>(std::get<std::uint64_t>(v_));
    case Type::kDouble:
      return std::get<double>(v_);
    case Type::kNull:
      return std::numeric_limits<double>::quiet_NaN();  // how NaN is written
    default:
      wrong_type("number", type());
  }
}

std::int64_t Json::as_int64() const {
  switch (type()) {
    case Type::kInt:
      return std::get<std::int64_t>(v_);
    case Type::kUint: {
      const auto u = std::get<std::uint64_t>(v_);
      if (u > static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max()))
        throw std::invalid_argument("Json: unsigned value does not fit in int64");
      return static_cast<std::int64_t>(u);
    }
    case Type::kDouble: {
      const double d = std::get<double>(v_);
      if (d != std::floor(d) || std::fabs(d) > 9.007199254740992e15)
        throw std::invalid_argument("Json: double is not an exactly representable integer");
      return static_cast<std::int64_t>(d);
    }
    default:
      wrong_type("integer", type());
  }
}

std::uint64_t Json::as_uint64() const {
  if (type() == Type::kUint) return std::get<std::uint64_t>(v_);
  const std::int64_t i = as_int64();
  if (i < 0) throw std::invalid_argument("Json: negative value where unsigned was expected");
  return static_cast<std::uint64_t>(i);
}

const std::string& Json::as_string() const {
  if (type() != Type::kString) wrong_type("string", type());
  return std::get<std::string>(v_);
}
const Json::Array& Json::as_array() const {
  if (type() != Type::kArray) wrong_type("array", type());
  return std::get<Array>(v_);
}
Json::Array& Json::as_array() {
  if (type() != Type::kArray) wrong_type("array", type());
  return std::get<Array>(v_);
}
const Json::Object& Json::as_object() const {
  if (type() != Type::kObject) wrong_type("object", type());
  return std::get<Object>(v_);
}
Json::Object& Json::as_object() {
  if (type() != Type::kObject) wrong_type("object", type());
  return std::get<Object>(v_);
}

Json& Json::operator[](std::string_view key) {
  if (is_null()) v_ = Object{};
  Object& o = as_object();
  for (auto& kv : o)
    if (kv.first == key) return kv.second;
  o.emplace_back(std::string(key), Json());
  return o.back().second;
}

const Json& Json::at(std::string_view key) const {
  for (const auto& kv : as_object())
    if (kv.first == key) return kv.second;
  throw std::out_of_range("Json: object has no member '" + std::string(key) + "'");
}

bool Json::contains(std::string_view key) const {
  if (!is_object()) return false;
  for (const auto& kv : as_object())
    if (kv.first == key) return true;
  return false;
}

const Json& Json::at(std::size_t index) const {
  const Array& a = as_array();
  if (index >= a.size())
    throw std::out_of_range("Json: index " + std::to_string(index) + " outside array of size " +
                            std::to_string(a.size()));
  return a[index];
}

void Json::push_back(Json value) {
  if (is_null()) v_ = Array{};
  as_array().push_back(std::move(value));
}

std::size_t Json::size() const {
  if (is_array()) return std::get<Array>(v_).size();
  if (is_object()) return std::get<Object>(v_).size();
  return 0;
}

void Json::dump_to(std::string& out, int indent, int level) const {
  switch (type()) {
    case Type::kNull:
      out += "null";
      break;
    case Type::kBool:
      out += std::get<bool>(v_) ? "true" : "false";
      break;
    case Type::kInt:
      dump_number(out, std::get<std::int64_t>(v_));
      break;
    case Type::kUint:
      dump_number(out, std::get<std::uint64_t>(v_));
      break;
    case Type::kDouble: {
      const double d = std::get<double>(v_);
      if (std::isfinite(d))
        dump_number(out, d);
      else
        out += "null";
      break;
    }
    case Type::kString:
      dump_string(out, std::get<std::string>(v_));
      break;
    case Type::kArray: {
      const Array& a = std::get<Array>(v_);
      out.push_back('[');
      for (std::size_t k = 0; k < a.size(); ++k) {
        if (k) out.push_back(',');
        newline(out, indent, level + 1);
        a[k].dump_to(out, indent, level + 1);
      }
      if (!a.empty()) newline(out, indent, level);
      out.push_back(']');
      break;
    }
    case Type::kObject: {
      const Object& o = std::get<Object>(v_);
      out.push_back('{');
      for (std::size_t k = 0; k < o.size(); ++k) {
        if (k) out.push_back(',');
        newline(out, indent, level + 1);
        dump_string(out, o[k].first);
        out += indent < 0 ? ":" : ": ";
        o[k].second.dump_to(out, indent, level + 1);
      }
      if (!o.empty()) newline(out, indent, level);
      out.push_back('}');
      break;
    }
  }
}

std::string Json::dump(int indent) const {
  std::string out;
  dump_to(out, indent, 0);
  return out;
}

Json Json::parse(std::string_view text) { return Parser(text).parse_document(); }

bool operator==(const Json& a, const Json& b) {
  if (a.is_number() && b.is_number()) {
    if (a.type() == Json::Type::kDouble || b.type() == Json::Type::kDouble)
      return a.as_double() == b.as_double();
    if (a.type() == b.type()) return a.v_ == b.v_;
    // int64 vs uint64: equal only if the signed one is non-negative and the values match
    const Json& s = a.type() == Json::Type::kInt ? a : b;
    const Json& u = a.type() == Json::Type::kInt ? b : a;
    const auto si = std::get<std::int64_t>(s.v_);
    return si >= 0 && static_cast<std::uint64_t>(si) == std::get<std::uint64_t>(u.v_);
  }
  return a.v_ == b.v_;
}

}  // namespace stmarray::io
