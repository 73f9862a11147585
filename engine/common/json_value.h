// A small JSON reader (RFC 8259) for settings files and for tests that check report.json.
//
//   auto v = ParseJson(text);            // StatusOr<JsonValue>, errors name line and column
//   const JsonValue* t = v->Find("threshold_mm");
//
// Numbers are doubles; objects keep their keys in file order; duplicate keys are an error.
// Nesting is limited to 64 levels and input to 64 MiB, so hostile input cannot exhaust memory.
#pragma once

#include <map>
#include <memory>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "common/status.h"

namespace deltavol {

class JsonValue {
 public:
  enum class Type { kNull, kBool, kNumber, kString, kArray, kObject };

  Type type() const { return type_; }
  bool is_null() const { return type_ == Type::kNull; }
  bool is_bool() const { return type_ == Type::kBool; }
  bool is_number() const { return type_ == Type::kNumber; }
  bool is_string() const { return type_ == Type::kString; }
  bool is_array() const { return type_ == Type::kArray; }
  bool is_object() const { return type_ == Type::kObject; }

  bool as_bool() const { return bool_; }
  double as_number() const { return number_; }
  const std::string& as_string() const { return string_; }
  const std::vector<JsonValue>& items() const { return items_; }
  const std::vector<std::pair<std::string, JsonValue>>& members() const { return members_; }

  // Member of an object, or nullptr.
  const JsonValue* Find(std::string_view key) const;
  // Follows a path of object keys ("registration", "rms_mm"); nullptr if any step is missing.
  const JsonValue* Path(std::initializer_list<std::string_view> keys) const;

  static JsonValue Null() { return JsonValue(); }
  static JsonValue Bool(bool b);
  static JsonValue Number(double d);
  static JsonValue String(std::string s);
  static JsonValue Array(std::vector<JsonValue> items);
  static JsonValue Object(std::vector<std::pair<std::string, JsonValue>> members);

 private:
  Type type_ = Type::kNull;
  bool bool_ = false;
  double number_ = 0;
  std::string string_;
  std::vector<JsonValue> items_;
  std::vector<std::pair<std::string, JsonValue>> members_;
};

// INVALID_ARGUMENT with "line L, column C: problem" on malformed input.
StatusOr<JsonValue> ParseJson(std::string_view text);

}  // namespace deltavol
