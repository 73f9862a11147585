// STL reader. Binary vs ASCII is decided by the size equation 84 + 50 * N == file size first
// (a binary file may begin with "solid", as SolidWorks and Magics write), then by the "solid"
// keyword. N is read as uint32 and the equation is evaluated in 64 bits, before any allocation.
#include <tbb/blocked_range.h>
#include <tbb/parallel_reduce.h>

#include <cmath>
#include <cstring>

#include "common/memory.h"
#include "io/formats.h"
#include "io/text_scanner.h"

namespace deltavol::io::internal {
namespace {

constexpr uint64_t kHeaderBytes = 84;
constexpr uint64_t kTriangleBytes = 50;

bool StartsWithSolid(std::string_view data) {
  size_t i = 0;
  while (i < data.size() && (IsSpace(data[i]) || data[i] == '\n')) ++i;
  return data.substr(i, 5) == "solid";
}

StatusOr<MeshReadResult> ParseBinaryStl(std::string_view data, const std::string& name,
                                        uint64_t count, const ReadSettings& settings) {
  if (count > settings.max_triangles) {
    return FormatError(name, "binary STL declares " + std::to_string(count) +
                                 " triangles, over the limit of " +
                                 std::to_string(settings.max_triangles));
  }
  MeshReadResult result;
  result.format = "stl-binary";
  result.is_soup = true;
  const uint64_t expected = kHeaderBytes + kTriangleBytes * count;
  if (data.size() > expected) {
    result.warnings.push_back(std::to_string(data.size() - expected) +
                              " trailing bytes after the last triangle were ignored");
  }
  TriangleMesh& mesh = result.mesh;
  ResizeLarge(&mesh.vertices, 3 * count);
  ResizeLarge(&mesh.faces, count);
  const char* base = data.data() + kHeaderBytes;
  // Parse in parallel; each block reports the first triangle with a non-finite coordinate.
  const uint64_t first_bad = tbb::parallel_reduce(
      tbb::blocked_range<uint64_t>(0, count, 1 << 14), count,
      [&](const tbb::blocked_range<uint64_t>& r, uint64_t bad) {
        for (uint64_t t = r.begin(); t != r.end(); ++t) {
          float f[9];
          std::memcpy(f, base + t * kTriangleBytes + 12, sizeof(f));  // skip the facet normal
          for (int k = 0; k < 3; ++k) {
            Vec3 p(f[3 * k], f[3 * k + 1], f[3 * k + 2]);
            if (bad == count && !IsFinite(p)) bad = t;
            mesh.vertices[3 * t + k] = p;
          }
          const int32_t v = static_cast<int32_t>(3 * t);
          mesh.faces[t] = Tri(v, v + 1, v + 2);
        }
        return bad;
      },
      [](uint64_t a, uint64_t b) { return a < b ? a : b; });
  if (first_bad != count) {
    return FormatError(name, "byte " + std::to_string(kHeaderBytes + first_bad * kTriangleBytes) +
                                 ": triangle " + std::to_string(first_bad) +
                                 " has a NaN or infinite coordinate");
  }
  return result;
}

StatusOr<MeshReadResult> ParseAsciiStl(std::string_view data, const std::string& name,
                                       const ReadSettings& settings) {
  MeshReadResult result;
  result.format = "stl-ascii";
  result.is_soup = true;
  TriangleMesh& mesh = result.mesh;
  TextScanner sc(data);
  auto err = [&](const std::string& msg) {
    return FormatError(name, "line " + std::to_string(sc.line()) + ": " + msg);
  };
  auto expect = [&](std::string_view word) -> Status {
    std::string_view tok = sc.NextToken();
    if (tok != word) {
      return err("expected '" + std::string(word) + "', found " +
                 (tok.empty() ? std::string("end of file") : "'" + std::string(tok) + "'"));
    }
    return OkStatus();
  };
  bool in_solid = false;
  for (uint64_t step = 1;; ++step) {
    DELTAVOL_RETURN_IF_ERROR(CheckCancel(settings, step));
    std::string_view tok = sc.NextToken();
    if (tok.empty()) break;
    if (tok == "solid") {
      // The solid's name runs to the end of the line.
      std::string_view rest;
      sc.NextLine(&rest);
      in_solid = true;
      continue;
    }
    if (tok == "endsolid") {
      std::string_view rest;
      sc.NextLine(&rest);
      in_solid = false;
      continue;
    }
    if (tok != "facet")
      return err("expected 'facet' or 'endsolid', found '" + std::string(tok) + "'");
    if (!in_solid) return err("'facet' outside of a 'solid' block");
    // "normal nx ny nz": the normal is recomputed from the vertices, so it is not parsed.
    DELTAVOL_RETURN_IF_ERROR(expect("normal"));
    for (int k = 0; k < 3; ++k) sc.NextToken();
    DELTAVOL_RETURN_IF_ERROR(expect("outer"));
    DELTAVOL_RETURN_IF_ERROR(expect("loop"));
    const size_t first = mesh.vertices.size();
    for (;;) {
      tok = sc.NextToken();
      if (tok == "endloop") break;
      if (tok != "vertex") {
        return err("expected 'vertex' or 'endloop', found " +
                   (tok.empty() ? std::string("end of file") : "'" + std::string(tok) + "'"));
      }
      Vec3 p;
      for (int k = 0; k < 3; ++k) {
        std::string_view num = sc.NextToken();
        if (!ParseDouble(num, &p[k])) return err("bad coordinate '" + std::string(num) + "'");
      }
      if (!IsFinite(p)) return err("NaN or infinite vertex coordinate");
      mesh.vertices.push_back(p);
    }
    const size_t n = mesh.vertices.size() - first;
    if (n < 3) return err("facet with " + std::to_string(n) + " vertices (need 3)");
    for (size_t k = 1; k + 1 < n; ++k) {  // fan-triangulate polygons some exporters write
      mesh.faces.emplace_back(static_cast<int32_t>(first), static_cast<int32_t>(first + k),
                              static_cast<int32_t>(first + k + 1));
    }
    if (mesh.faces.size() > settings.max_triangles) {
      return err("more than " + std::to_string(settings.max_triangles) + " triangles");
    }
    DELTAVOL_RETURN_IF_ERROR(expect("endfacet"));
  }
  if (in_solid) result.warnings.push_back("ASCII STL ends without 'endsolid'");
  if (mesh.faces.empty() && !StartsWithSolid(data)) return FormatError(name, "not an STL file");
  return result;
}

}  // namespace

StatusOr<MeshReadResult> ParseStl(std::string_view data, const std::string& name,
                                  const ReadSettings& settings) {
  const uint64_t size = data.size();
  if (size >= kHeaderBytes) {
    uint32_t count32;
    std::memcpy(&count32, data.data() + 80, 4);
    const uint64_t count = count32;  // unsigned: never a negative count (trimesh#1847)
    const uint64_t expected = kHeaderBytes + kTriangleBytes * count;
    if (expected == size) return ParseBinaryStl(data, name, count, settings);
    if (!StartsWithSolid(data)) {
      if (expected > size) {
        return FormatError(name, "binary STL header declares " + std::to_string(count) +
                                     " triangles (" + std::to_string(expected) +
                                     " bytes) but the file has " + std::to_string(size) +
                                     " bytes: truncated or corrupt");
      }
      return ParseBinaryStl(data, name, count, settings);  // trailing bytes: warned
    }
  } else if (!StartsWithSolid(data)) {
    return FormatError(name, "file of " + std::to_string(size) +
                                 " bytes is too short for a binary STL (84-byte header) and is "
                                 "not ASCII STL");
  }
  auto ascii = ParseAsciiStl(data, name, settings);
  if (!ascii.ok() && size >= kHeaderBytes && data.substr(0, 1024).find('\0') != data.npos) {
    // Binary content behind a "solid" header whose triangle count does not fit the size.
    uint32_t count32;
    std::memcpy(&count32, data.data() + 80, 4);
    return FormatError(name, "binary STL (header starts with 'solid') declares " +
                                 std::to_string(count32) + " triangles (" +
                                 std::to_string(kHeaderBytes + kTriangleBytes * count32) +
                                 " bytes) but the file has " + std::to_string(size) + " bytes");
  }
  return ascii;
}

}  // namespace deltavol::io::internal
