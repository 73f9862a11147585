// ValidateSettings (pipeline.h): the ranges of the schema (settings_schema.h) and the few checks
// that relate two settings, in one place, so that the daemon rejects bad settings at Submit with
// the key named, before any work is queued, and the engine with the same words.
#include <cmath>
#include <functional>
#include <string>
#include <type_traits>

#include "pipeline/pipeline.h"
#include "pipeline/settings_schema.h"

namespace deltavol::pipeline {
namespace {

// "must be > 0", "must be >= 0", "must be in [1, 1000]", "must be in (0, 1]".
std::string RangeText(const Bounds& b) {
  return std::string("must be ") + (std::isinf(b.hi) ? "" : "in ") + BoundsText(b) + b.note;
}

// Collects the first violation; keys are the settings-JSON paths ("damage.low_fraction").
struct Checker {
  std::string prefix;
  Status status;

  void Fail(const std::string& key, const std::string& what) {
    if (status.ok()) status = InvalidArgumentError("settings: " + key + " " + what);
  }
  void Section(const char* name, const std::function<void()>& body) {
    prefix = std::string(name) + ".";
    body();
    prefix.clear();
  }
  template <typename T>
  void Field(const char* name, T& v, const Bounds& b, const char*) {
    if constexpr (std::is_arithmetic_v<T> && !std::is_same_v<T, bool>) {
      const double d = static_cast<double>(v);
      const bool ok = std::isfinite(d) && (b.lo_open ? d > b.lo : d >= b.lo) && d <= b.hi;
      if (!ok) Fail(prefix + name, RangeText(b));
    }
  }
  template <typename T>
  void Top(const char* name, T& v, const Bounds& b, const char* doc) {
    Field(name, v, b, doc);
  }
};

}  // namespace

Status ValidateSettings(const PipelineSettings& settings) {
  PipelineSettings s = settings;
  Checker c;
  VisitSettings(s, c);
  const auto& r = s.robust_registration;
  if (r.final_points != 0 && (r.final_points < 1000 || r.final_points > 1'000'000'000)) {
    c.Fail("robust_registration.final_points", "must be 0 (every point) or in [1000, 1e9]");
  }
  if (s.damage.low_sigmas > s.damage.high_sigmas) {
    c.Fail("damage.low_sigmas", "must be in (0, damage.high_sigmas]");
  }
  return c.status;
}

}  // namespace deltavol::pipeline
