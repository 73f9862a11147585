// The scan construction (volume/scan_shell.h) on the case: a 22 x 16 x 5 mm machined
// pocket with vertical walls in a plate, scanned at 0.15 mm ray spacing (deltavol synth: 10
// stations, 0.02 mm noise, no outliers, the true pose), 2 threads. Prints JSON: the construction's
// median time, its stages' sizes, the volume against the closed form, peak RSS, and the ratio to
// a baseline run in the same process: one closest-point batch over the same points.
#include <sys/resource.h>
#include <tbb/task_arena.h>

#include <cstdio>

#include "bench_support.h"
#include "common/json_writer.h"
#include "preprocess/outlier_removal.h"
#include "registration/icp.h"
#include "spatial/closest_point_index.h"
#include "synth/synth.h"
#include "volume/scan_shell.h"

using namespace deltavol;

int main(int argc, char** argv) {
  const int threads = argc > 1 ? std::atoi(argv[1]) : 2;
  synth::SynthSettings s;
  s.part = synth::Part::kBox;
  s.damage = synth::Damage::kPocket;
  s.dent_depth_mm = 5;
  s.spacing_mm = 0.15;
  s.stations = 10;
  s.outlier_share = 0;
  s.max_angle_deg = 0;
  s.max_translation_mm = 0;
  auto c = synth::Generate(s);
  if (!c.ok()) return std::fprintf(stderr, "%s\n", c.status().ToString().c_str()), 1;
  const std::vector<Vec3> pts = registration::TransformPoints(c->T_mesh_scan, c->scan.points);
  auto index = spatial::ClosestPointIndex::Build(c->ref);
  if (!index.ok()) return 1;
  tbb::task_arena arena(threads);
  volume::ScanShellInput in;
  std::vector<Vec3> seeds;
  std::vector<spatial::ClosestPoint> hits;
  double baseline = 0, construction = 0;
  StatusOr<volume::ScanShellResult> r = InternalError("not run");
  arena.execute([&] {
    hits = (*index)->QueryBatch(pts);
    for (size_t i = 0; i < pts.size(); ++i) {
      if (hits[i].signed_distance < -0.12) {
        seeds.push_back(pts[i]);
        in.box.Extend(pts[i]);
      }
    }
    in.seeds = seeds;
    // As the pipeline does (pipeline.cc FinishRegions): the damaged points' median area spacing.
    in.spacing_mm = std::max(preprocess::MedianSpacing(pts), preprocess::MedianAreaSpacing(seeds));
    in.noise_sigma_mm = 0.02;
    in.min_depth_mm = 0.12;
    std::vector<double> base, cons;
    for (int rep = 0; rep < 5; ++rep) {  // interleaved: a burst of load hits both
      base.push_back(bench::Seconds([&] { hits = (*index)->QueryBatch(pts); }));
      cons.push_back(bench::Seconds([&] { r = volume::BuildScanShells(**index, pts, in, {}); }));
    }
    baseline = bench::Median(base);
    construction = bench::Median(cons);
  });
  if (!r.ok() || r->shells.empty()) return std::fprintf(stderr, "no shell\n"), 1;
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  const double truth = c->pockets[0].volume_mm3;
  JsonWriter w;
  w.BeginObject();
  w.Field("case", "pocket 22 x 16 x 5 mm, vertical walls, 0.15 mm ray spacing, 10 stations");
  w.Field("threads", static_cast<int64_t>(threads));
  w.Field("scan_points", static_cast<uint64_t>(pts.size()));
  w.Field("points_in_box", r->points_in_box);
  w.Field("voxel_mm", r->voxel_mm);
  w.Field("grid_nodes", r->grid_nodes);
  w.Field("shell_triangles", static_cast<uint64_t>(r->shells[0].volume.shell.faces.size()));
  w.Field("construction_s", construction);
  w.Field("baseline_closest_points_s", baseline);
  w.Field("ratio_to_baseline", construction / baseline);
  w.Field("volume_mm3", r->shells[0].volume.volume_mm3);
  w.Field("truth_mm3", truth);
  w.Field("error_percent", 100 * (r->shells[0].volume.volume_mm3 / truth - 1));
  w.Field("unseen_area_mm2", r->shells[0].unseen_area_mm2);
  w.Field("peak_rss_mb", static_cast<double>(ru.ru_maxrss) / 1024);
  w.Key("last_run_stages_s");
  w.BeginObject();
  for (const auto& [stage, t] : r->timings_s) w.Field(stage.c_str(), t);
  w.EndObject();
  w.EndObject();
  std::puts(w.str().c_str());
  return 0;
}
