// The pipeline settings that `run` and `submit` take as flags on top of --config, read the same
// way for both: the settings JSON file and the flags go through the engine's reader and
// ValidateSettings (pipeline/settings_schema.h), so a typo gets the same message from both
// commands, and `submit` reports it before it uploads anything.
#pragma once

#include <set>
#include <string>

#include "cli/args.h"
#include "common/status.h"
#include "pipeline/pipeline.h"

namespace deltavol::cli {

inline const std::set<std::string> kSettingsValueFlags = {
    "config",       "threshold-mm", "threads", "offset",       "construction",
    "registration", "output-frame", "outputs", "density-g-cm3"};
inline const std::set<std::string> kSettingsBoolFlags = {"no-register"};

// The flags' settings as a settings JSON document: only the keys they set.
StatusOr<std::string> SettingsFlagsJson(const Args& args);

// The engine defaults, then --config (its errors name the file), then the flags; validated.
StatusOr<pipeline::PipelineSettings> SettingsFromFlags(const Args& args);

}  // namespace deltavol::cli
