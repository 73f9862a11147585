#include "bench_support.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>

#include "synth/shapes.h"

namespace deltavol::bench {

TriangleMesh RibbedTorus(size_t target_triangles) {
  // 2 * nu * nv triangles with nu = 3 nv.
  const int nv = std::max(8, static_cast<int>(std::sqrt(target_triangles / 6.0)));
  return synth::Torus(70, 25, 3 * nv, nv, 0.08, 12);
}

std::vector<Vec3> ScanLikeQueries(const TriangleMesh& mesh, size_t n, double sigma,
                                  double outlier_share, uint32_t seed) {
  std::mt19937 rng(seed);
  std::vector<double> cdf(mesh.faces.size());
  double acc = 0;
  for (size_t f = 0; f < mesh.faces.size(); ++f) {
    const Tri& t = mesh.faces[f];
    acc += (mesh.vertices[t[1]] - mesh.vertices[t[0]])
               .cross(mesh.vertices[t[2]] - mesh.vertices[t[0]])
               .norm();
    cdf[f] = acc;
  }
  const Aabb box = ComputeAabb(mesh.vertices);
  std::uniform_real_distribution<double> u(0, 1);
  std::normal_distribution<double> noise(0, sigma);
  std::vector<Vec3> q;
  q.reserve(n);
  for (size_t i = 0; i < n; ++i) {
    if (u(rng) < outlier_share) {
      q.push_back(box.min + Vec3(u(rng), u(rng), u(rng)).cwiseProduct(box.extent()));
      continue;
    }
    const size_t f = std::lower_bound(cdf.begin(), cdf.end(), u(rng) * acc) - cdf.begin();
    const Tri& t = mesh.faces[std::min(f, mesh.faces.size() - 1)];
    const Vec3 &a = mesh.vertices[t[0]], &b = mesh.vertices[t[1]], &c = mesh.vertices[t[2]];
    double s = u(rng), w = u(rng);
    if (s + w > 1) s = 1 - s, w = 1 - w;
    const Vec3 nrm = (b - a).cross(c - a).normalized();
    q.push_back(a + s * (b - a) + w * (c - a) + noise(rng) * nrm);
  }
  std::shuffle(q.begin(), q.end(), rng);
  return q;
}

double Seconds(const std::function<void()>& fn) {
  const auto t0 = std::chrono::steady_clock::now();
  fn();
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

double MedianSeconds(int reps, const std::function<void()>& fn) {
  std::vector<double> t;
  for (int i = 0; i < reps; ++i) t.push_back(Seconds(fn));
  return Median(std::move(t));
}

std::string ScratchDir() {
  const auto dir =
      std::filesystem::temp_directory_path() / ("deltavol-bench-" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  return dir.string();
}

}  // namespace deltavol::bench
