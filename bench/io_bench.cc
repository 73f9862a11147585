// Parse throughput of the binary formats against the raw page-cache read of the same file, in one
// run (Google Benchmark, JSON on stdout). Inputs: a 100 MB binary STL (2 M triangles) and a
// 5 M-point binary PLY (float x y z), generated into a scratch directory and read twice before
// timing so that they are in the page cache. Goal: >= 500 MB/s for binary formats.
#include <benchmark/benchmark.h>

#include <filesystem>
#include <random>
#include <string>

#include "bench_support.h"
#include "io/cloud_io.h"
#include "io/file_buffer.h"
#include "io/mesh_io.h"
#include "io/writers.h"

namespace {

using namespace deltavol;

std::string g_stl, g_ply, g_xyz;

void MakeInputs() {
  const std::string dir = bench::ScratchDir();
  g_stl = dir + "/big.stl";
  g_ply = dir + "/big.ply";
  g_xyz = dir + "/mid.xyz";
  TriangleMesh soup;
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> u(-100, 100);
  const size_t tris = 2'000'000;
  soup.vertices.resize(3 * tris);
  soup.faces.resize(tris);
  for (size_t i = 0; i < 3 * tris; ++i) soup.vertices[i] = Vec3(u(rng), u(rng), u(rng));
  for (size_t f = 0; f < tris; ++f) soup.faces[f] = Tri(3 * f, 3 * f + 1, 3 * f + 2);
  if (!io::WriteStlBinary(g_stl, soup).ok()) std::abort();
  PointCloud cloud;
  cloud.points.assign(soup.vertices.begin(), soup.vertices.begin() + 5'000'000);
  if (!io::WritePlyPoints(g_ply, cloud).ok()) std::abort();
  std::string text;
  char line[96];
  for (size_t i = 0; i < 1'000'000; ++i) {
    const Vec3& p = cloud.points[i];
    text.append(line, std::snprintf(line, sizeof(line), "%.4f %.4f %.4f\n", p.x(), p.y(), p.z()));
  }
  if (!io::WriteFileAtomic(g_xyz, text).ok()) std::abort();
  for (int i = 0; i < 2; ++i) {  // warm the page cache
    for (const auto& p : {g_stl, g_ply, g_xyz}) (void)io::ReadFile(p, 1ull << 32);
  }
}

int64_t FileSize(const std::string& p) { return std::filesystem::file_size(p); }

void BM_RawRead(benchmark::State& state, const std::string* path) {
  for (auto _ : state) {
    auto data = io::ReadFile(*path, 1ull << 32);
    benchmark::DoNotOptimize(data->bytes.data.get());
  }
  state.SetBytesProcessed(state.iterations() * FileSize(*path));
}

void BM_ReadStlBinary(benchmark::State& state) {
  for (auto _ : state) {
    auto r = io::ReadMesh(g_stl);
    if (!r.ok() || r->mesh.faces.size() != 2'000'000) state.SkipWithError("read failed");
    benchmark::DoNotOptimize(r->mesh.vertices.data());
  }
  state.SetBytesProcessed(state.iterations() * FileSize(g_stl));
}

void BM_ReadPlyCloud(benchmark::State& state) {
  for (auto _ : state) {
    auto r = io::ReadPointCloud(g_ply);
    if (!r.ok() || r->cloud.size() != 5'000'000) state.SkipWithError("read failed");
    benchmark::DoNotOptimize(r->cloud.points.data());
  }
  state.SetBytesProcessed(state.iterations() * FileSize(g_ply));
}

void BM_ReadXyzText(benchmark::State& state) {
  for (auto _ : state) {
    auto r = io::ReadPointCloud(g_xyz);
    if (!r.ok() || r->cloud.size() != 1'000'000) state.SkipWithError("read failed");
    benchmark::DoNotOptimize(r->cloud.points.data());
  }
  state.SetBytesProcessed(state.iterations() * FileSize(g_xyz));
}

}  // namespace

int main(int argc, char** argv) {
  MakeInputs();
  benchmark::RegisterBenchmark("raw_read/stl_100MB", BM_RawRead, &g_stl)
      ->Unit(benchmark::kMillisecond)
      ->UseRealTime();
  benchmark::RegisterBenchmark("read/stl_binary_100MB", BM_ReadStlBinary)
      ->Unit(benchmark::kMillisecond)
      ->UseRealTime();
  benchmark::RegisterBenchmark("raw_read/ply_5Mpoints", BM_RawRead, &g_ply)
      ->Unit(benchmark::kMillisecond)
      ->UseRealTime();
  benchmark::RegisterBenchmark("read/ply_binary_5Mpoints", BM_ReadPlyCloud)
      ->Unit(benchmark::kMillisecond)
      ->UseRealTime();
  benchmark::RegisterBenchmark("read/xyz_text_1Mpoints", BM_ReadXyzText)
      ->Unit(benchmark::kMillisecond)
      ->UseRealTime();
  std::vector<char*> args(argv, argv + argc);
  std::string fmt = "--benchmark_format=json";
  bool has_format = false;
  for (int i = 1; i < argc; ++i)
    has_format |= std::string(argv[i]).rfind("--benchmark_format", 0) == 0;
  if (!has_format) args.push_back(fmt.data());
  int n = static_cast<int>(args.size());
  benchmark::Initialize(&n, args.data());
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  std::filesystem::remove_all(std::filesystem::path(g_stl).parent_path());
  return 0;
}
