// PLY reader (ascii, binary_little_endian, binary_big_endian; any scalar and list types).
// Every element count is checked against the bytes left in the file and against the settings'
// limits before anything is allocated (python-plyfile#90: a ~100-byte header must never cause a
// multi-GB allocation).
#include <tbb/blocked_range.h>
#include <tbb/parallel_reduce.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <vector>

#include "common/memory.h"
#include "io/formats.h"
#include "io/text_scanner.h"

namespace deltavol::io::internal {
namespace {

enum class PlyType { kInt8, kUint8, kInt16, kUint16, kInt32, kUint32, kFloat32, kFloat64 };
enum class PlyFormat { kAscii, kBinaryLe, kBinaryBe };

struct PlyProperty {
  std::string name;
  PlyType type = PlyType::kFloat32;  // item type for lists
  bool is_list = false;
  PlyType count_type = PlyType::kUint8;
};

struct PlyElement {
  std::string name;
  uint64_t count = 0;
  std::vector<PlyProperty> props;
};

struct PlyHeader {
  PlyFormat format = PlyFormat::kAscii;
  std::vector<PlyElement> elements;
  size_t data_offset = 0;
  uint64_t data_line = 1;  // line number where ASCII data starts
};

bool ParseType(std::string_view s, PlyType* t) {
  static const struct {
    const char* name;
    PlyType type;
  } kTypes[] = {
      {"char", PlyType::kInt8},      {"int8", PlyType::kInt8},       {"uchar", PlyType::kUint8},
      {"uint8", PlyType::kUint8},    {"short", PlyType::kInt16},     {"int16", PlyType::kInt16},
      {"ushort", PlyType::kUint16},  {"uint16", PlyType::kUint16},   {"int", PlyType::kInt32},
      {"int32", PlyType::kInt32},    {"uint", PlyType::kUint32},     {"uint32", PlyType::kUint32},
      {"float", PlyType::kFloat32},  {"float32", PlyType::kFloat32}, {"double", PlyType::kFloat64},
      {"float64", PlyType::kFloat64}};
  for (const auto& e : kTypes) {
    if (s == e.name) {
      *t = e.type;
      return true;
    }
  }
  return false;
}

size_t TypeSize(PlyType t) {
  switch (t) {
    case PlyType::kInt8:
    case PlyType::kUint8:
      return 1;
    case PlyType::kInt16:
    case PlyType::kUint16:
      return 2;
    case PlyType::kInt32:
    case PlyType::kUint32:
    case PlyType::kFloat32:
      return 4;
    case PlyType::kFloat64:
      return 8;
  }
  return 1;
}

bool IsIntegral(PlyType t) { return t != PlyType::kFloat32 && t != PlyType::kFloat64; }

template <typename T>
T LoadAs(const char* p, bool swap) {
  T v;
  std::memcpy(&v, p, sizeof(T));
  if (swap && sizeof(T) > 1) {
    char b[sizeof(T)];
    std::memcpy(b, &v, sizeof(T));
    for (size_t i = 0; i < sizeof(T) / 2; ++i) std::swap(b[i], b[sizeof(T) - 1 - i]);
    std::memcpy(&v, b, sizeof(T));
  }
  return v;
}

double LoadScalar(const char* p, PlyType t, bool swap) {
  switch (t) {
    case PlyType::kInt8:
      return LoadAs<int8_t>(p, swap);
    case PlyType::kUint8:
      return LoadAs<uint8_t>(p, swap);
    case PlyType::kInt16:
      return LoadAs<int16_t>(p, swap);
    case PlyType::kUint16:
      return LoadAs<uint16_t>(p, swap);
    case PlyType::kInt32:
      return LoadAs<int32_t>(p, swap);
    case PlyType::kUint32:
      return LoadAs<uint32_t>(p, swap);
    case PlyType::kFloat32:
      return LoadAs<float>(p, swap);
    case PlyType::kFloat64:
      return LoadAs<double>(p, swap);
  }
  return 0;
}

StatusOr<PlyHeader> ParseHeader(std::string_view data, const std::string& name) {
  PlyHeader h;
  TextScanner sc(data);
  std::string_view line;
  auto err = [&](const std::string& msg) {
    return FormatError(name, "PLY header line " + std::to_string(sc.line()) + ": " + msg);
  };
  if (!sc.NextLine(&line) || line != "ply")
    return FormatError(name, "not a PLY file (no 'ply' magic)");
  bool have_format = false, ended = false;
  while (sc.NextLine(&line)) {
    std::string_view f[6];
    size_t total = 0;
    TextScanner ls(line);
    size_t n = 0;
    for (std::string_view t = ls.NextToken(); !t.empty(); t = ls.NextToken(), ++total) {
      if (n < 6) f[n++] = t;
    }
    if (n == 0) continue;
    if (f[0] == "comment" || f[0] == "obj_info") continue;
    if (f[0] == "end_header") {
      ended = true;
      break;
    }
    if (f[0] == "format") {
      if (n < 2) return err("format line without a format");
      if (f[1] == "ascii")
        h.format = PlyFormat::kAscii;
      else if (f[1] == "binary_little_endian")
        h.format = PlyFormat::kBinaryLe;
      else if (f[1] == "binary_big_endian")
        h.format = PlyFormat::kBinaryBe;
      else
        return err("unknown format '" + std::string(f[1]) + "'");
      have_format = true;
    } else if (f[0] == "element") {
      PlyElement e;
      if (n != 3 || !ParseUint64(f[2], &e.count)) return err("expected 'element <name> <count>'");
      e.name = std::string(f[1]);
      for (const PlyElement& o : h.elements) {
        // Which of two 'vertex' elements would be the points is anyone's guess.
        if (o.name == e.name) return err("element '" + e.name + "' declared twice");
      }
      h.elements.push_back(std::move(e));
    } else if (f[0] == "property") {
      if (h.elements.empty()) return err("property before any element");
      PlyProperty p;
      if (n >= 2 && f[1] == "list") {
        if (n != 5 || !ParseType(f[2], &p.count_type) || !ParseType(f[3], &p.type) ||
            !IsIntegral(p.count_type)) {
          return err("expected 'property list <int type> <type> <name>'");
        }
        p.is_list = true;
        p.name = std::string(f[4]);
      } else {
        if (n != 3 || !ParseType(f[1], &p.type)) return err("expected 'property <type> <name>'");
        p.name = std::string(f[2]);
      }
      h.elements.back().props.push_back(std::move(p));
    } else {
      return err("unknown header keyword '" + std::string(f[0]) + "'");
    }
  }
  if (!ended) return FormatError(name, "PLY header has no 'end_header' (truncated file?)");
  if (!have_format) return FormatError(name, "PLY header has no 'format' line");
  h.data_offset = sc.offset();
  h.data_line = sc.line() + 1;
  return h;
}

// Reads element data sequentially, either from binary bytes or from ASCII tokens.
class PlyData {
 public:
  PlyData(std::string_view data, const PlyHeader& h, const std::string& name)
      : data_(data),
        name_(name),
        format_(h.format),
        pos_(h.data_offset),
        text_(data.substr(h.data_offset)),
        line_base_(h.data_line - 1) {}

  bool binary() const { return format_ != PlyFormat::kAscii; }
  bool swap() const {
    const bool big = format_ == PlyFormat::kBinaryBe;
    return big != (std::endian::native == std::endian::big);
  }
  size_t remaining() const { return binary() ? data_.size() - pos_ : text_.remaining(); }
  size_t pos() const { return pos_; }
  const char* ptr() const { return data_.data() + pos_; }
  void Advance(size_t n) { pos_ += n; }

  Status Error(const std::string& what) const {
    if (binary()) return FormatError(name_, "byte " + std::to_string(pos_) + ": " + what);
    return FormatError(name_, "line " + std::to_string(line_base_ + text_.line()) + ": " + what);
  }

  // Reads one scalar of type t.
  Status Read(PlyType t, double* v) {
    if (binary()) {
      const size_t n = TypeSize(t);
      if (data_.size() - pos_ < n) return Error("unexpected end of file (truncated PLY data)");
      *v = LoadScalar(data_.data() + pos_, t, swap());
      pos_ += n;
      return OkStatus();
    }
    std::string_view tok = text_.NextToken();
    if (tok.empty()) return Error("unexpected end of file (truncated PLY data)");
    if (!ParseDouble(tok, v)) return Error("bad number '" + std::string(tok) + "'");
    return OkStatus();
  }

 private:
  std::string_view data_;
  const std::string& name_;
  PlyFormat format_;
  size_t pos_;
  TextScanner text_;
  uint64_t line_base_;
};

// Smallest number of bytes one instance of `e` can occupy, for the pre-allocation size check.
uint64_t MinInstanceBytes(const PlyElement& e, bool binary) {
  uint64_t bytes = 0;
  for (const PlyProperty& p : e.props) {
    if (binary)
      bytes += TypeSize(p.is_list ? p.count_type : p.type);
    else
      bytes += 2;  // one digit and one separator
  }
  return bytes;
}

Status CheckCount(const PlyElement& e, const PlyData& d, uint64_t limit, const char* what,
                  const std::string& name) {
  if (e.count > limit) {
    return FormatError(name, "PLY header declares " + std::to_string(e.count) + " " + what +
                                 ", over the limit of " + std::to_string(limit));
  }
  const uint64_t min_bytes = MinInstanceBytes(e, d.binary());
  // ASCII: the last token needs no separator, hence the +1.
  const uint64_t avail = d.remaining() + (d.binary() ? 0 : 1);
  if (min_bytes > 0 && e.count > avail / min_bytes) {
    return FormatError(name, "PLY header declares " + std::to_string(e.count) + " '" + e.name +
                                 "' elements needing at least " +
                                 std::to_string(e.count * min_bytes) + " bytes, but only " +
                                 std::to_string(d.remaining()) +
                                 " bytes follow the header: truncated or lying file");
  }
  return OkStatus();
}

// Skips (or reads via `sink`) every instance of element `e`.
// sink(instance, property index, values, count) is called per property.
template <typename Sink>
Status ReadElement(PlyData& d, const PlyElement& e, const ReadSettings& settings, Sink&& sink) {
  if (e.props.empty()) return OkStatus();  // its instances occupy no bytes, whatever the count
  std::vector<double> list;
  for (uint64_t i = 0; i < e.count; ++i) {
    DELTAVOL_RETURN_IF_ERROR(CheckCancel(settings, i + 1));
    for (size_t pi = 0; pi < e.props.size(); ++pi) {
      const PlyProperty& p = e.props[pi];
      if (!p.is_list) {
        double v;
        DELTAVOL_RETURN_IF_ERROR(d.Read(p.type, &v));
        DELTAVOL_RETURN_IF_ERROR(sink(i, pi, &v, 1));
        continue;
      }
      double count;
      DELTAVOL_RETURN_IF_ERROR(d.Read(p.count_type, &count));
      // ASCII counts are parsed as numbers: NaN, 2.5 or 4e55 are no lengths (4e55 overflowed the
      // conversion below; found by fuzz_mesh_ply).
      if (!(count >= 0) || count != std::floor(count) || count > 0x1p53) {
        return d.Error("bad list length in element '" + e.name + "'");
      }
      const uint64_t n = static_cast<uint64_t>(count);
      const uint64_t item = d.binary() ? TypeSize(p.type) : 2;
      if (n > (d.remaining() + (d.binary() ? 0 : 1)) / item) {
        return d.Error("list of " + std::to_string(n) + " items runs past the end of the file");
      }
      list.resize(n);
      for (uint64_t k = 0; k < n; ++k) DELTAVOL_RETURN_IF_ERROR(d.Read(p.type, &list[k]));
      DELTAVOL_RETURN_IF_ERROR(sink(i, pi, list.data(), n));
    }
  }
  return OkStatus();
}

// Vertex positions. Binary elements made only of scalars take a parallel fixed-stride path.
Status ReadVertices(PlyData& d, const PlyElement& e, const ReadSettings& settings,
                    std::vector<Vec3>* out, uint64_t* skipped) {
  int xyz[3] = {-1, -1, -1};
  bool all_scalar = true;
  for (size_t i = 0; i < e.props.size(); ++i) {
    const std::string& n = e.props[i].name;
    if (n == "x" && !e.props[i].is_list) xyz[0] = static_cast<int>(i);
    if (n == "y" && !e.props[i].is_list) xyz[1] = static_cast<int>(i);
    if (n == "z" && !e.props[i].is_list) xyz[2] = static_cast<int>(i);
    all_scalar &= !e.props[i].is_list;
  }
  if (xyz[0] < 0 || xyz[1] < 0 || xyz[2] < 0) {
    return d.Error("element 'vertex' lacks scalar x, y and z properties");
  }
  ResizeLarge(out, e.count);
  uint64_t first_bad = e.count;
  if (d.binary() && all_scalar) {
    size_t offset[3], stride = 0;
    for (size_t i = 0; i < e.props.size(); ++i) {
      for (int k = 0; k < 3; ++k) {
        if (xyz[k] == static_cast<int>(i)) offset[k] = stride;
      }
      stride += TypeSize(e.props[i].type);
    }
    const PlyType tx = e.props[xyz[0]].type, ty = e.props[xyz[1]].type, tz = e.props[xyz[2]].type;
    const char* base = d.ptr();
    const bool swap = d.swap();
    first_bad = tbb::parallel_reduce(
        tbb::blocked_range<uint64_t>(0, e.count, 1 << 15), e.count,
        [&](const tbb::blocked_range<uint64_t>& r, uint64_t bad) {
          for (uint64_t i = r.begin(); i != r.end(); ++i) {
            const char* p = base + i * stride;
            Vec3 v(LoadScalar(p + offset[0], tx, swap), LoadScalar(p + offset[1], ty, swap),
                   LoadScalar(p + offset[2], tz, swap));
            if (bad == e.count && !IsFinite(v)) bad = i;
            (*out)[i] = v;
          }
          return bad;
        },
        [](uint64_t a, uint64_t b) { return a < b ? a : b; });
    if (first_bad != e.count && !settings.skip_invalid_points) {
      d.Advance(first_bad * stride);
      return d.Error("vertex " + std::to_string(first_bad) + " has a NaN or infinite coordinate");
    }
    d.Advance(e.count * stride);
  } else {
    Status st = ReadElement(d, e, settings, [&](uint64_t i, size_t pi, const double* v, uint64_t) {
      for (int k = 0; k < 3; ++k) {
        if (xyz[k] == static_cast<int>(pi)) (*out)[i][k] = *v;
      }
      if (pi + 1 == e.props.size() && !IsFinite((*out)[i])) {  // vertex i complete
        if (!settings.skip_invalid_points) {
          return d.Error("vertex " + std::to_string(i) + " has a NaN or infinite coordinate");
        }
        first_bad = std::min(first_bad, i);
      }
      return OkStatus();
    });
    DELTAVOL_RETURN_IF_ERROR(st);
  }
  if (first_bad != e.count) {  // skip_invalid_points: compact
    size_t w = 0;
    for (size_t i = 0; i < out->size(); ++i) {
      if (IsFinite((*out)[i])) (*out)[w++] = (*out)[i];
    }
    *skipped = out->size() - w;
    out->resize(w);
  }
  return OkStatus();
}

const char* FormatName(PlyFormat f) {
  switch (f) {
    case PlyFormat::kAscii:
      return "ply-ascii";
    case PlyFormat::kBinaryLe:
      return "ply-binary-le";
    case PlyFormat::kBinaryBe:
      return "ply-binary-be";
  }
  return "ply";
}

struct PlyContents {
  std::vector<Vec3> vertices;
  std::vector<Tri> faces;
  std::string format;
  uint64_t skipped = 0;
  Warnings warnings;
};

StatusOr<PlyContents> ParsePly(std::string_view data, const std::string& name,
                               const ReadSettings& settings, bool want_faces) {
  DELTAVOL_ASSIGN_OR_RETURN(PlyHeader h, ParseHeader(data, name));
  PlyContents out;
  out.format = FormatName(h.format);
  PlyData d(data, h, name);
  const PlyElement* vertex = nullptr;
  for (const PlyElement& e : h.elements) {
    if (e.name == "vertex") vertex = &e;
  }
  if (!vertex) return FormatError(name, "PLY file has no 'vertex' element");
  uint64_t degenerate_polys = 0;
  for (const PlyElement& e : h.elements) {
    if (&e == vertex) {
      DELTAVOL_RETURN_IF_ERROR(CheckCount(e, d, settings.max_points, "vertices", name));
      DELTAVOL_RETURN_IF_ERROR(ReadVertices(d, e, settings, &out.vertices, &out.skipped));
      continue;
    }
    if (!want_faces && &e > vertex) break;  // clouds: nothing after the vertices matters
    const bool is_face = e.name == "face";
    DELTAVOL_RETURN_IF_ERROR(
        CheckCount(e, d, is_face ? settings.max_triangles : UINT64_MAX, "faces", name));
    if (!is_face || !want_faces) {
      DELTAVOL_RETURN_IF_ERROR(ReadElement(
          d, e, settings, [](uint64_t, size_t, const double*, uint64_t) { return OkStatus(); }));
      continue;
    }
    int list_prop = -1;
    for (size_t i = 0; i < e.props.size(); ++i) {
      if (e.props[i].is_list &&
          (e.props[i].name == "vertex_indices" || e.props[i].name == "vertex_index")) {
        list_prop = static_cast<int>(i);
      }
    }
    if (list_prop < 0) return d.Error("element 'face' has no vertex_indices list");
    ReserveLarge(&out.faces, e.count);
    const double nv = static_cast<double>(vertex->count);
    Status st =
        ReadElement(d, e, settings, [&](uint64_t i, size_t pi, const double* v, uint64_t n) {
          if (static_cast<int>(pi) != list_prop) return OkStatus();
          for (uint64_t k = 0; k < n; ++k) {
            if (!(v[k] >= 0 && v[k] < nv) ||
                v[k] != static_cast<double>(static_cast<int64_t>(v[k]))) {
              // The index as written: converting 3.8e24 to an integer was undefined behaviour
              // (found by fuzz_mesh_ply).
              char index[32];
              std::snprintf(index, sizeof index, "%.15g", v[k]);
              return d.Error("face " + std::to_string(i) + " references vertex " + index +
                             " (the file has " + std::to_string(vertex->count) + " vertices)");
            }
          }
          if (n < 3) {
            ++degenerate_polys;
            return OkStatus();
          }
          for (uint64_t k = 1; k + 1 < n; ++k) {
            out.faces.emplace_back(static_cast<int32_t>(v[0]), static_cast<int32_t>(v[k]),
                                   static_cast<int32_t>(v[k + 1]));
          }
          if (out.faces.size() > settings.max_triangles) {
            return d.Error("more than " + std::to_string(settings.max_triangles) + " triangles");
          }
          return OkStatus();
        });
    DELTAVOL_RETURN_IF_ERROR(st);
  }
  if (degenerate_polys > 0) {
    out.warnings.push_back(std::to_string(degenerate_polys) +
                           " faces with fewer than 3 vertices were skipped");
  }
  if (d.binary() && d.remaining() > 0 && want_faces) {
    out.warnings.push_back(std::to_string(d.remaining()) + " bytes after the last element ignored");
  }
  return out;
}

}  // namespace

StatusOr<MeshReadResult> ParsePlyMesh(std::string_view data, const std::string& name,
                                      const ReadSettings& settings) {
  ReadSettings strict = settings;
  strict.skip_invalid_points = false;  // dropping mesh vertices would break face indices
  DELTAVOL_ASSIGN_OR_RETURN(PlyContents c, ParsePly(data, name, strict, /*want_faces=*/true));
  MeshReadResult r;
  r.format = c.format;
  r.mesh.vertices = std::move(c.vertices);
  r.mesh.faces = std::move(c.faces);
  r.warnings = std::move(c.warnings);
  if (r.mesh.faces.empty())
    return FormatError(name, "PLY file has no faces (is it a point cloud?)");
  return r;
}

StatusOr<CloudReadResult> ParsePlyCloud(std::string_view data, const std::string& name,
                                        const ReadSettings& settings) {
  DELTAVOL_ASSIGN_OR_RETURN(PlyContents c, ParsePly(data, name, settings, /*want_faces=*/false));
  CloudReadResult r;
  r.format = c.format;
  r.cloud.points = std::move(c.vertices);
  r.skipped_invalid = c.skipped;
  r.warnings = std::move(c.warnings);
  if (c.skipped > 0) {
    r.warnings.push_back(std::to_string(c.skipped) + " points with NaN/Inf coordinates dropped");
  }
  return r;
}

}  // namespace deltavol::io::internal
