// PCD reader (PCL's format, v0.7 and earlier): DATA ascii and binary. binary_compressed (LZF) is
// refused with a clear message. Fields other than x, y, z are skipped.
#include <cstring>
#include <vector>

#include "common/memory.h"
#include "io/formats.h"
#include "io/text_scanner.h"

namespace deltavol::io::internal {
namespace {

struct PcdField {
  std::string name;
  uint64_t size = 4;
  char type = 'F';
  uint64_t count = 1;
  uint64_t offset = 0;  // byte offset inside a binary point record
};

double LoadPcdValue(const char* p, char type, uint64_t size) {
  switch (type) {
    case 'F':
      if (size == 4) {
        float v;
        std::memcpy(&v, p, 4);
        return v;
      }
      if (size == 8) {
        double v;
        std::memcpy(&v, p, 8);
        return v;
      }
      break;
    case 'I':
      if (size == 1) {
        int8_t v;
        std::memcpy(&v, p, 1);
        return v;
      }
      if (size == 2) {
        int16_t v;
        std::memcpy(&v, p, 2);
        return v;
      }
      if (size == 4) {
        int32_t v;
        std::memcpy(&v, p, 4);
        return v;
      }
      if (size == 8) {
        int64_t v;
        std::memcpy(&v, p, 8);
        return static_cast<double>(v);
      }
      break;
    case 'U':
      if (size == 1) {
        uint8_t v;
        std::memcpy(&v, p, 1);
        return v;
      }
      if (size == 2) {
        uint16_t v;
        std::memcpy(&v, p, 2);
        return v;
      }
      if (size == 4) {
        uint32_t v;
        std::memcpy(&v, p, 4);
        return v;
      }
      if (size == 8) {
        uint64_t v;
        std::memcpy(&v, p, 8);
        return static_cast<double>(v);
      }
      break;
  }
  return 0;
}

// A PCD header: the fields with their layout, the point count and the data kind.
struct PcdHeader {
  std::vector<PcdField> fields;
  std::vector<uint64_t> sizes, counts;
  std::vector<char> types;
  uint64_t width = 0, height = 1, points = 0;
  bool have_points = false;
  std::string data_kind;
  int xyz[3] = {-1, -1, -1};  // the x, y and z fields
  uint64_t record = 0;        // bytes per binary point
  uint64_t columns = 0;       // values per ascii line
};

// The header's lines, up to and including DATA (a keyword per line; a state machine over the
// keywords, so it stays one loop).
StatusOr<PcdHeader> ReadHeaderLines(TextScanner& sc, const std::string& name) {
  PcdHeader h;
  auto err = [&](const std::string& msg) {
    return FormatError(name, "PCD header line " + std::to_string(sc.line()) + ": " + msg);
  };
  std::string_view line;
  while (h.data_kind.empty() && sc.NextLine(&line)) {
    TextScanner ls(line);
    std::string_view key = ls.NextToken();
    if (key.empty() || key[0] == '#') continue;
    std::vector<std::string_view> vals;
    for (std::string_view t = ls.NextToken(); !t.empty(); t = ls.NextToken()) {
      if (vals.size() > 10000) return err("too many header values");
      vals.push_back(t);
    }
    auto parse_list = [&](std::vector<uint64_t>* out) -> Status {
      out->clear();
      for (auto v : vals) {
        uint64_t x;
        if (!ParseUint64(v, &x)) return err("bad number '" + std::string(v) + "'");
        out->push_back(x);
      }
      return OkStatus();
    };
    if (key == "VERSION" || key == "VIEWPOINT") continue;
    if (key == "FIELDS" || key == "COLUMNS") {
      h.fields.clear();
      for (auto v : vals) h.fields.push_back(PcdField{std::string(v)});
    } else if (key == "SIZE") {
      DELTAVOL_RETURN_IF_ERROR(parse_list(&h.sizes));
    } else if (key == "COUNT") {
      DELTAVOL_RETURN_IF_ERROR(parse_list(&h.counts));
    } else if (key == "TYPE") {
      h.types.clear();
      for (auto v : vals) {
        if (v.size() != 1 || (v[0] != 'F' && v[0] != 'I' && v[0] != 'U')) {
          return err("bad TYPE '" + std::string(v) + "' (expected F, I or U)");
        }
        h.types.push_back(v[0]);
      }
    } else if (key == "WIDTH" || key == "HEIGHT" || key == "POINTS") {
      uint64_t x;
      if (vals.size() != 1 || !ParseUint64(vals[0], &x)) return err("bad " + std::string(key));
      if (key == "WIDTH")
        h.width = x;
      else if (key == "HEIGHT")
        h.height = x;
      else {
        h.points = x;
        h.have_points = true;
      }
    } else if (key == "DATA") {
      if (vals.size() != 1) return err("DATA needs one of ascii, binary, binary_compressed");
      h.data_kind = std::string(vals[0]);
    } else {
      return err("unknown header keyword '" + std::string(key) + "'");
    }
  }
  return h;
}

// The header's consistency (lengths, a lying POINTS, the point limit) and each field's layout.
Status CheckHeader(const std::string& name, const ReadSettings& settings, PcdHeader* hp) {
  PcdHeader& h = *hp;
  if (h.data_kind.empty())
    return FormatError(name, "PCD header has no DATA line (truncated file?)");
  if (h.fields.empty()) return FormatError(name, "PCD header has no FIELDS line");
  if (h.sizes.size() != h.fields.size() || h.types.size() != h.fields.size()) {
    return FormatError(name, "PCD header: FIELDS, SIZE and TYPE have different lengths");
  }
  if (h.counts.empty()) h.counts.assign(h.fields.size(), 1);
  if (h.counts.size() != h.fields.size()) {
    return FormatError(name, "PCD header: COUNT length differs from FIELDS");
  }
  if (h.height != 0 && h.width > UINT64_MAX / h.height)
    return FormatError(name, "WIDTH*HEIGHT overflows");
  if (!h.have_points) {
    h.points = h.width * h.height;
  } else if (h.width != 0 && h.height != 0 && h.points != h.width * h.height) {
    return FormatError(name, "PCD header: POINTS " + std::to_string(h.points) +
                                 " disagrees with WIDTH x HEIGHT = " +
                                 std::to_string(h.width * h.height) + " (lying header)");
  }
  if (h.points > settings.max_points) {
    return FormatError(name, "PCD header declares " + std::to_string(h.points) +
                                 " points, over the limit of " +
                                 std::to_string(settings.max_points));
  }
  for (size_t i = 0; i < h.fields.size(); ++i) {
    PcdField& f = h.fields[i];
    f.size = h.sizes[i];
    f.type = h.types[i];
    f.count = h.counts[i];
    if (f.size != 1 && f.size != 2 && f.size != 4 && f.size != 8) {
      return FormatError(
          name, "PCD field '" + f.name + "' has unsupported SIZE " + std::to_string(f.size));
    }
    if (f.type == 'F' && f.size < 4) {
      return FormatError(
          name, "PCD field '" + f.name + "' is a float of " + std::to_string(f.size) + " bytes");
    }
    if (f.count > 1'000'000) return FormatError(name, "PCD field '" + f.name + "' COUNT too large");
    f.offset = h.record;
    h.record += f.size * f.count;
    h.columns += f.count;
    for (int k = 0; k < 3; ++k) {
      if (f.name == std::string(1, "xyz"[k]) && f.count == 1) h.xyz[k] = static_cast<int>(i);
    }
  }
  if (h.xyz[0] < 0 || h.xyz[1] < 0 || h.xyz[2] < 0) {
    return FormatError(name, "PCD file lacks x, y and z fields");
  }
  return OkStatus();
}

// Where the points go: finite ones kept, others dropped (with skip_invalid_points) or refused.
struct PointSink {
  const std::string& name;
  const ReadSettings& settings;
  CloudReadResult& result;
  template <typename Where>
  Status Keep(const Vec3& p, uint64_t index, Where where) {
    if (!IsFinite(p)) {
      if (!settings.skip_invalid_points) {
        return FormatError(name, where() + ": point " + std::to_string(index) +
                                     " has a NaN or infinite coordinate (organised PCD clouds "
                                     "mark missing pixels so; enable skip_invalid_points / "
                                     "--skip-invalid-points to drop them)");
      }
      ++result.skipped_invalid;
      return OkStatus();
    }
    result.cloud.points.push_back(p);
    return OkStatus();
  }
};

Status ReadBinaryBody(std::string_view data, size_t body, const PcdHeader& h,
                      const std::string& name, const ReadSettings& settings, PointSink* sink) {
  CloudReadResult& result = sink->result;
  std::vector<Vec3>& pts = result.cloud.points;
  const uint64_t points = h.points, record = h.record;
  result.format = "pcd-binary";
  const uint64_t avail = data.size() - body;
  if (record == 0 || points > avail / record) {
    return FormatError(name, "PCD header declares " + std::to_string(points) + " points of " +
                                 std::to_string(record) + " bytes, but only " +
                                 std::to_string(avail) + " bytes follow: truncated or lying file");
  }
  if (avail - points * record >= record) {
    return FormatError(name, "PCD header declares " + std::to_string(points) + " points of " +
                                 std::to_string(record) + " bytes, but " + std::to_string(avail) +
                                 " bytes follow (" + std::to_string(avail / record) +
                                 " points' worth): lying header, the rest would be dropped");
  }
  ReserveLarge(&pts, points);
  const char* base = data.data() + body;
  for (uint64_t i = 0; i < points; ++i) {
    DELTAVOL_RETURN_IF_ERROR(CheckCancel(settings, i + 1));
    const char* r = base + i * record;
    Vec3 p;
    for (int k = 0; k < 3; ++k) {
      const PcdField& f = h.fields[h.xyz[k]];
      p[k] = LoadPcdValue(r + f.offset, f.type, f.size);
    }
    DELTAVOL_RETURN_IF_ERROR(
        sink->Keep(p, i, [&] { return "byte " + std::to_string(body + i * record); }));
  }
  return OkStatus();
}

Status ReadAsciiBody(std::string_view data, size_t body, const PcdHeader& h,
                     const std::string& name, const ReadSettings& settings, TextScanner* scp,
                     PointSink* sink) {
  TextScanner& sc = *scp;
  CloudReadResult& result = sink->result;
  std::vector<Vec3>& pts = result.cloud.points;
  const uint64_t points = h.points, columns = h.columns;
  std::string_view line;
  result.format = "pcd-ascii";
  const uint64_t avail = data.size() - body + 1;
  if (points > avail / (2 * columns)) {
    return FormatError(name, "PCD header declares " + std::to_string(points) +
                                 " points but the file is too short to hold them");
  }
  pts.reserve(points);
  // Column index of x, y, z among all values of a line.
  uint64_t col[3];
  for (int k = 0; k < 3; ++k) {
    col[k] = 0;
    for (int i = 0; i < h.xyz[k]; ++i) col[k] += h.fields[i].count;
  }
  uint64_t i = 0;
  for (uint64_t step = 1; i < points && sc.NextLine(&line); ++step) {
    DELTAVOL_RETURN_IF_ERROR(CheckCancel(settings, step));
    TextScanner ls(line);
    std::string_view tok = ls.NextToken();
    if (tok.empty()) continue;
    Vec3 p;
    int found = 0;
    for (uint64_t c = 0; !tok.empty(); ++c, tok = ls.NextToken()) {
      for (int k = 0; k < 3; ++k) {
        if (c == col[k]) {
          if (!ParseDouble(tok, &p[k])) {
            return FormatError(name, "line " + std::to_string(sc.line()) + ": bad number '" +
                                         std::string(tok) + "'");
          }
          ++found;
        }
      }
    }
    if (found != 3) {
      return FormatError(name, "line " + std::to_string(sc.line()) + ": expected " +
                                   std::to_string(columns) + " values");
    }
    DELTAVOL_RETURN_IF_ERROR(sink->Keep(p, i, [&] { return "line " + std::to_string(sc.line()); }));
    ++i;
  }
  if (i < points) {
    return FormatError(name, "PCD header declares " + std::to_string(points) +
                                 " points but the file ends after " + std::to_string(i));
  }
  while (sc.NextLine(&line)) {  // more points than declared: not silently dropped
    TextScanner ls(line);
    if (!ls.NextToken().empty()) {
      return FormatError(name, "line " + std::to_string(sc.line()) + ": data after the " +
                                   std::to_string(points) +
                                   " points the header declares (lying header)");
    }
  }
  return OkStatus();
}

}  // namespace

StatusOr<CloudReadResult> ParsePcd(std::string_view data, const std::string& name,
                                   const ReadSettings& settings) {
  TextScanner sc(data);
  DELTAVOL_ASSIGN_OR_RETURN(PcdHeader h, ReadHeaderLines(sc, name));
  DELTAVOL_RETURN_IF_ERROR(CheckHeader(name, settings, &h));
  CloudReadResult result;
  const size_t body = sc.offset();
  PointSink sink{name, settings, result};
  if (h.data_kind == "binary") {
    DELTAVOL_RETURN_IF_ERROR(ReadBinaryBody(data, body, h, name, settings, &sink));
  } else if (h.data_kind == "ascii") {
    DELTAVOL_RETURN_IF_ERROR(ReadAsciiBody(data, body, h, name, settings, &sc, &sink));
  } else if (h.data_kind == "binary_compressed") {
    return FormatError(name,
                       "PCD 'binary_compressed' (LZF) data is not supported; re-save as "
                       "binary or ascii (pcl_convert_pcd_ascii_binary)");
  } else {
    return FormatError(name, "unknown PCD DATA kind '" + h.data_kind + "'");
  }
  if (result.skipped_invalid > 0) {
    result.warnings.push_back(std::to_string(result.skipped_invalid) +
                              " points with NaN/Inf coordinates dropped");
  }
  return result;
}

}  // namespace deltavol::io::internal
