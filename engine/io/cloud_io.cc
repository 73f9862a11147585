#include "io/cloud_io.h"

#include <algorithm>
#include <cctype>

#include "io/file_buffer.h"
#include "io/formats.h"

namespace deltavol::io {
using internal::Lower;

StatusOr<CloudFormat> CloudFormatFromName(std::string_view name) {
  const std::string n = Lower(name);
  if (n == "ply") return CloudFormat::kPly;
  if (n == "pcd") return CloudFormat::kPcd;
  if (n == "xyz" || n == "asc" || n == "csv" || n == "pts" || n == "txt") return CloudFormat::kXyz;
  return InvalidArgumentError("unknown point cloud format '" + std::string(name) +
                              "' (expected ply, pcd, xyz, asc, csv, pts or txt)");
}

StatusOr<CloudReadResult> ParsePointCloud(std::string_view data, const std::string& name,
                                          const ReadSettings& settings, CloudFormat format) {
  if (format == CloudFormat::kAuto) {
    auto by_ext = CloudFormatFromName(internal::Extension(name));
    if (by_ext.ok()) format = *by_ext;
    if (format == CloudFormat::kAuto) {
      if (data.substr(0, 3) == "ply")
        format = CloudFormat::kPly;
      else if (data.substr(0, 5) == "# .PC" || data.substr(0, 7) == "VERSION")
        format = CloudFormat::kPcd;
      else if (data.find('\0') == std::string_view::npos)
        format = CloudFormat::kXyz;
    }
  }
  if (data.empty()) return InvalidArgumentError(name + ": file is empty");
  switch (format) {
    case CloudFormat::kPly:
      return internal::ParsePlyCloud(data, name, settings);
    case CloudFormat::kPcd:
      return internal::ParsePcd(data, name, settings);
    case CloudFormat::kXyz:
      return internal::ParseXyz(data, name, settings);
    case CloudFormat::kAuto:
      break;
  }
  return InvalidArgumentError(name +
                              ": unknown point cloud format (expected .ply, .pcd, .xyz, "
                              ".asc, .csv, .pts or .txt)");
}

StatusOr<CloudReadResult> ReadPointCloud(const std::string& path, const ReadSettings& settings,
                                         CloudFormat format) {
  DELTAVOL_ASSIGN_OR_RETURN(FileContents data, ReadFile(path, settings.max_file_bytes));
  return ParsePointCloud(data.view(), path, settings, format);
}

}  // namespace deltavol::io
