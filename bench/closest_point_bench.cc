// Closest-point throughput: ClosestPointIndex (Morton-sorted queries and faces, radius seeding,
// float pre-rejection) against the naive loop Open3D's RaycastingScene runs (naive_closest.h),
// and against Open3D itself when python3-open3d is installed, with ablations of each lever.
// Same mesh, same points, same run; JSON on stdout. deltavol_vs_naive is the median over
// interleaved pairs of runs.
//
//   closest_point_bench [--queries N] [--reps R] [--sizes 10000,100000,1000000] [--no-open3d]
#include <tbb/info.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>

#include "bench_support.h"
#include "common/json_writer.h"
#include "io/writers.h"
#include "naive_closest.h"
#include "spatial/closest_point_index.h"

namespace {

using namespace deltavol;

struct Open3dResult {
  bool ran = false;
  double build_s = 0, query_s = 0;
  std::string version, error;
};

double JsonNumber(const std::string& text, const std::string& key) {
  const size_t at = text.find("\"" + key + "\":");
  if (at == std::string::npos) return -1;
  return std::atof(text.c_str() + at + key.size() + 3);
}

Open3dResult RunOpen3d(const TriangleMesh& mesh, const std::vector<Vec3>& q, int reps) {
  Open3dResult r;
  if (std::system("/usr/bin/python3 -c 'import open3d' >/dev/null 2>&1") != 0) {
    r.error = "python3-open3d not installed";
    return r;
  }
  const std::string dir = bench::ScratchDir();
  const std::string mesh_path = dir + "/mesh.ply", q_path = dir + "/queries.f32",
                    out_path = dir + "/open3d.json";
  if (!io::WritePlyMesh(mesh_path, mesh).ok()) {
    r.error = "cannot write mesh";
    return r;
  }
  {
    std::ofstream f(q_path, std::ios::binary);
    for (const Vec3& p : q) {
      const float v[3] = {float(p.x()), float(p.y()), float(p.z())};
      f.write(reinterpret_cast<const char*>(v), sizeof(v));
    }
  }
  const std::string cmd = std::string("/usr/bin/python3 ") + DELTAVOL_OPEN3D_SCRIPT + " " +
                          mesh_path + " " + q_path + " " + std::to_string(reps) + " > " + out_path +
                          " 2>/dev/null";
  if (std::system(cmd.c_str()) != 0) {
    r.error = "open3d script failed";
    return r;
  }
  std::ifstream in(out_path);
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string text = ss.str();
  r.ran = true;
  r.build_s = JsonNumber(text, "build_s");
  r.query_s = JsonNumber(text, "query_s");
  const size_t v = text.find("\"open3d_version\": \"");
  if (v != std::string::npos) r.version = text.substr(v + 19, text.find('"', v + 19) - v - 19);
  return r;
}

std::unique_ptr<spatial::ClosestPointIndex> Build(const TriangleMesh& m, bool compact) {
  spatial::IndexSettings s;
  s.compact = compact;
  auto r = spatial::ClosestPointIndex::Build(m, s);
  if (!r.ok()) {
    std::fprintf(stderr, "%s\n", r.status().ToString().c_str());
    std::exit(1);
  }
  return std::move(r).value();
}

}  // namespace

int main(int argc, char** argv) {
  size_t n_queries = 500'000;
  int reps = 3;
  bool open3d = true;
  std::vector<size_t> sizes = {10'000, 100'000, 1'000'000};
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--queries" && i + 1 < argc)
      n_queries = std::stoul(argv[++i]);
    else if (a == "--reps" && i + 1 < argc)
      reps = std::stoi(argv[++i]);
    else if (a == "--no-open3d")
      open3d = false;
    else if (a == "--sizes" && i + 1 < argc) {
      sizes.clear();
      std::stringstream ss(argv[++i]);
      for (std::string t; std::getline(ss, t, ',');) sizes.push_back(std::stoul(t));
    } else {
      std::fprintf(stderr, "usage: %s [--queries N] [--reps R] [--sizes a,b,c] [--no-open3d]\n",
                   argv[0]);
      return 2;
    }
  }
  JsonWriter w;
  w.BeginObject();
  w.Field("benchmark", "closest_point");
  w.Field("threads", static_cast<int64_t>(tbb::info::default_concurrency()));
  w.Field("queries", static_cast<uint64_t>(n_queries));
  w.Field("query_model",
          "shuffled scan-like points: on the surface + N(0, 0.05 mm) along the "
          "normal, 2 % uniform outliers in the bounding box");
  w.Field("reps", static_cast<int64_t>(reps));
  w.Key("cases");
  w.BeginArray();
  for (size_t target : sizes) {
    const TriangleMesh mesh = bench::RibbedTorus(target);
    const auto q = bench::ScanLikeQueries(mesh, n_queries, 0.05, 0.02, 7);
    const bench::NaiveClosest naive(mesh);
    auto index = Build(mesh, /*compact=*/false);  // the default layout
    auto compact = Build(mesh, /*compact=*/true);
    std::vector<double> naive_d;
    std::vector<int32_t> naive_f;
    std::vector<spatial::ClosestPoint> ours;
    // The first batch builds the neighbourhood lists it needs (on demand): timed on its own.
    const double first_batch_s = bench::Seconds([&] { index->QueryBatch(q, {}, &ours); });
    const size_t built_first = index->neighbourhoods_built();
    // Interleaved repetitions (naive, ours, naive, ours, ...): a burst of load from another tenant
    // of the machine then hits both sides of a pair; the ratio is the median of the pairs'.
    std::vector<double> naive_s, ours_s, pair_ratio;
    for (int r = 0; r < reps; ++r) {
      naive_s.push_back(bench::Seconds([&] { naive.Query(q, &naive_d, &naive_f); }));
      ours_s.push_back(bench::Seconds([&] { index->QueryBatch(q, {}, &ours); }));
      pair_ratio.push_back(naive_s.back() / ours_s.back());
    }
    const double t_naive = bench::Median(naive_s), t_ours = bench::Median(ours_s);
    size_t mismatches = 0;
    for (size_t i = 0; i < q.size(); ++i) mismatches += naive_d[i] != ours[i].distance();
    // Ablations: each lever of the default switched off.
    std::vector<spatial::ClosestPoint> scratch;
    spatial::QuerySettings unsorted;
    unsorted.sort_queries = false;
    spatial::QuerySettings unseeded;
    unseeded.seed_radius = false;
    const double t_unsorted =
        bench::MedianSeconds(reps, [&] { index->QueryBatch(q, unsorted, &scratch); });
    const double t_unseeded =
        bench::MedianSeconds(reps, [&] { index->QueryBatch(q, unseeded, &scratch); });
    const double t_compact =
        bench::MedianSeconds(reps, [&] { compact->QueryBatch(q, {}, &scratch); });
    Open3dResult o3d;
    if (open3d) o3d = RunOpen3d(mesh, q, reps);

    w.BeginObject();
    w.Field("triangles", static_cast<uint64_t>(mesh.faces.size()));
    w.Key("build");
    w.BeginObject();
    w.Field("naive_scene_s", naive.build_seconds());
    w.Field("robust_bvh_s", index->stats().bvh_seconds);
    w.Field("compact_bvh_s", compact->stats().bvh_seconds);
    w.Field("index_total_s", index->stats().build_seconds);
    w.Field("first_batch_s", first_batch_s);
    w.Field("neighbourhoods_built_by_first_batch", static_cast<uint64_t>(built_first));
    w.Field("robust_bvh_bytes_per_triangle", double(index->stats().bvh_bytes) / mesh.faces.size());
    w.Field("compact_bvh_bytes_per_triangle",
            double(compact->stats().bvh_bytes) / mesh.faces.size());
    w.Field("index_arrays_bytes_per_triangle",
            double(index->stats().index_bytes) / mesh.faces.size());
    w.EndObject();
    w.Key("queries_per_s");
    w.BeginObject();
    w.Field("naive_loop", n_queries / t_naive);
    w.Field("deltavol_default", n_queries / t_ours);
    w.Field("deltavol_first_batch", n_queries / first_batch_s);
    w.Field("deltavol_unsorted", n_queries / t_unsorted);
    w.Field("deltavol_unseeded", n_queries / t_unseeded);
    w.Field("deltavol_compact_bvh", n_queries / t_compact);
    if (o3d.ran) w.Field("open3d", n_queries / o3d.query_s);
    w.EndObject();
    w.Key("ratios");
    w.BeginObject();
    w.Field("deltavol_vs_naive", bench::Median(pair_ratio));
    if (o3d.ran) w.Field("deltavol_vs_open3d", o3d.query_s / t_ours);
    w.EndObject();
    w.Field("distance_mismatches_vs_naive", static_cast<uint64_t>(mismatches));
    w.Key("open3d");
    w.BeginObject();
    w.Field("ran", o3d.ran);
    if (o3d.ran) {
      w.Field("version", o3d.version);
      w.Field("build_s", o3d.build_s);
      w.Field("query_s", o3d.query_s);
    } else {
      w.Field("reason", o3d.error.empty() ? std::string("disabled") : o3d.error);
    }
    w.EndObject();
    w.EndObject();
  }
  w.EndArray();
  w.EndObject();
  std::printf("%s\n", w.str().c_str());
  return 0;
}
