// Wavefront OBJ reader: `v` and `f` records; polygons are fan-triangulated; indices may be
// negative (relative to the vertices defined so far) and carry /vt/vn parts, which are ignored.
#include <vector>

#include "io/formats.h"
#include "io/text_scanner.h"

namespace deltavol::io::internal {

namespace {

Status LineError(const std::string& name, uint64_t line_no, const std::string& msg) {
  return FormatError(name, "line " + std::to_string(line_no) + ": " + msg);
}

// A `v` record (line `line_no`), appended to mesh.vertices.
Status ParseVertex(std::string_view line, uint64_t line_no, const std::string& name,
                   const ReadSettings& settings, TriangleMesh* mesh_out) {
  TriangleMesh& mesh = *mesh_out;
  auto err = [&](uint64_t, const std::string& msg) { return LineError(name, line_no, msg); };
  std::string_view fields[8];
  size_t total = 0;
  const size_t n = SplitFields(line, fields, 4, &total);
  Vec3 p;
  if (n < 4) return err(line_no, "vertex needs 3 coordinates");
  for (int k = 0; k < 3; ++k) {
    if (!ParseDouble(fields[k + 1], &p[k])) {
      return err(line_no, "bad coordinate '" + std::string(fields[k + 1]) + "'");
    }
  }
  if (!IsFinite(p)) return err(line_no, "NaN or infinite vertex coordinate");
  if (mesh.vertices.size() >= settings.max_points) {
    return err(line_no, "more than " + std::to_string(settings.max_points) + " vertices");
  }
  mesh.vertices.push_back(p);
  return OkStatus();
}

// An `f` record: fan-triangulated into mesh.faces (each face's line into face_line); relative
// indices resolved against the vertices so far.
Status ParseFace(std::string_view line, uint64_t line_no, const std::string& name,
                 const ReadSettings& settings, TriangleMesh* mesh_out,
                 std::vector<uint64_t>* face_line) {
  TriangleMesh& mesh = *mesh_out;
  auto err = [&](uint64_t, const std::string& msg) { return LineError(name, line_no, msg); };
  thread_local std::vector<int64_t> poly;  // reused: no allocation per face
  poly.clear();
  TextScanner fs(line.substr(2));
  for (std::string_view tok = fs.NextToken(); !tok.empty(); tok = fs.NextToken()) {
    const std::string_view idx_text = tok.substr(0, tok.find('/'));
    int64_t idx;
    if (!ParseInt64(idx_text, &idx) || idx == 0) {
      return err(line_no, "bad face index '" + std::string(tok) + "'");
    }
    if (idx < 0) {
      idx += static_cast<int64_t>(mesh.vertices.size()) + 1;
      if (idx < 1) {
        return err(line_no,
                   "relative index '" + std::string(tok) + "' points before the first vertex");
      }
    }
    poly.push_back(idx - 1);
  }
  if (poly.size() < 3) {
    return err(line_no, "face with " + std::to_string(poly.size()) + " vertices");
  }
  for (size_t k = 1; k + 1 < poly.size(); ++k) {
    for (int64_t v : {poly[0], poly[k], poly[k + 1]}) {
      if (v > INT32_MAX)
        return err(line_no, "vertex index " + std::to_string(v + 1) + " out of range");
    }
    mesh.faces.emplace_back(static_cast<int32_t>(poly[0]), static_cast<int32_t>(poly[k]),
                            static_cast<int32_t>(poly[k + 1]));
    face_line->push_back(line_no);
  }
  if (mesh.faces.size() > settings.max_triangles) {
    return err(line_no, "more than " + std::to_string(settings.max_triangles) + " triangles");
  }
  return OkStatus();
}

}  // namespace

StatusOr<MeshReadResult> ParseObj(std::string_view data, const std::string& name,
                                  const ReadSettings& settings) {
  MeshReadResult result;
  result.format = "obj";
  TriangleMesh& mesh = result.mesh;
  TextScanner sc(data);
  std::string_view line;
  // Positive indices are checked once all vertices are known (a face may not reference a later
  // vertex per the spec, but some exporters do); we keep the line of the first violation.
  std::vector<uint64_t> face_line;  // line of each face, for late index errors
  for (uint64_t step = 1; sc.NextLine(&line); ++step) {
    DELTAVOL_RETURN_IF_ERROR(CheckCancel(settings, step));
    size_t i = 0;
    while (i < line.size() && IsSpace(line[i])) ++i;
    if (i >= line.size() || line[i] == '#') continue;
    line.remove_prefix(i);
    if (line.size() >= 2 && line[0] == 'v' && IsSpace(line[1])) {
      DELTAVOL_RETURN_IF_ERROR(ParseVertex(line, sc.line(), name, settings, &mesh));
    } else if (line.size() >= 2 && line[0] == 'f' && IsSpace(line[1])) {
      DELTAVOL_RETURN_IF_ERROR(ParseFace(line, sc.line(), name, settings, &mesh, &face_line));
    }
    // Other records (vn, vt, g, o, s, usemtl, mtllib, l, p) do not affect the geometry.
  }
  const int64_t nv = static_cast<int64_t>(mesh.vertices.size());
  for (size_t f = 0; f < mesh.faces.size(); ++f) {
    for (int k = 0; k < 3; ++k) {
      if (mesh.faces[f][k] >= nv) {
        return LineError(name, face_line[f],
                         "vertex index " + std::to_string(mesh.faces[f][k] + 1) +
                             " out of range (the file has " + std::to_string(nv) + " vertices)");
      }
    }
  }
  if (mesh.vertices.empty()) return FormatError(name, "OBJ file has no vertices");
  return result;
}

}  // namespace deltavol::io::internal
