// PipelineSettings <-> JSON (the `--config settings.json` file and the report's "settings").
// One visitor lists every field once, so writing and reading cannot drift apart. Reading starts
// from the defaults and overrides only the keys present; an unknown key, or a value of the wrong
// type or range, is INVALID_ARGUMENT naming the key ("registration.trim_fraction: ...").
#pragma once

#include <string>

#include "common/json_value.h"
#include "common/json_writer.h"
#include "common/status.h"
#include "pipeline/pipeline.h"

namespace deltavol::pipeline {

void WriteSettingsJson(const PipelineSettings& settings, JsonWriter* w);
Status ReadSettingsJson(const JsonValue& json, PipelineSettings* settings);
Status ReadSettingsJson(std::string_view text, PipelineSettings* settings);

}  // namespace deltavol::pipeline
