// Writers for meshes (STL binary/ASCII, PLY) and point clouds (PLY with optional per-point scalar
// and RGB). Files are written atomically (temp file + fsync + rename), so a crash or a full disk
// never leaves a truncated output in place. Coordinates are written as float32 (STL has no other
// type; PLY follows for compatibility), in mm, in whatever frame the caller's data is in.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "common/geometry.h"
#include "common/status.h"

namespace deltavol::io {

// Serialisers (bytes in memory). Binary STL stores the face normal computed from the vertices.
std::string EncodeStlBinary(const TriangleMesh& mesh, const std::string& header = "deltavol");
std::string EncodeStlAscii(const TriangleMesh& mesh, const std::string& solid_name = "deltavol");
std::string EncodePlyMesh(const TriangleMesh& mesh);  // binary little endian

struct PointCloudAttributes {
  // Optional, one value per point when non-empty (e.g. signed distance in mm).
  std::vector<double> scalar;
  std::string scalar_name = "scalar";
  // Optional, one colour per point when non-empty.
  std::vector<std::array<uint8_t, 3>> rgb;
};
// INVALID_ARGUMENT if an attribute's length differs from the number of points.
StatusOr<std::string> EncodePlyPoints(const PointCloud& cloud,
                                      const PointCloudAttributes& attributes = {});

Status WriteStlBinary(const std::string& path, const TriangleMesh& mesh);
Status WriteStlAscii(const std::string& path, const TriangleMesh& mesh);
Status WritePlyMesh(const std::string& path, const TriangleMesh& mesh);
Status WritePlyPoints(const std::string& path, const PointCloud& cloud,
                      const PointCloudAttributes& attributes = {});

}  // namespace deltavol::io
