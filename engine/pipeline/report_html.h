// report.html: one self-contained, printable page for the repair engineer: what was
// measured, how far to trust it, where the damage is. No network fetches: the styles are inline,
// the deviation histogram is inline SVG, pictures are PNG data URIs.
#pragma once

#include <string>
#include <vector>

#include "pipeline/deviation.h"
#include "pipeline/pipeline.h"
#include "pipeline/report.h"

namespace deltavol::pipeline {

struct HtmlPicture {
  std::string title;  // caption
  std::string file;   // the PNG's file name among the outputs
  std::string png;    // its bytes (embedded as a data URI)
  int region = -1;    // the region it shows, -1 the whole part
};

// `generated` is the date and time printed in the summary (ISO 8601).
std::string ReportHtml(const ReportContext& context, const PipelineSettings& settings,
                       const PipelineResult& result, const DeviationCloud& deviation,
                       const std::vector<HtmlPicture>& pictures, const std::string& generated);

// Text with &, <, >, " and ' escaped for HTML (element text and quoted attributes).
std::string HtmlEscape(const std::string& text);

}  // namespace deltavol::pipeline
