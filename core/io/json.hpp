// json.hpp — a small JSON value with a writer and a parser (RFC 8259), for metadata sidecars.
//
// Value model: null | bool | integer (int64 or uint64, exact: seeds are 64-bit) | double | string
// (UTF-8) | array | object. Objects keep insertion order, so sidecars diff cleanly.
// Writer: doubles in the shortest form that reads back to the same bits (std::to_chars), so
// full double precision survives a round trip; NaN and ±inf have no JSON spelling and are
// written as null. Strings are checked to be valid UTF-8 (std::invalid_argument otherwise); '"',
// '\\' and control characters are escaped, everything else is written as UTF-8.
// Parser: strict RFC 8259 (no comments, no trailing commas), \uXXXX escapes including surrogate
// pairs, nesting depth ≤ 512; errors are std::invalid_argument with the byte offset.
// Not a hot path; allocates freely.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <utility>
#include <variant>
#include <vector>

namespace stmarray::io {

class Json {
 public:
  enum class Type { kNull, kBool, kInt, kUint, kDouble, kString, kArray, kObject };
  using Array = std::vector<Json>;
  using Object = std::vector<std::pair<std::string, Json>>;

  Json() = default;
  Json(std::nullptr_t) {}
  Json(bool b) : v_(b) {}
  Json(int i) : v_(static_cast<std::int64_t>(i)) {}
  Json(long i) : v_(static_cast<std::int64_t>(i)) {}
  Json(long long i) : v_(static_cast<std::int64_t>(i)) {}
  Json(unsigned i) : v_(static_cast<std::int64_t>(i)) {}
  Json(unsigned long i) : v_(static_cast<std::uint64_t>(i)) {}
  Json(unsigned long long i) : v_(static_cast<std::uint64_t>(i)) {}
  Json(double d) : v_(d) {}
  Json(float d) : v_(static_cast<double>(d)) {}
  Json(const char* s) : v_(std::string(s)) {}
  Json(std::string s) : v_(std::move(s)) {}
  Json(std::string_view s) : v_(std::string(s)) {}
  Json(Array a) : v_(std::move(a)) {}
  Json(Object o) : v_(std::move(o)) {}

  static Json array() { return Json(Array{}); }
  static Json object() { return Json(Object{}); }

  Type type() const noexcept { return static_cast<Type>(v_.index()); }
  bool is_null() const noexcept { return type() == Type::kNull; }
  bool is_number() const noexcept {
    return type() == Type::kInt || type() == Type::kUint || type() == Type::kDouble;
  }
  bool is_string() const noexcept { return type() == Type::kString; }
  bool is_array() const noexcept { return type() == Type::kArray; }
  bool is_object() const noexcept { return type() == Type::kObject; }

  // Typed access; throws std::invalid_argument naming the actual type when it does not match
  // (integers convert to double; a double converts to an integer only if it is integral and in
  // range).
  bool as_bool() const;
  double as_double() const;
  std::int64_t as_int64() const;
  std::uint64_t as_uint64() const;
  const std::string& as_string() const;
  const Array& as_array() const;
  Array& as_array();
  const Object& as_object() const;
  Object& as_object();

  // Object access: operator[] inserts a null member (turning a null value into an object);
  // at() throws std::out_of_range naming the missing key.
  Json& operator[](std::string_view key);
  const Json& at(std::string_view key) const;
  bool contains(std::string_view key) const;
  // Array access.
  const Json& at(std::size_t index) const;
  void push_back(Json value);
  std::size_t size() const;  // elements of an array or members of an object, else 0

  // indent < 0: compact one line; indent ≥ 0: pretty with that many spaces per level.
  std::string dump(int indent = -1) const;
  static Json parse(std::string_view text);

  friend bool operator==(const Json& a, const Json& b);

 private:
  void dump_to(std::string& out, int indent, int level) const;
  std::variant<std::nullptr_t, bool, std::int64_t, std::uint64_t, double, std::string, Array,
               Object>
      v_{nullptr};
};

const char* json_type_name(Json::Type t) noexcept;

}  // namespace stmarray::io
