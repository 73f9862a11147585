#include "support/shapes.h"

#include <tbb/task_arena.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <map>

namespace deltavol::testing {

TriangleMesh ToSoup(const TriangleMesh& mesh) {
  TriangleMesh s;
  for (const Tri& f : mesh.faces) {
    const int base = static_cast<int>(s.vertices.size());
    for (int k = 0; k < 3; ++k) s.vertices.push_back(mesh.vertices[f[k]]);
    s.faces.emplace_back(base, base + 1, base + 2);
  }
  return s;
}

TriangleMesh RandomTriangles(int count, double extent, std::mt19937& rng) {
  std::uniform_real_distribution<double> u(0, extent), small(-0.1 * extent, 0.1 * extent);
  TriangleMesh m;
  for (int i = 0; i < count; ++i) {
    const Vec3 a(u(rng), u(rng), u(rng));
    const int base = static_cast<int>(m.vertices.size());
    m.vertices.push_back(a);
    m.vertices.push_back(a + Vec3(small(rng), small(rng), small(rng)));
    m.vertices.push_back(a + Vec3(small(rng), small(rng), small(rng)));
    m.faces.emplace_back(base, base + 1, base + 2);
  }
  return m;
}

TriangleMesh Merge(const TriangleMesh& a, const TriangleMesh& b) {
  TriangleMesh m = a;
  const int off = static_cast<int>(a.vertices.size());
  m.vertices.insert(m.vertices.end(), b.vertices.begin(), b.vertices.end());
  for (const Tri& f : b.faces) m.faces.emplace_back(f[0] + off, f[1] + off, f[2] + off);
  return m;
}

std::string TempPath(const std::string& name) {
  const auto dir =
      std::filesystem::temp_directory_path() / ("deltavol-test-" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  return (dir / name).string();
}

void WithThreads(int threads, const std::function<void()>& fn) {
  tbb::task_arena arena(threads);
  arena.execute(fn);
}

}  // namespace deltavol::testing
