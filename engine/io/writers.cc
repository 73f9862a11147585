#include "io/writers.h"

#include <cstdio>
#include <cstring>

#include "io/file_buffer.h"

namespace deltavol::io {
namespace {

void PutFloat(std::string* out, double v) {
  const float f = static_cast<float>(v);
  out->append(reinterpret_cast<const char*>(&f), 4);
}

void PutInt32(std::string* out, int32_t v) { out->append(reinterpret_cast<const char*>(&v), 4); }

Vec3 FaceNormal(const TriangleMesh& m, const Tri& f) {
  const Vec3 n = (m.vertices[f[1]] - m.vertices[f[0]]).cross(m.vertices[f[2]] - m.vertices[f[0]]);
  const double len = n.norm();
  return len > 0 ? Vec3(n / len) : Vec3::Zero();
}

}  // namespace

std::string EncodeStlBinary(const TriangleMesh& mesh, const std::string& header) {
  std::string out;
  out.reserve(84 + 50 * mesh.faces.size());
  std::string h = header.substr(0, 80);
  // A binary header must not start with "solid": some readers would take it for ASCII.
  if (h.rfind("solid", 0) == 0) h[0] = 'S';
  h.resize(80, ' ');
  out += h;
  const uint32_t n = static_cast<uint32_t>(mesh.faces.size());
  out.append(reinterpret_cast<const char*>(&n), 4);
  for (const Tri& f : mesh.faces) {
    const Vec3 nrm = FaceNormal(mesh, f);
    for (int k = 0; k < 3; ++k) PutFloat(&out, nrm[k]);
    for (int c = 0; c < 3; ++c) {
      for (int k = 0; k < 3; ++k) PutFloat(&out, mesh.vertices[f[c]][k]);
    }
    out.append(2, '\0');
  }
  return out;
}

std::string EncodeStlAscii(const TriangleMesh& mesh, const std::string& solid_name) {
  std::string out = "solid " + solid_name + "\n";
  char buf[160];
  for (const Tri& f : mesh.faces) {
    const Vec3 n = FaceNormal(mesh, f);
    std::snprintf(buf, sizeof(buf), "  facet normal %.9g %.9g %.9g\n    outer loop\n", n.x(), n.y(),
                  n.z());
    out += buf;
    for (int c = 0; c < 3; ++c) {
      const Vec3& p = mesh.vertices[f[c]];
      std::snprintf(buf, sizeof(buf), "      vertex %.9g %.9g %.9g\n", p.x(), p.y(), p.z());
      out += buf;
    }
    out += "    endloop\n  endfacet\n";
  }
  out += "endsolid " + solid_name + "\n";
  return out;
}

std::string EncodePlyMesh(const TriangleMesh& mesh) {
  std::string out = "ply\nformat binary_little_endian 1.0\ncomment deltavol\nelement vertex " +
                    std::to_string(mesh.vertices.size()) +
                    "\nproperty float x\nproperty float y\nproperty float z\nelement face " +
                    std::to_string(mesh.faces.size()) +
                    "\nproperty list uchar int vertex_indices\nend_header\n";
  out.reserve(out.size() + 12 * mesh.vertices.size() + 13 * mesh.faces.size());
  for (const Vec3& p : mesh.vertices) {
    for (int k = 0; k < 3; ++k) PutFloat(&out, p[k]);
  }
  for (const Tri& f : mesh.faces) {
    out.push_back(3);
    for (int k = 0; k < 3; ++k) PutInt32(&out, f[k]);
  }
  return out;
}

StatusOr<std::string> EncodePlyPoints(const PointCloud& cloud,
                                      const PointCloudAttributes& attributes) {
  const size_t n = cloud.points.size();
  const bool has_scalar = !attributes.scalar.empty();
  const bool has_rgb = !attributes.rgb.empty();
  if (has_scalar && attributes.scalar.size() != n) {
    return InvalidArgumentError("scalar attribute has " + std::to_string(attributes.scalar.size()) +
                                " values for " + std::to_string(n) + " points");
  }
  if (has_rgb && attributes.rgb.size() != n) {
    return InvalidArgumentError("rgb attribute has " + std::to_string(attributes.rgb.size()) +
                                " values for " + std::to_string(n) + " points");
  }
  std::string out = "ply\nformat binary_little_endian 1.0\ncomment deltavol\nelement vertex " +
                    std::to_string(n) + "\nproperty float x\nproperty float y\nproperty float z\n";
  if (has_scalar) out += "property float " + attributes.scalar_name + "\n";
  if (has_rgb) out += "property uchar red\nproperty uchar green\nproperty uchar blue\n";
  out += "end_header\n";
  out.reserve(out.size() + n * (12 + (has_scalar ? 4 : 0) + (has_rgb ? 3 : 0)));
  for (size_t i = 0; i < n; ++i) {
    for (int k = 0; k < 3; ++k) PutFloat(&out, cloud.points[i][k]);
    if (has_scalar) PutFloat(&out, attributes.scalar[i]);
    if (has_rgb) out.append(reinterpret_cast<const char*>(attributes.rgb[i].data()), 3);
  }
  return out;
}

Status WriteStlBinary(const std::string& path, const TriangleMesh& mesh) {
  return WriteFileAtomic(path, EncodeStlBinary(mesh));
}

Status WriteStlAscii(const std::string& path, const TriangleMesh& mesh) {
  return WriteFileAtomic(path, EncodeStlAscii(mesh));
}

Status WritePlyMesh(const std::string& path, const TriangleMesh& mesh) {
  return WriteFileAtomic(path, EncodePlyMesh(mesh));
}

Status WritePlyPoints(const std::string& path, const PointCloud& cloud,
                      const PointCloudAttributes& attributes) {
  DELTAVOL_ASSIGN_OR_RETURN(std::string bytes, EncodePlyPoints(cloud, attributes));
  return WriteFileAtomic(path, bytes);
}

}  // namespace deltavol::io
