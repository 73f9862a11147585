// libFuzzer target: the settings JSON (`deltavol run --config`, docs/report.md) on arbitrary
// text. It must parse into settings or fail with a status; settings it accepts must write back
// to JSON that reads again into the same JSON (the round trip the CLI's --print-settings relies
// on).
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <string_view>

#include "common/json_writer.h"
#include "pipeline/settings_json.h"

namespace {

std::string Write(const deltavol::pipeline::PipelineSettings& s) {
  deltavol::JsonWriter w;
  deltavol::pipeline::WriteSettingsJson(s, &w);
  return w.str();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace deltavol;
  pipeline::PipelineSettings s;
  if (!pipeline::ReadSettingsJson(std::string_view(reinterpret_cast<const char*>(data), size), &s)
           .ok()) {
    return 0;
  }
  const std::string once = Write(s);
  pipeline::PipelineSettings again;
  if (!pipeline::ReadSettingsJson(once, &again).ok()) std::abort();  // its own output refused
  if (Write(again) != once) std::abort();                            // not a fixed point
  return 0;
}
