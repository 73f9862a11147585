// The whole job as a user runs it (issue 19): `deltavol synth` makes each case's files, then
// `deltavol run` reads them, registers from an unknown pose, builds every region and writes its
// outputs, in a process of its own, so that its wall time and peak RSS are the user's. In the
// same run, on the same files, Open3D's bare steps (bench/open3d_job.py: read, radius outlier
// removal with deltavol's radius, BVH, closest points, 50 point-to-plane ICP iterations) when
// python3-open3d is installed. JSON on stdout: per case the stages and sub-stages from the job's
// report.json, peak RSS, the ratio to Open3D, and the growth exponent of time against points
// over the size series (least squares on log-log).
//
// usage: job_bench [--sizes 0.1,0.3,1,3] [--triangles 10,100,1000] [--kinds] [--no-open3d] [--keep]
//   --sizes: million points of the size series (a dented 80 mm cylinder, 25k triangles)
//   --triangles: thousand triangles of the triangle series (the same cylinder, ~1M points)
//   --kinds: also the kinds of case the issue measured (cavity in a plate, two dents on a
//            cylinder, a chip off a coarse box's corner, a dented 1M-triangle sphere)
#include <fcntl.h>
#include <spawn.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <tbb/info.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <sstream>
#include <string>
#include <string_view>
#include <vector>

#include "bench_support.h"
#include "common/json_value.h"
#include "common/json_writer.h"

extern char** environ;

using namespace deltavol;

namespace {

struct Proc {
  int status = -1;
  double seconds = 0;
  double peak_mib = 0;
};

// Runs argv[0] with argv (no shell), stdout/stderr to `log`; wall time and the child's peak RSS.
Proc Run(const std::vector<std::string>& args, const std::string& log) {
  std::vector<char*> argv;
  for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_adddup2(&fa, 1, 2);
  Proc p;
  pid_t pid;
  const double t = bench::Seconds([&] {
    if (posix_spawn(&pid, argv[0], &fa, nullptr, argv.data(), environ) != 0) return;
    struct rusage ru;
    int status = 0;
    if (wait4(pid, &status, 0, &ru) == pid) {
      p.status = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
      p.peak_mib = ru.ru_maxrss / 1024.0;  // KiB on Linux
    }
  });
  posix_spawn_file_actions_destroy(&fa);
  p.seconds = t;
  return p;
}

std::string Slurp(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

struct Case {
  std::string name;
  std::vector<std::string> synth;  // deltavol synth options
  bool series = false;             // in the size series
};

// A number at a path of keys, NaN when missing.
double Num(const JsonValue& v, std::initializer_list<std::string_view> keys) {
  const JsonValue* x = v.Path(keys);
  return x && x->is_number() ? x->as_number() : std::nan("");
}

// Every numeric member of the object at `key`, as one JSON object.
void Numbers(const JsonValue& v, std::string_view key, JsonWriter* w) {
  w->Key(std::string(key));
  w->BeginObject();
  if (const JsonValue* o = v.Find(key)) {
    for (const auto& [k, x] : o->members()) {
      if (x.is_number()) w->Field(k, x.as_number());
    }
  }
  w->EndObject();
}

std::vector<double> ParseList(const char* s) {
  std::vector<double> v;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ',')) v.push_back(std::atof(item.c_str()));
  return v;
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<double> sizes = {0.1, 0.3, 1, 3}, triangles;
  bool kinds = false, open3d = true, keep = false;
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--sizes") && i + 1 < argc)
      sizes = ParseList(argv[++i]);
    else if (!std::strcmp(argv[i], "--triangles") && i + 1 < argc)
      triangles = ParseList(argv[++i]);
    else if (!std::strcmp(argv[i], "--kinds"))
      kinds = true;
    else if (!std::strcmp(argv[i], "--no-open3d"))
      open3d = false;
    else if (!std::strcmp(argv[i], "--keep"))
      keep = true;
    else {
      std::fprintf(stderr,
                   "usage: job_bench [--sizes 0.1,0.3,1,3] [--triangles 10,100,1000] [--kinds] "
                   "[--no-open3d] [--keep]\n");
      return 2;
    }
  }
  const bool have_open3d =
      open3d && std::system("/usr/bin/python3 -c 'import open3d' >/dev/null 2>&1") == 0;
  const std::string bin = DELTAVOL_BIN;
  std::vector<Case> cases;
  // The size series: the 80 mm cylinder (2 mm edges, 25k triangles, two dents 64 mm
  // apart) with about M million points: spacing 0.1333 sqrt(4.87 / M) mm (10 stations of this
  // generator gave 4.87M points at 0.1333 mm; the JSON has the points made).
  auto spacing_for = [](double m) { return 0.1333 * std::sqrt(4.87 / m); };
  for (double m : sizes) {
    char spacing[32], name[64];
    std::snprintf(spacing, sizeof spacing, "%.4f", spacing_for(m));
    std::snprintf(name, sizeof name, "cylinder-%.2gM-points", m);
    cases.push_back({name,
                     {"--part", "cylinder", "--size-mm", "80", "--max-edge-mm", "2", "--dents", "2",
                      "--seed", "7", "--spacing-mm", spacing},
                     true});
  }
  // The triangle series: the same cylinder at about 1M points with about T thousand triangles
  // (edges of 2 sqrt(25 / T) mm).
  for (double t : triangles) {
    char edge[32], spacing[32], name[64];
    std::snprintf(edge, sizeof edge, "%.4f", 2 * std::sqrt(25.1 / t));
    std::snprintf(spacing, sizeof spacing, "%.4f", spacing_for(1));
    std::snprintf(name, sizeof name, "cylinder-%gk-triangles", t);
    cases.push_back({name,
                     {"--part", "cylinder", "--size-mm", "80", "--max-edge-mm", edge, "--dents",
                      "2", "--seed", "7", "--spacing-mm", spacing},
                     false});
  }
  if (kinds) {
    cases.push_back({"plate-cavity",
                     {"--part",
                      "plate",
                      "--size-mm",
                      "60",
                      "--thickness-mm",
                      "8",
                      "--damage",
                      "pocket",
                      "--pocket-length-mm",
                      "22",
                      "--pocket-width-mm",
                      "16",
                      "--corner-radius-mm",
                      "3",
                      "--dent-depth-mm",
                      "5",
                      "--spacing-mm",
                      "0.15",
                      "--seed",
                      "3"}});
    cases.push_back(
        {"cylinder-two-dents",
         {"--part", "cylinder", "--dents", "2", "--spacing-mm", "0.12", "--seed", "5"}});
    cases.push_back({"coarse-box-corner-chip",
                     {"--part", "box", "--dent-on-edge", "--dent-radius-mm", "6", "--dent-depth-mm",
                      "3", "--spacing-mm", "0.12", "--seed", "4"}});
    cases.push_back({"sphere-1M-triangles",
                     {"--part", "sphere", "--size-mm", "80", "--max-edge-mm", "0.25",
                      "--spacing-mm", "0.13", "--seed", "6"}});
  }

  const std::string dir = bench::ScratchDir() + "/job_bench";
  std::system(("rm -rf '" + dir + "' && mkdir -p '" + dir + "'").c_str());
  JsonWriter w;
  w.BeginObject();
  w.Field("benchmark", "job");
  w.Field("threads", static_cast<int64_t>(tbb::info::default_concurrency()));
  w.Field("open3d", have_open3d);
  w.Key("cases");
  w.BeginArray();
  std::vector<std::pair<double, double>> series;  // (points, seconds)
  for (const Case& c : cases) {
    const std::string cd = dir + "/" + c.name;
    std::vector<std::string> synth = {bin, "synth", "--out", cd, "--stations", "10"};
    synth.insert(synth.end(), c.synth.begin(), c.synth.end());
    w.BeginObject();
    w.Field("case", c.name);
    const Proc made = Run(synth, cd + ".synth.log");
    if (made.status != 0) {
      w.Field("error", "synth failed: see " + cd + ".synth.log");
      w.EndObject();
      continue;
    }
    const Proc job = Run(
        {bin, "run", "--mesh", cd + "/ref.stl", "--scan", cd + "/scan.ply", "--out", cd + "/out"},
        cd + ".run.log");
    auto report = ParseJson(Slurp(cd + "/out/report.json"));
    auto truth = ParseJson(Slurp(cd + "/gt.json"));
    if (job.status != 0 || !report.ok() || !truth.ok()) {
      w.Field("error", "deltavol run failed (exit " + std::to_string(job.status) + "): see " + cd +
                           ".run.log");
      w.EndObject();
      continue;
    }
    const JsonValue& r = *report;
    const double points = Num(*truth, {"scan_points"});
    const JsonValue* regions = r.Find("regions");
    w.Field("points", static_cast<uint64_t>(points));
    w.Field("triangles", static_cast<uint64_t>(Num(*truth, {"ref_triangles"})));
    w.Field("true_regions", static_cast<int64_t>(Num(*truth, {"regions"})));
    w.Field("regions", static_cast<int64_t>(regions ? regions->items().size() : 0));
    w.Field("volume_error_percent",
            100 * (Num(r, {"total_volume_mm3"}) / Num(*truth, {"delta_volume_vs_ref_mm3"}) - 1));
    w.Field("deltavol_s", job.seconds);
    w.Field("deltavol_peak_mib", job.peak_mib);
    Numbers(r, "timings_s", &w);
    Numbers(r, "substages_s", &w);
    if (c.series) series.emplace_back(points, job.seconds);
    if (have_open3d) {
      const double radius = Num(r, {"preprocess", "outlier_radius_mm"});
      char rad[32];
      std::snprintf(rad, sizeof rad, "%.6f", radius);
      const Proc o = Run({"/usr/bin/python3", DELTAVOL_OPEN3D_JOB_SCRIPT, cd + "/ref.stl",
                          cd + "/scan.ply", rad, "4"},
                         cd + ".open3d.json");
      auto oj = ParseJson(Slurp(cd + ".open3d.json"));
      if (o.status == 0 && oj.ok()) {
        w.Key("open3d_s");
        w.BeginObject();
        for (const auto& [k, v] : oj->members()) {
          if (v.is_number()) w.Field(k, v.as_number());
        }
        w.EndObject();
        w.Field("open3d_wall_s", o.seconds);  // with Python's start and import
        w.Field("open3d_peak_mib", o.peak_mib);
        // deltavol's whole job (process and all) against the sum of Open3D's timed steps (<= 1/3
        // is the goal).
        w.Field("ratio_to_open3d", job.seconds / Num(*oj, {"total_s"}));
      } else {
        w.Field("open3d_error", "open3d_job.py failed: see " + cd + ".open3d.json");
      }
    }
    w.EndObject();
    if (!keep) std::system(("rm -rf '" + cd + "/scan.ply' '" + cd + "/out'").c_str());
  }
  w.EndArray();
  // Growth exponent: slope of log(seconds) on log(points) over the size series.
  if (series.size() >= 2) {
    double sx = 0, sy = 0, sxx = 0, sxy = 0;
    for (const auto& [p, t] : series) {
      const double x = std::log(p), y = std::log(t);
      sx += x, sy += y, sxx += x * x, sxy += x * y;
    }
    const double n = static_cast<double>(series.size());
    w.Field("growth_exponent", (n * sxy - sx * sy) / (n * sxx - sx * sx));
  }
  w.EndObject();
  std::printf("%s\n", w.str().c_str());
  return 0;
}
