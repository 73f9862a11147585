// Registration and radius outlier removal against Open3D (when python3-open3d is installed), on
// the same generated scan and from the same start, in one run. JSON on stdout.
//   - registration: deltavol's robust point-to-plane refinement against the mesh from a start
//     8 degrees and 2 mm off the truth, vs Open3D's registration_icp point-to-plane (to 200k
//     normal-carrying mesh samples, 1 mm correspondence distance, 50 iterations) from the same
//     start. Error: mean displacement of the scan points from their true position;
//   - radius outlier removal: same radius and neighbour count on the same cloud.
#include <tbb/info.h>

#include <Eigen/Geometry>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <random>
#include <sstream>

#include "bench_support.h"
#include "common/json_writer.h"
#include "io/writers.h"
#include "mesh/weld.h"
#include "preprocess/outlier_removal.h"
#include "registration/robust_registration.h"
#include "spatial/closest_point_index.h"
#include "synth/synth.h"

using namespace deltavol;

namespace {

double MeanError(const Eigen::Matrix4d& T, const Eigen::Matrix4d& truth,
                 const std::vector<Vec3>& p) {
  double s = 0;
  for (const Vec3& q : p) {
    s += ((T.topLeftCorner<3, 3>() * q + T.topRightCorner<3, 1>()) -
          (truth.topLeftCorner<3, 3>() * q + truth.topRightCorner<3, 1>()))
             .norm();
  }
  return s / p.size();
}

}  // namespace

int main() {
  synth::SynthSettings s;
  s.part = synth::Part::kBox;
  s.size_mm = 60;
  s.max_edge_mm = 1.0;
  s.spacing_mm = 0.2;
  s.seed = 9;
  auto c = synth::Generate(s);
  if (!c.ok()) return 1;
  const TriangleMesh mesh = mesh::WeldMesh(c->ref)->mesh;
  auto index = std::move(spatial::ClosestPointIndex::Build(mesh)).value();
  const std::vector<Vec3>& scan = c->scan.points;
  // Start: the truth perturbed by 8 degrees about a random axis and 2 mm.
  std::mt19937 rng(3);
  std::normal_distribution<double> g(0, 1);
  Eigen::Matrix4d P = Eigen::Matrix4d::Identity();
  P.topLeftCorner<3, 3>() =
      Eigen::AngleAxisd(8 * M_PI / 180, Vec3(g(rng), g(rng), g(rng)).normalized())
          .toRotationMatrix();
  P.topRightCorner<3, 1>() = 2.0 * Vec3(g(rng), g(rng), g(rng)).normalized();
  const Vec3 centre = 0.5 * (ComputeAabb(mesh.vertices).min + ComputeAabb(mesh.vertices).max);
  // Rotate about the part's centre, not the origin.
  Eigen::Matrix4d C = Eigen::Matrix4d::Identity(), Ci = Eigen::Matrix4d::Identity();
  C.topRightCorner<3, 1>() = centre;
  Ci.topRightCorner<3, 1>() = -centre;
  const Eigen::Matrix4d start = C * P * Ci * c->T_mesh_scan;

  const int reps = 3;
  registration::RobustResult ours;
  const double t_ours = bench::MedianSeconds(reps, [&] {
    ours = *registration::RegisterRobust(scan, *index, {}, /*has_initial=*/true, start);
  });
  preprocess::RadiusOutlierSettings ror;
  ror.radius_mm = 0.6;
  ror.min_neighbors = 4;
  preprocess::RadiusOutlierResult ror_r;
  const double t_ror =
      bench::MedianSeconds(reps, [&] { ror_r = *preprocess::RemoveRadiusOutliers(scan, ror); });

  JsonWriter w;
  w.BeginObject();
  w.Field("benchmark", "registration_and_outliers");
  w.Field("threads", static_cast<int64_t>(tbb::info::default_concurrency()));
  w.Field("scan_points", static_cast<uint64_t>(scan.size()));
  w.Field("start_error_mm", MeanError(start, c->T_mesh_scan, scan));
  w.Key("deltavol");
  w.BeginObject();
  w.Field("registration_s", t_ours);
  w.Field("registration_error_mm", MeanError(ours.fit.T_mesh_scan, c->T_mesh_scan, scan));
  w.Field("registration_iterations", static_cast<int64_t>(ours.fit.iterations));
  w.Field("radius_outlier_s", t_ror);
  w.Field("radius_outlier_kept", static_cast<uint64_t>(scan.size() - ror_r.removed));
  w.EndObject();

  const bool have = std::system("/usr/bin/python3 -c 'import open3d' >/dev/null 2>&1") == 0;
  w.Key("open3d");
  w.BeginObject();
  w.Field("ran", have);
  if (have) {
    const std::string dir = bench::ScratchDir();
    io::WritePlyMesh(dir + "/mesh.ply", mesh).ok();
    {
      std::ofstream f(dir + "/scan.f32", std::ios::binary);
      for (const Vec3& p : scan) {
        const float v[3] = {float(p.x()), float(p.y()), float(p.z())};
        f.write(reinterpret_cast<const char*>(v), sizeof(v));
      }
      std::ofstream t(dir + "/start.txt");
      t.precision(17);
      for (int i = 0; i < 16; ++i) t << start(i / 4, i % 4) << (i % 4 == 3 ? "\n" : " ");
    }
    const std::string cmd = std::string("/usr/bin/python3 ") + DELTAVOL_OPEN3D_REG_SCRIPT + " " +
                            dir + "/mesh.ply " + dir + "/scan.f32 " + dir + "/start.txt 0.6 5 " +
                            std::to_string(reps) + " > " + dir + "/o3d.json 2>/dev/null";
    if (std::system(cmd.c_str()) == 0) {
      std::ifstream in(dir + "/o3d.json");
      std::stringstream ss;
      ss << in.rdbuf();
      const std::string text = ss.str();
      auto number = [&](const std::string& key) {
        const size_t at = text.find("\"" + key + "\":");
        return at == std::string::npos ? -1.0 : std::atof(text.c_str() + at + key.size() + 3);
      };
      Eigen::Matrix4d T;
      const size_t at = text.find("\"T\": [");
      std::stringstream ts(text.substr(at + 6));
      for (int i = 0; i < 16; ++i) {
        char sep;
        ts >> T(i / 4, i % 4) >> sep;
      }
      const double o_icp = number("icp_s"), o_ror = number("ror_s");
      w.Field("registration_s", o_icp);
      w.Field("registration_error_mm", MeanError(T, c->T_mesh_scan, scan));
      w.Field("radius_outlier_s", o_ror);
      w.Field("radius_outlier_kept", static_cast<uint64_t>(number("ror_kept")));
      w.Key("ratios");
      w.BeginObject();
      w.Field("registration_speed", o_icp / t_ours);
      w.Field("registration_error",
              MeanError(T, c->T_mesh_scan, scan) /
                  std::max(MeanError(ours.fit.T_mesh_scan, c->T_mesh_scan, scan), 1e-12));
      w.Field("radius_outlier_speed", o_ror / t_ror);
      w.EndObject();
    } else {
      w.Field("reason", "open3d script failed");
    }
  } else {
    w.Field("reason", "python3-open3d not installed");
  }
  w.EndObject();
  w.EndObject();
  std::printf("%s\n", w.str().c_str());
  return 0;
}
