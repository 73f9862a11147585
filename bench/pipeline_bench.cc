// Delta-volume construction (pipeline stages 3-6: damaged points, segments, offset, volume) on a
// generated dented cylinder scan of 267,496 points, the size of the paper's cylinder case (0.143 s
// on an 8-core i9-9900K). Outliers are removed and the scan is mapped into the CAD frame with the
// true pose first (untimed), so only stages 3-6 are timed, with 1 thread and with all threads, in
// the same run. JSON on stdout.
#include <tbb/info.h>
#include <tbb/task_arena.h>

#include <chrono>
#include <cstdio>

#include "bench_support.h"
#include "common/json_writer.h"
#include "mesh/normals.h"
#include "mesh/submesh.h"
#include "mesh/weld.h"
#include "offset/least_squares_offset.h"
#include "offset/mesh_offset.h"
#include "preprocess/outlier_removal.h"
#include "registration/icp.h"
#include "segmentation/segmentation.h"
#include "spatial/closest_point_index.h"
#include "synth/synth.h"
#include "volume/delta_volume.h"

using namespace deltavol;

namespace {

struct StageTimes {
  double segmentation = 0, offset_volume = 0, total = 0, volume = 0;
};

StageTimes RunStages(const spatial::ClosestPointIndex& index, const std::vector<Vec3>& pts,
                     bool paper) {
  using Clock = std::chrono::steady_clock;
  const auto t0 = Clock::now();
  auto seg = segmentation::Segment(index, pts, {});
  const auto t1 = Clock::now();
  const auto normals = mesh::VertexNormals(index.mesh(), index.topology());
  StageTimes t;
  for (const auto& reg : seg->regions) {
    const auto sub = mesh::ExtractSubmesh(index.mesh(), reg.faces);
    std::vector<Vec3> n(sub.parent_vertex.size()), p(reg.points.size());
    for (size_t v = 0; v < n.size(); ++v) n[v] = normals[sub.parent_vertex[v]];
    for (size_t i = 0; i < p.size(); ++i) p[i] = pts[reg.points[i]];
    auto off =
        paper ? offset::OffsetSegment(sub, n, p, {}) : offset::LeastSquaresOffset(sub, n, p, {});
    t.volume += volume::BuildDeltaVolume(sub, *off, {}).volume_mm3;
  }
  const auto t2 = Clock::now();
  t.segmentation = std::chrono::duration<double>(t1 - t0).count();
  t.offset_volume = std::chrono::duration<double>(t2 - t1).count();
  t.total = std::chrono::duration<double>(t2 - t0).count();
  return t;
}

}  // namespace

int main() {
  synth::SynthSettings s;
  s.part = synth::Part::kCylinder;
  s.size_mm = 40;
  s.max_edge_mm = 0.5;
  s.spacing_mm = 0.12;
  s.seed = 3;
  auto c = synth::Generate(s);
  if (!c.ok()) {
    std::fprintf(stderr, "%s\n", c.status().ToString().c_str());
    return 1;
  }
  const size_t kPaperPoints = 267496;
  // Stage 1 (outlier removal) is not part of "delta volume construction": run it untimed.
  const auto outliers = preprocess::RemoveRadiusOutliers(c->scan.points, {});
  std::vector<Vec3> scan;
  for (size_t i = 0; i < c->scan.points.size(); ++i) {
    if (outliers->keep[i]) scan.push_back(c->scan.points[i]);
  }
  if (scan.size() < kPaperPoints) {
    std::fprintf(stderr, "generated only %zu points\n", scan.size());
    return 1;
  }
  scan.resize(kPaperPoints);  // the generator shuffles: a uniform subset
  const auto pts = registration::TransformPoints(c->T_mesh_scan, scan);
  const TriangleMesh mesh = mesh::WeldMesh(c->ref)->mesh;
  auto index = std::move(spatial::ClosestPointIndex::Build(mesh)).value();

  JsonWriter w;
  w.BeginObject();
  w.Field("benchmark", "delta_volume_stages_3_to_6");
  w.Field("points", static_cast<uint64_t>(pts.size()));
  w.Field("mesh_triangles", static_cast<uint64_t>(mesh.faces.size()));
  w.Field("paper_seconds_8_cores", 0.143);
  double truth = 0;
  for (const auto& d : c->dents) truth += d.volume_vs_ref_mm3;
  w.Field("true_volume_mm3", truth);
  w.Key("runs");
  w.BeginArray();
  for (bool paper : {false, true}) {
    for (int threads : {1, static_cast<int>(tbb::info::default_concurrency())}) {
      tbb::task_arena arena(threads);
      StageTimes best;
      best.total = 1e30;
      for (int rep = 0; rep < 5; ++rep) {
        StageTimes t;
        arena.execute([&] { t = RunStages(*index, pts, paper); });
        if (t.total < best.total) best = t;
      }
      w.BeginObject();
      w.Field("offset", paper ? "paper" : "least_squares");
      w.Field("threads", static_cast<int64_t>(threads));
      w.Field("segmentation_s", best.segmentation);
      w.Field("offset_and_volume_s", best.offset_volume);
      w.Field("total_s", best.total);
      w.Field("vs_paper", 0.143 / best.total);
      w.Field("volume_mm3", best.volume);
      w.EndObject();
    }
  }
  w.EndArray();
  w.EndObject();
  std::printf("%s\n", w.str().c_str());
  return 0;
}
