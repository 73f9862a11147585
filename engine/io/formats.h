// Internal: one parser per file format. Use mesh_io.h / cloud_io.h instead.
#pragma once

#include <algorithm>
#include <cctype>
#include <cmath>
#include <string>
#include <string_view>

#include "io/cloud_io.h"
#include "io/mesh_io.h"

namespace deltavol::io::internal {

StatusOr<MeshReadResult> ParseStl(std::string_view data, const std::string& name,
                                  const ReadSettings& settings);
StatusOr<MeshReadResult> ParseObj(std::string_view data, const std::string& name,
                                  const ReadSettings& settings);
StatusOr<MeshReadResult> ParsePlyMesh(std::string_view data, const std::string& name,
                                      const ReadSettings& settings);
StatusOr<CloudReadResult> ParsePlyCloud(std::string_view data, const std::string& name,
                                        const ReadSettings& settings);
StatusOr<CloudReadResult> ParsePcd(std::string_view data, const std::string& name,
                                   const ReadSettings& settings);
StatusOr<CloudReadResult> ParseXyz(std::string_view data, const std::string& name,
                                   const ReadSettings& settings);

// "name: message" as INVALID_ARGUMENT.
inline Status FormatError(const std::string& name, const std::string& message) {
  return InvalidArgumentError(name + ": " + message);
}

// Lower-cased text of `s`.
inline std::string Lower(std::string_view s) {
  std::string out(s);
  std::transform(out.begin(), out.end(), out.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return out;
}

// Lower-cased extension of a file name without the dot ("" when there is none).
inline std::string Extension(const std::string& name) {
  const size_t dot = name.find_last_of('.');
  const size_t slash = name.find_last_of('/');
  if (dot == std::string::npos || (slash != std::string::npos && dot < slash)) return "";
  return Lower(std::string_view(name).substr(dot + 1));
}

inline bool IsFinite(const Vec3& p) {
  return std::isfinite(p.x()) && std::isfinite(p.y()) && std::isfinite(p.z());
}

}  // namespace deltavol::io::internal
