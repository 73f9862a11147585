// report.json (schema: docs/report.md): what was read, the settings used, and every result of
// the pipeline. The daemon stores the same document in its Job message.
#pragma once

#include <string>

#include "pipeline/deviation.h"
#include "pipeline/pipeline.h"

namespace deltavol::pipeline {

struct InputSummary {
  std::string path;
  std::string format;
  uint64_t input_count = 0;  // triangles (mesh) or points (scan) in the file
  uint64_t used_count = 0;   // after welding / after dropping invalid points
  Aabb bbox;
};

struct ReportContext {
  InputSummary mesh;
  InputSummary scan;
  std::vector<std::string> region_files;  // per region, relative to the output directory
  std::vector<std::string> excess_files;  // per excess region
  std::vector<std::string> input_warnings;
  std::vector<std::string> files;             // every output file of the job, in order
  const DeviationCloud* deviation = nullptr;  // when deviation.ply was written
};

std::string ReportJson(const ReportContext& context, const PipelineSettings& settings,
                       const PipelineResult& result);

}  // namespace deltavol::pipeline
