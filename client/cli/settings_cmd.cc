// deltavol settings: the default settings JSON (a start for --config), or the settings
// reference as a Markdown table (docs/settings.md), both from the engine's schema.
#include <cstdio>

#include "cli/args.h"
#include "cli/commands.h"
#include "cli/inputs.h"
#include "common/json_writer.h"
#include "pipeline/settings_doc.h"
#include "pipeline/settings_json.h"

namespace deltavol::cli {
namespace {

constexpr const char* kHelp = R"(Usage: deltavol settings [--markdown]

Prints every pipeline setting with its default value as a settings JSON document: the file that
`deltavol run --config` and `deltavol submit --config` read (keep only the keys to change).
With --markdown: the settings reference instead (key, type, default, valid values, what each
does), as docs/settings.md shows it.

Exit codes: 0 success; 2 bad arguments.
)";

}  // namespace

int RunSettings(const std::vector<std::string>& argv) {
  auto args = Args::Parse(argv, {}, {"markdown", "help"});
  if (!args.ok()) return Fail("settings", args.status());
  if (args->Has("help")) {
    std::fputs(kHelp, stdout);
    return kExitOk;
  }
  if (args->Has("markdown")) {
    std::fputs(pipeline::SettingsMarkdown().c_str(), stdout);
    return kExitOk;
  }
  JsonWriter w;
  pipeline::WriteSettingsJson(pipeline::PipelineSettings{}, &w);
  std::printf("%s\n", w.str().c_str());
  return kExitOk;
}

}  // namespace deltavol::cli
