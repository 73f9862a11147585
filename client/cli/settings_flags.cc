#include "cli/settings_flags.h"

#include <map>
#include <optional>

#include "cli/inputs.h"
#include "common/json_writer.h"
#include "io/file_buffer.h"
#include "pipeline/settings_json.h"
#include "pipeline/settings_schema.h"

namespace deltavol::cli {
namespace {

// The largest settings JSON file read.
constexpr uint64_t kMaxConfigBytes = 64u << 20;

// --flag's value as the name of an enum value of E; INVALID_ARGUMENT listing the names.
template <typename E>
StatusOr<std::optional<const char*>> EnumFlag(const Args& args, const char* flag) {
  const auto v = args.Get(flag);
  if (!v) return std::optional<const char*>();
  const std::optional<E> e = pipeline::EnumFromName<E>(*v);
  if (!e) {
    return InvalidArgumentError(std::string("--") + flag + " must be " +
                                pipeline::EnumChoices<E>());
  }
  return std::optional<const char*>(pipeline::EnumName(*e));
}

// {"section": {"key": value}} inside the document being written.
template <typename T>
void OneKeySection(JsonWriter* w, const char* section, const char* key, T value) {
  w->Key(section);
  w->BeginObject();
  w->Field(key, value);
  w->EndObject();
}

}  // namespace

StatusOr<std::string> SettingsFlagsJson(const Args& args) {
  using S = pipeline::PipelineSettings;
  JsonWriter w;
  w.BeginObject();
  // Sections the flags touch, in the schema's order.
  if (args.Has("weld-tolerance")) {  // (an input flag: run's, inspect's)
    DELTAVOL_ASSIGN_OR_RETURN(const double tol, args.GetDouble("weld-tolerance", 0));
    OneKeySection(&w, "weld", "relative_tolerance", tol);
  }
  DELTAVOL_ASSIGN_OR_RETURN(const auto registration,
                            EnumFlag<S::Registration::Method>(args, "registration"));
  if (args.Has("no-register") || registration) {
    w.Key("registration");
    w.BeginObject();
    if (args.Has("no-register")) w.Field("enabled", false);
    if (registration) w.Field("method", *registration);
    w.EndObject();
  }
  if (args.Has("threshold-mm")) {
    DELTAVOL_ASSIGN_OR_RETURN(const double t, args.GetDouble("threshold-mm", 0));
    OneKeySection(&w, "damage", "threshold_mm", t);
  }
  DELTAVOL_ASSIGN_OR_RETURN(const auto offset,
                            EnumFlag<offset::OffsetSettings::Method>(args, "offset"));
  if (offset) {
    OneKeySection(&w, "offset", "method", *offset);
  }
  DELTAVOL_ASSIGN_OR_RETURN(const auto construction,
                            EnumFlag<S::Construction::Mode>(args, "construction"));
  if (construction) {
    OneKeySection(&w, "construction", "mode", *construction);
  }
  if (auto o = args.Get("outputs")) {
    DELTAVOL_ASSIGN_OR_RETURN(const S::Outputs outputs, ParseOutputs(*o));
    w.Key("outputs");
    w.BeginObject();
    w.Field("threemf", outputs.threemf);
    w.Field("deviation_ply", outputs.deviation_ply);
    w.Field("html", outputs.html);
    w.EndObject();
  }
  if (auto d = args.Get("density-g-cm3")) {
    DELTAVOL_ASSIGN_OR_RETURN(const double density, ParseDensity(*d));
    OneKeySection(&w, "report", "density_g_cm3", density);
  }
  DELTAVOL_ASSIGN_OR_RETURN(const auto frame, EnumFlag<S::OutputFrame>(args, "output-frame"));
  if (frame) w.Field("output_frame", *frame);
  if (args.Has("threads")) {
    DELTAVOL_ASSIGN_OR_RETURN(const uint64_t t, args.GetUint("threads", 0));
    w.Field("threads", t);
  }
  w.EndObject();
  return w.str();
}

StatusOr<pipeline::PipelineSettings> SettingsFromFlags(const Args& args) {
  pipeline::PipelineSettings settings;
  if (auto config = args.Get("config")) {
    DELTAVOL_ASSIGN_OR_RETURN(io::FileContents text, io::ReadFile(*config, kMaxConfigBytes));
    const Status st = pipeline::ReadSettingsJson(text.view(), &settings);
    if (!st.ok()) return InvalidArgumentError(*config + ": " + st.message());
  }
  DELTAVOL_ASSIGN_OR_RETURN(const std::string flags, SettingsFlagsJson(args));
  DELTAVOL_RETURN_IF_ERROR(pipeline::ReadSettingsJson(flags, &settings));
  DELTAVOL_RETURN_IF_ERROR(pipeline::ValidateSettings(settings));
  return settings;
}

}  // namespace deltavol::cli
