// The settings reference (docs/settings.md) and the default settings document, generated from
// the schema (settings_schema.h): `deltavol settings` prints them.
#pragma once

#include <string>

namespace deltavol::pipeline {

// A Markdown table, one row per setting: key, type, default, valid values, what it does.
std::string SettingsMarkdown();

}  // namespace deltavol::pipeline
