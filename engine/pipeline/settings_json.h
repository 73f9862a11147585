// PipelineSettings <-> JSON (the `--config settings.json` file and the report's "settings"), by
// the schema (settings_schema.h), so writing and reading cannot drift apart. Reading starts from
// the given settings and overrides only the keys present; an unknown key or a value of the wrong
// type is INVALID_ARGUMENT naming the key ("icp.trim_fraction: must be a number"). Ranges are
// ValidateSettings' (pipeline.h).
#pragma once

#include <optional>
#include <string>
#include <string_view>

#include "common/json_value.h"
#include "common/json_writer.h"
#include "common/status.h"
#include "pipeline/pipeline.h"

namespace deltavol::pipeline {

void WriteSettingsJson(const PipelineSettings& settings, JsonWriter* w);
Status ReadSettingsJson(const JsonValue& json, PipelineSettings* settings);
Status ReadSettingsJson(std::string_view text, PipelineSettings* settings);

}  // namespace deltavol::pipeline
