// Text point clouds: XYZ, ASC, CSV, PTS, TXT. One point per line; the first three numeric fields
// are x y z, further columns (intensity, colour, normals) are ignored. Lines before the first
// data line that are not three numbers (a CSV header, a PTS point count) are skipped as header;
// after data has started, a malformed line is an error naming its line number. '#' and '//'
// start comment lines.
#include "io/formats.h"
#include "io/text_scanner.h"

namespace deltavol::io::internal {

StatusOr<CloudReadResult> ParseXyz(std::string_view data, const std::string& name,
                                   const ReadSettings& settings) {
  CloudReadResult result;
  result.format = "xyz";
  TextScanner sc(data);
  std::string_view line;
  uint64_t header_lines = 0;
  std::vector<Vec3>& pts = result.cloud.points;
  for (uint64_t step = 1; sc.NextLine(&line); ++step) {
    DELTAVOL_RETURN_IF_ERROR(CheckCancel(settings, step));
    size_t i = 0;
    while (i < line.size() && IsSpace(line[i])) ++i;
    line.remove_prefix(i);
    if (line.empty() || line[0] == '#' || line.substr(0, 2) == "//") continue;
    std::string_view f[3];
    size_t total = 0;
    const size_t n = SplitFields(line, f, 3, &total);
    Vec3 p;
    bool numeric = n == 3;
    for (size_t k = 0; numeric && k < 3; ++k) numeric = ParseDouble(f[k], &p[k]);
    if (!numeric) {
      if (pts.empty() && result.skipped_invalid == 0) {
        if (++header_lines > 1000) {
          return FormatError(name, "no x y z data in the first 1000 lines: not a point cloud");
        }
        continue;
      }
      return FormatError(name, "line " + std::to_string(sc.line()) +
                                   ": expected at least 3 numeric columns (x y z), found '" +
                                   std::string(line.substr(0, 80)) + "'");
    }
    if (!IsFinite(p)) {
      if (!settings.skip_invalid_points) {
        return FormatError(name,
                           "line " + std::to_string(sc.line()) + ": NaN or infinite coordinate");
      }
      ++result.skipped_invalid;
      continue;
    }
    if (pts.size() >= settings.max_points) {
      return FormatError(name, "more than " + std::to_string(settings.max_points) + " points");
    }
    pts.push_back(p);
  }
  if (header_lines > 0) {
    result.warnings.push_back(std::to_string(header_lines) + " header line(s) skipped");
  }
  if (result.skipped_invalid > 0) {
    result.warnings.push_back(std::to_string(result.skipped_invalid) +
                              " points with NaN/Inf coordinates dropped");
  }
  return result;
}

}  // namespace deltavol::io::internal
