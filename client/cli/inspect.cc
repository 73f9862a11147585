// `deltavol inspect`: what was read, and how far the scan lies from the mesh before registration.
#include <spdlog/spdlog.h>

#include <chrono>
#include <cstdio>
#include <memory>
#include <string>

#include "cli/args.h"
#include "cli/commands.h"
#include "cli/inputs.h"
#include "common/json_writer.h"
#include "io/cloud_io.h"
#include "io/mesh_io.h"
#include "mesh/analysis.h"
#include "mesh/weld.h"
#include "spatial/closest_point_index.h"
#include "spatial/deviation.h"

namespace deltavol::cli {
namespace {

constexpr const char* kHelp = R"(Usage: deltavol inspect --mesh FILE [--scan FILE] [options]

Reads the reference mesh (STL, OBJ, PLY), welds it and prints its counts, bounding box, a units
guess, components, boundary / non-manifold / inconsistently oriented edges, watertightness,
volume and area. With --scan (PLY, PCD, XYZ/ASC/CSV/PTS/TXT) it also prints the point-to-mesh
deviation of the scan as it is (no registration): mean, RMS, percentiles and a signed histogram.
Distances are in mm; the sign is positive outside the part (meaningful for a watertight mesh).

Options:
  --mesh FILE              reference mesh (required)
  --scan FILE              point cloud to compare with the mesh
  --mesh-format FMT        stl | obj | ply (default: from extension, then content)
  --scan-format FMT        ply | pcd | xyz | asc | csv | pts | txt (default: as above)
  --json                   print one JSON document on stdout instead of text
  --weld-tolerance R       vertex merge distance as a fraction of the bbox diagonal (1e-6)
  --skip-invalid-points    drop NaN/Inf scan points instead of refusing the file
  --max-file-bytes N       refuse larger input files (4294967296)
  --max-points N           refuse scans / meshes with more points or vertices (100000000)
  --max-triangles N        refuse meshes with more triangles (50000000)

Exit codes: 0 success, 1 internal error, 2 bad arguments or bad input.
)";

double Since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

void WriteVec(JsonWriter& w, const char* key, const Vec3& v) { w.DoubleArray(key, v.data(), 3); }

struct ScanReport {
  io::CloudReadResult read;
  Aabb bbox;
  uint64_t without_closest = 0;
  spatial::DeviationStats dev;
  double query_seconds = 0;
};

void PrintText(const std::string& mesh_path, const io::MeshReadResult& read,
               const mesh::WeldResult& weld, const mesh::MeshSummary& s,
               const mesh::UnitsGuess& units, const ScanReport* scan, const std::string& scan_path,
               const std::vector<std::string>& warnings) {
  std::printf("mesh: %s (%s)\n", mesh_path.c_str(), read.format.c_str());
  std::printf("  read:        %llu triangles, %llu vertices%s\n",
              (unsigned long long)weld.input_faces, (unsigned long long)weld.input_vertices,
              read.is_soup ? " (triangle soup)" : "");
  std::printf(
      "  welded:      %llu vertices merged (tolerance %.3g mm), %llu degenerate and %llu "
      "duplicate triangles removed, %llu zero-area kept\n",
      (unsigned long long)weld.merged_vertices, weld.tolerance_mm,
      (unsigned long long)weld.degenerate_faces_removed,
      (unsigned long long)weld.duplicate_faces_removed, (unsigned long long)weld.zero_area_faces);
  std::printf("  mesh:        %llu triangles, %llu vertices, %llu edges\n",
              (unsigned long long)s.faces, (unsigned long long)s.vertices,
              (unsigned long long)s.edges);
  std::printf(
      "  bbox:        [%.4f %.4f %.4f] .. [%.4f %.4f %.4f] (size %.4f x %.4f x %.4f, "
      "diagonal %.4f)\n",
      s.bbox.min.x(), s.bbox.min.y(), s.bbox.min.z(), s.bbox.max.x(), s.bbox.max.y(),
      s.bbox.max.z(), s.bbox.extent().x(), s.bbox.extent().y(), s.bbox.extent().z(),
      s.bbox.diagonal());
  std::printf("  units guess: %s (%s)\n", units.unit.c_str(), units.reason.c_str());
  std::printf("  components:  %d\n", s.components);
  std::printf("  edges:       %llu boundary, %llu non-manifold, %llu inconsistently oriented\n",
              (unsigned long long)s.boundary_edges, (unsigned long long)s.non_manifold_edges,
              (unsigned long long)s.inconsistent_edges);
  std::printf("  watertight:  %s\n", s.watertight ? "yes" : "no");
  std::printf("  volume:      %.6g mm^3%s\n", s.signed_volume_mm3,
              s.watertight ? "" : " (not watertight: not meaningful)");
  std::printf("  area:        %.6g mm^2\n", s.area_mm2);
  if (scan) {
    const auto& d = scan->dev;
    std::printf("scan: %s (%s)\n", scan_path.c_str(), scan->read.format.c_str());
    std::printf("  points:      %zu", scan->read.cloud.size());
    if (scan->read.skipped_invalid) {
      std::printf(" (%llu invalid dropped)", (unsigned long long)scan->read.skipped_invalid);
    }
    std::printf("\n  bbox:        [%.4f %.4f %.4f] .. [%.4f %.4f %.4f]\n", scan->bbox.min.x(),
                scan->bbox.min.y(), scan->bbox.min.z(), scan->bbox.max.x(), scan->bbox.max.y(),
                scan->bbox.max.z());
    std::printf("deviation (scan as given, no registration; mm, + outside):\n");
    std::printf("  mean %.5f  stddev %.5f  rms %.5f  mean|d| %.5f  min %.5f  max %.5f\n", d.mean,
                d.stddev, d.rms, d.mean_abs, d.min, d.max);
    std::printf("  percentiles:");
    for (size_t i = 0; i < d.signed_percentiles.size(); ++i) {
      std::printf(" p%g=%.5f", spatial::kSignedPercentiles[i], d.signed_percentiles[i]);
    }
    std::printf("\n  |d|:        ");
    for (size_t i = 0; i < d.abs_percentiles.size(); ++i) {
      std::printf(" p%g=%.5f", spatial::kAbsPercentiles[i], d.abs_percentiles[i]);
    }
    std::printf("\n  histogram (%zu bins over +-%.5f mm; %llu below, %llu above):\n",
                d.histogram.size(), d.range, (unsigned long long)d.below,
                (unsigned long long)d.above);
    uint64_t peak = 1;
    for (uint64_t c : d.histogram) peak = std::max(peak, c);
    const double width = 2 * d.range / static_cast<double>(d.histogram.size());
    for (size_t b = 0; b < d.histogram.size(); ++b) {
      const int bar = static_cast<int>(50.0 * static_cast<double>(d.histogram[b]) / peak);
      std::printf("  %+10.5f .. %+10.5f %9llu %s\n", -d.range + b * width,
                  -d.range + (b + 1) * width, (unsigned long long)d.histogram[b],
                  std::string(bar, '#').c_str());
    }
    std::printf("  closest-point queries: %.3f s\n", scan->query_seconds);
  }
  for (const std::string& w : warnings) std::printf("warning: %s\n", w.c_str());
}

// The mesh as read, welded and analysed ("mesh").
void WriteMeshJson(JsonWriter& w, const std::string& mesh_path, const io::MeshReadResult& read,
                   const mesh::WeldResult& weld, const mesh::MeshSummary& s,
                   const mesh::UnitsGuess& units) {
  w.Key("mesh");
  w.BeginObject();
  w.Field("path", mesh_path);
  w.Field("format", read.format);
  w.Field("input_triangles", weld.input_faces);
  w.Field("input_vertices", weld.input_vertices);
  w.Field("weld_tolerance_mm", weld.tolerance_mm);
  w.Field("merged_vertices", weld.merged_vertices);
  w.Field("degenerate_triangles_removed", weld.degenerate_faces_removed);
  w.Field("duplicate_triangles_removed", weld.duplicate_faces_removed);
  w.Field("zero_area_triangles", weld.zero_area_faces);
  w.Field("triangles", s.faces);
  w.Field("vertices", s.vertices);
  w.Field("edges", s.edges);
  w.Key("bbox");
  w.BeginObject();
  WriteVec(w, "min", s.bbox.min);
  WriteVec(w, "max", s.bbox.max);
  w.Field("diagonal", s.bbox.diagonal());
  w.EndObject();
  w.Key("units_guess");
  w.BeginObject();
  w.Field("unit", units.unit);
  w.Field("reason", units.reason);
  w.EndObject();
  w.Field("components", static_cast<int64_t>(s.components));
  w.Field("boundary_edges", s.boundary_edges);
  w.Field("boundary_vertices", s.boundary_vertices);
  w.Field("non_manifold_edges", s.non_manifold_edges);
  w.Field("inconsistent_edges", s.inconsistent_edges);
  w.Field("watertight", s.watertight);
  w.Field("volume_mm3", s.signed_volume_mm3);
  w.Field("area_mm2", s.area_mm2);
  w.EndObject();
}

// The scan as read ("scan") and its deviation from the mesh before registration ("deviation").
void WriteScanJson(JsonWriter& w, const ScanReport& report, const std::string& scan_path) {
  const ScanReport* scan = &report;
  const auto& d = scan->dev;
  w.Key("scan");
  w.BeginObject();
  w.Field("path", scan_path);
  w.Field("format", scan->read.format);
  w.Field("points", static_cast<uint64_t>(scan->read.cloud.size()));
  w.Field("invalid_points_dropped", scan->read.skipped_invalid);
  w.Key("bbox");
  w.BeginObject();
  WriteVec(w, "min", scan->bbox.min);
  WriteVec(w, "max", scan->bbox.max);
  w.EndObject();
  w.EndObject();
  w.Key("deviation");
  w.BeginObject();
  w.Field("registered", false);
  w.Field("count", d.count);
  w.Field("mean_mm", d.mean);
  w.Field("stddev_mm", d.stddev);
  w.Field("rms_mm", d.rms);
  w.Field("mean_abs_mm", d.mean_abs);
  w.Field("min_mm", d.min);
  w.Field("max_mm", d.max);
  w.Key("percentiles_mm");
  w.BeginObject();
  for (size_t i = 0; i < d.signed_percentiles.size(); ++i) {
    w.Field("p" + std::to_string(static_cast<int>(spatial::kSignedPercentiles[i])),
            d.signed_percentiles[i]);
  }
  w.EndObject();
  w.Key("abs_percentiles_mm");
  w.BeginObject();
  for (size_t i = 0; i < d.abs_percentiles.size(); ++i) {
    w.Field("p" + std::to_string(static_cast<int>(spatial::kAbsPercentiles[i])),
            d.abs_percentiles[i]);
  }
  w.EndObject();
  w.Key("histogram");
  w.BeginObject();
  w.Field("range_mm", d.range);
  w.Field("below", d.below);
  w.Field("above", d.above);
  w.Key("counts");
  w.BeginArray();
  for (uint64_t c : d.histogram) w.Uint(c);
  w.EndArray();
  w.EndObject();
  w.Field("query_seconds", scan->query_seconds);
  w.EndObject();
}

void PrintJson(const std::string& mesh_path, const io::MeshReadResult& read,
               const mesh::WeldResult& weld, const mesh::MeshSummary& s,
               const mesh::UnitsGuess& units, const ScanReport* scan, const std::string& scan_path,
               const std::vector<std::string>& warnings) {
  JsonWriter w;
  w.BeginObject();
  w.Field("version", DELTAVOL_VERSION);
  WriteMeshJson(w, mesh_path, read, weld, s, units);
  if (scan) WriteScanJson(w, *scan, scan_path);
  w.Key("warnings");
  w.BeginArray();
  for (const std::string& m : warnings) w.String(m);
  w.EndArray();
  w.EndObject();
  std::printf("%s\n", w.str().c_str());
}

// Compares the sizes of mesh and scan: a ratio near 1000 or 25.4 means a unit mismatch.
void CheckUnitRatio(const Aabb& mesh_box, const Aabb& scan_box, std::vector<std::string>* out) {
  const double a = mesh_box.diagonal(), b = scan_box.diagonal();
  if (a <= 0 || b <= 0) return;
  const double r = b / a;
  const struct {
    double ratio;
    const char* what;
  } kCases[] = {{1000, "scan in um or mesh in m?"},     {1.0 / 1000, "scan in m or mesh in um?"},
                {25.4, "scan in mm and mesh in inch?"}, {1 / 25.4, "scan in inch and mesh in mm?"},
                {10, "scan in mm and mesh in cm?"},     {0.1, "scan in cm and mesh in mm?"}};
  for (const auto& c : kCases) {
    if (r > c.ratio * 0.8 && r < c.ratio * 1.25) {
      out->push_back("scan is " + std::to_string(r) + "x the size of the mesh: " + c.what);
    }
  }
}

}  // namespace

int RunInspect(const std::vector<std::string>& argv) {
  auto args = Args::Parse(argv, kInputValueFlags, Union(kInputBoolFlags, {"json", "help"}));
  if (!args.ok()) return Fail("inspect", args.status());
  if (args->Has("help")) {
    std::fputs(kHelp, stdout);
    return kExitOk;
  }
  auto rs = ReadSettingsFromArgs(*args);
  if (!rs.ok()) return Fail("inspect", rs.status());
  auto loaded = LoadMesh(*args, *rs);
  if (!loaded.ok()) return Fail("inspect", loaded.status());
  const std::string& mesh_path = loaded->path;
  const io::MeshReadResult* read = &loaded->read;
  const mesh::WeldResult* weld = &loaded->weld;
  std::vector<std::string> warnings = read->warnings;

  std::unique_ptr<ScanReport> scan;
  std::unique_ptr<spatial::ClosestPointIndex> index;
  mesh::MeshTopology own_topology;
  const mesh::MeshTopology* topo = nullptr;
  const auto scan_path = args->Get("scan");
  if (scan_path) {
    auto cloud = PrepareScanFromArgs(*args, *rs);
    if (!cloud.ok()) return Fail("inspect", cloud.status());
    auto built = spatial::ClosestPointIndex::Build(weld->mesh);
    if (!built.ok()) return Fail("inspect", built.status());
    index = std::move(built).value();
    topo = &index->topology();
    scan = std::make_unique<ScanReport>();
    scan->read = std::move(cloud->read);
    for (const std::string& w : scan->read.warnings) warnings.push_back(*scan_path + ": " + w);
    scan->bbox = ComputeAabb(scan->read.cloud.points);
    const auto t0 = std::chrono::steady_clock::now();
    const auto hits = index->QueryBatch(scan->read.cloud.points);
    scan->query_seconds = Since(t0);
    std::vector<double> sd(hits.size());
    for (size_t i = 0; i < hits.size(); ++i) sd[i] = hits[i].signed_distance;
    scan->dev = spatial::ComputeDeviation(sd);
  } else {
    own_topology = mesh::BuildTopology(weld->mesh);
    topo = &own_topology;
  }
  const mesh::MeshSummary summary = mesh::Summarize(weld->mesh, *topo);
  const mesh::UnitsGuess units = mesh::GuessUnits(summary.bbox.diagonal());
  if (!summary.watertight) {
    warnings.push_back("mesh is not watertight: volume and distance signs are not reliable");
  }
  if (scan) CheckUnitRatio(summary.bbox, scan->bbox, &warnings);
  if (args->Has("json")) {
    PrintJson(mesh_path, *read, *weld, summary, units, scan.get(), scan_path.value_or(""),
              warnings);
  } else {
    PrintText(mesh_path, *read, *weld, summary, units, scan.get(), scan_path.value_or(""),
              warnings);
  }
  return kExitOk;
}

}  // namespace deltavol::cli
