// PipelineSettings <-> JSON (the `--config settings.json` file and the report's "settings").
// One visitor lists every field once, so writing and reading cannot drift apart. Reading starts
// from the defaults and overrides only the keys present; an unknown key, or a value of the wrong
// type or range, is INVALID_ARGUMENT naming the key ("registration.trim_fraction: ...").
#pragma once

#include <optional>
#include <string>
#include <string_view>

#include "common/json_value.h"
#include "common/json_writer.h"
#include "common/status.h"
#include "pipeline/pipeline.h"

namespace deltavol::pipeline {

// "auto", "offset", "scan" (the CLI's --construction, the settings JSON, report.json).
const char* ConstructionName(PipelineSettings::Construction::Mode mode);
std::optional<PipelineSettings::Construction::Mode> ConstructionFromName(std::string_view name);

void WriteSettingsJson(const PipelineSettings& settings, JsonWriter* w);
Status ReadSettingsJson(const JsonValue& json, PipelineSettings* settings);
Status ReadSettingsJson(std::string_view text, PipelineSettings* settings);

}  // namespace deltavol::pipeline
