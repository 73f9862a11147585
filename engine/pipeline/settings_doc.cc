#include "pipeline/settings_doc.h"

#include <cmath>
#include <cstdio>
#include <functional>
#include <type_traits>

#include "pipeline/settings_schema.h"

namespace deltavol::pipeline {
namespace {

template <typename T>
std::string TypeName() {
  if constexpr (std::is_enum_v<T>) {
    return "enum";
  } else if constexpr (std::is_same_v<T, bool>) {
    return "bool";
  } else if constexpr (std::is_same_v<T, double>) {
    return "number";
  } else if constexpr (std::is_unsigned_v<T>) {
    return "unsigned integer";
  } else {
    return "integer";
  }
}

template <typename T>
std::string Value(const T& v) {
  if constexpr (std::is_enum_v<T>) {
    return std::string("`") + EnumName(v) + "`";
  } else if constexpr (std::is_same_v<T, bool>) {
    return v ? "true" : "false";
  } else {
    return SettingNumber(static_cast<double>(v));
  }
}

template <typename T>
std::string Valid(const Bounds& b) {
  if constexpr (std::is_enum_v<T>) {
    std::string out;
    for (const auto& [name, value] : EnumNames<T>::kValues) {
      out += (out.empty() ? "`" : ", `") + std::string(name) + "`";
    }
    return out;
  } else if constexpr (std::is_same_v<T, bool>) {
    return "";
  } else {
    return BoundsText(b);
  }
}

struct Table {
  std::string out;
  std::string prefix;
  void Section(const char* name, const std::function<void()>& body) {
    prefix = std::string(name) + ".";
    body();
    prefix.clear();
  }
  template <typename T>
  void Field(const char* name, T& v, const Bounds& b, const char* doc) {
    out += "| `" + prefix + name + "` | " + TypeName<T>() + " | " + Value(v) + " | " + Valid<T>(b) +
           " | " + doc + " |\n";
  }
  template <typename T>
  void Top(const char* name, T& v, const Bounds& b, const char* doc) {
    Field(name, v, b, doc);
  }
};

}  // namespace

std::string SettingNumber(double v) {
  char text[32];
  std::snprintf(text, sizeof text, "%.10g", v);
  return text;
}

std::string BoundsText(const Bounds& b) {
  if (std::isinf(b.lo) && std::isinf(b.hi)) return "";
  if (std::isinf(b.hi)) return (b.lo_open ? "> " : ">= ") + SettingNumber(b.lo);
  return std::string(b.lo_open ? "(" : "[") + SettingNumber(b.lo) + ", " + SettingNumber(b.hi) +
         "]";
}

std::string SettingsMarkdown() {
  PipelineSettings defaults;
  Table t;
  t.out = "| key | type | default | valid | what it does |\n|---|---|---|---|---|\n";
  VisitSettings(defaults, t);
  return t.out;
}

}  // namespace deltavol::pipeline
