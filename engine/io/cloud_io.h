// Reading point clouds: PLY (vertex element; faces and extra properties ignored), PCD (ascii and
// binary), and text XYZ / ASC / CSV / PTS / TXT (whitespace, ',' or ';' separated; the first
// three numeric columns are x y z; header lines before the data and extra columns tolerated).
//
// Coordinates are returned in the file's frame (the scan frame) and units (expected mm).
#pragma once

#include <string>
#include <string_view>

#include "common/geometry.h"
#include "common/status.h"
#include "io/read_settings.h"

namespace deltavol::io {

enum class CloudFormat { kAuto, kPly, kPcd, kXyz };

struct CloudReadResult {
  PointCloud cloud;
  std::string format;            // "ply-binary-le", "pcd-binary", "xyz", ...
  uint64_t skipped_invalid = 0;  // NaN/Inf points dropped (only with skip_invalid_points)
  Warnings warnings;
};

// kAuto picks the format from the extension (.ply .pcd .xyz .asc .csv .pts .txt), then content.
StatusOr<CloudReadResult> ReadPointCloud(const std::string& path, const ReadSettings& settings = {},
                                         CloudFormat format = CloudFormat::kAuto);

StatusOr<CloudReadResult> ParsePointCloud(std::string_view data, const std::string& name,
                                          const ReadSettings& settings = {},
                                          CloudFormat format = CloudFormat::kAuto);

// "ply", "pcd", "xyz" (aliases "asc", "csv", "pts", "txt"); INVALID_ARGUMENT otherwise.
StatusOr<CloudFormat> CloudFormatFromName(std::string_view name);

}  // namespace deltavol::io
