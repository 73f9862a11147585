#include "pipeline/settings_json.h"

#include <cmath>
#include <functional>
#include <set>
#include <type_traits>

#include "pipeline/settings_schema.h"

namespace deltavol::pipeline {
namespace {

// Writes every setting (VisitSettings), enums by name.
struct Writer {
  JsonWriter* w;
  void Section(const char* name, const std::function<void()>& body) {
    w->Key(name);
    w->BeginObject();
    body();
    w->EndObject();
  }
  template <typename T>
  void Field(const char* name, T& v, const Bounds&, const char*) {
    if constexpr (std::is_enum_v<T>) {
      w->Field(name, EnumName(v));
    } else if constexpr (std::is_same_v<T, int>) {
      w->Field(name, static_cast<int64_t>(v));
    } else {
      w->Field(name, v);
    }
  }
  template <typename T>
  void Top(const char* name, T& v, const Bounds& b, const char* doc) {
    Field(name, v, b, doc);
  }
};

// Reads the keys present over the defaults; types are checked here, ranges by ValidateSettings.
struct Reader {
  const JsonValue* section = nullptr;
  std::string prefix;
  std::set<std::string> known;      // keys of the current section
  std::set<std::string> top_known;  // sections and top-level keys
  Status status;
  const JsonValue* root;

  void Fail(const std::string& key, const std::string& what) {
    if (status.ok()) status = InvalidArgumentError("settings: " + prefix + key + ": " + what);
  }
  void CheckUnknown(const JsonValue& obj) {
    for (const auto& [k, v] : obj.members()) {
      if (!known.count(k)) Fail(k, "unknown setting");
    }
  }
  void Section(const char* name, const std::function<void()>& body) {
    top_known.insert(name);
    const JsonValue* s = root->Find(name);
    if (!s) return;
    if (!s->is_object()) {
      Fail(name, "must be an object");
      return;
    }
    section = s;
    prefix = std::string(name) + ".";
    known.clear();
    body();
    CheckUnknown(*s);
    prefix.clear();
    section = nullptr;
  }
  const JsonValue* Get(const char* name) {
    known.insert(name);
    return section ? section->Find(name) : nullptr;
  }
  template <typename T>
  void Field(const char* name, T& out, const Bounds&, const char*) {
    const JsonValue* v = Get(name);
    if (v) Parse(name, *v, &out);
  }
  void Parse(const char* name, const JsonValue& v, bool* out) {
    if (!v.is_bool()) return Fail(name, "must be true or false");
    *out = v.as_bool();
  }
  void Parse(const char* name, const JsonValue& v, double* out) {
    if (!v.is_number()) return Fail(name, "must be a number");
    *out = v.as_number();
  }
  void Parse(const char* name, const JsonValue& v, int* out) {
    const double d = v.is_number() ? v.as_number() : NAN;
    if (!(d == std::floor(d) && std::abs(d) < 2e9)) return Fail(name, "must be an integer");
    *out = static_cast<int>(d);
  }
  void Parse(const char* name, const JsonValue& v, uint64_t* out) {
    const double d = v.is_number() ? v.as_number() : NAN;
    if (!(d == std::floor(d) && d >= 0 && d < 9e15)) {
      return Fail(name, "must be a non-negative integer");
    }
    *out = static_cast<uint64_t>(d);
  }
  template <typename E, typename = std::enable_if_t<std::is_enum_v<E>>>
  void Parse(const char* name, const JsonValue& v, E* out) {
    const std::optional<E> e = v.is_string() ? EnumFromName<E>(v.as_string()) : std::nullopt;
    if (!e) return Fail(name, "must be " + EnumChoices<E>());
    *out = *e;
  }
  template <typename T>
  void Top(const char* name, T& out, const Bounds& b, const char* doc) {
    top_known.insert(name);
    const JsonValue* saved = section;
    section = root;
    Field(name, out, b, doc);
    section = saved;
  }
};

}  // namespace

void WriteSettingsJson(const PipelineSettings& settings, JsonWriter* w) {
  PipelineSettings copy = settings;
  Writer writer{w};
  w->BeginObject();
  VisitSettings(copy, writer);
  w->EndObject();
}

Status ReadSettingsJson(const JsonValue& json, PipelineSettings* settings) {
  if (!json.is_object()) return InvalidArgumentError("settings: the document must be an object");
  PipelineSettings s = *settings;
  Reader reader;
  reader.root = &json;
  VisitSettings(s, reader);
  if (!reader.status.ok()) return reader.status;
  for (const auto& [k, v] : json.members()) {
    if (!reader.top_known.count(k)) {
      return InvalidArgumentError("settings: " + k + ": unknown setting");
    }
  }
  *settings = s;
  return OkStatus();
}

Status ReadSettingsJson(std::string_view text, PipelineSettings* settings) {
  DELTAVOL_ASSIGN_OR_RETURN(JsonValue json, ParseJson(text));
  return ReadSettingsJson(json, settings);
}

}  // namespace deltavol::pipeline
