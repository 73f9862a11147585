#include "spatial/closest_point_index.h"

#include <embree3/rtcore.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstring>
#include <mutex>
#include <string>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/partitioner.h>

namespace deltavol::spatial {
namespace {

using Clock = std::chrono::steady_clock;

double Seconds(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

// Collects the first Embree error of a device (the error callback may run on any thread).
struct DeviceErrors {
  std::mutex mu;
  std::string first;
  std::atomic<int64_t> bytes{0};
  std::atomic<int64_t> peak{0};
};

void OnEmbreeError(void* user, RTCError code, const char* str) {
  auto* e = static_cast<DeviceErrors*>(user);
  std::lock_guard<std::mutex> lock(e->mu);
  if (e->first.empty()) e->first = "Embree error " + std::to_string(code) + ": " + (str ? str : "");
}

bool OnEmbreeMemory(void* user, ssize_t bytes, bool /*post*/) {
  auto* e = static_cast<DeviceErrors*>(user);
  const int64_t now = e->bytes.fetch_add(bytes) + bytes;
  int64_t peak = e->peak.load();
  while (now > peak && !e->peak.compare_exchange_weak(peak, now)) {
  }
  return true;
}

}  // namespace

struct ClosestPointIndex::Impl {
  TriangleMesh mesh;
  mesh::MeshTopology topo;
  mesh::PseudoNormals normals;
  IndexStats stats;
  Vec3 origin = Vec3::Zero();  // Embree sees float(v - origin) for precision
  float radius_slack = 0;       // covers float rounding of boxes and query positions
  DeviceErrors errors;
  RTCDevice device = nullptr;
  RTCScene scene = nullptr;

  ~Impl() {
    if (scene) rtcReleaseScene(scene);
    if (device) rtcReleaseDevice(device);
  }

  // Best candidate so far for one query; passed to Embree as userPtr.
  struct Search {
    const Impl* impl;
    Vec3 q;
    double best_d2;
    int32_t best_face;
    TrianglePoint best{Vec3::Zero(), Vec3::Zero(), 0, Feature::kNone, 0};
  };

  bool Consider(Search* s, int32_t f) const {
    const Tri& t = mesh.faces[f];
    const TrianglePoint tp =
        ClosestPointOnTriangle(s->q, mesh.vertices[t[0]], mesh.vertices[t[1]], mesh.vertices[t[2]]);
    if (tp.squared_distance < s->best_d2 ||
        (tp.squared_distance == s->best_d2 && s->best_face >= 0 && f < s->best_face)) {
      s->best_d2 = tp.squared_distance;
      s->best_face = f;
      s->best = tp;
      return true;
    }
    return false;
  }

  static bool PointQueryCallback(RTCPointQueryFunctionArguments* args) {
    auto* s = static_cast<Search*>(args->userPtr);
    if (!s->impl->Consider(s, static_cast<int32_t>(args->primID))) return false;
    const float r = static_cast<float>(std::sqrt(s->best_d2)) * (1 + 1e-6f) + s->impl->radius_slack;
    if (r < args->query->radius) {
      args->query->radius = r;
      return true;  // the search sphere shrank
    }
    return false;
  }

  // Closest point to q; `seed_face` (or -1) is tried first to give an initial radius.
  ClosestPoint Run(const Vec3& q, double max_distance, int32_t seed_face) const {
    Search s{this, q, max_distance * max_distance, -1,
             TrianglePoint{Vec3::Zero(), Vec3::Zero(), 0, Feature::kNone, 0}};
    if (std::isinf(max_distance)) s.best_d2 = std::numeric_limits<double>::infinity();
    float radius = std::isinf(max_distance)
                       ? std::numeric_limits<float>::infinity()
                       : static_cast<float>(max_distance) * (1 + 1e-6f) + radius_slack;
    if (seed_face >= 0) {
      Search seeded = s;
      if (Consider(&seeded, seed_face)) {
        s = seeded;
        radius = static_cast<float>(std::sqrt(s.best_d2)) * (1 + 1e-6f) + radius_slack;
      }
    }
    RTCPointQuery query;
    const Vec3 local = q - origin;
    query.x = static_cast<float>(local.x());
    query.y = static_cast<float>(local.y());
    query.z = static_cast<float>(local.z());
    query.time = 0;
    query.radius = radius;
    RTCPointQueryContext context;
    rtcInitPointQueryContext(&context);
    rtcPointQuery(scene, &query, &context, nullptr, &s);
    ClosestPoint out;
    if (s.best_face < 0 || s.best_d2 > max_distance * max_distance) return out;
    out.face = s.best_face;
    out.point = s.best.point;
    out.bary = s.best.bary;
    out.distance = std::sqrt(s.best_d2);
    out.feature = s.best.feature;
    out.local_index = s.best.local_index;
    const Vec3* n = &normals.face[out.face];
    if (out.feature == Feature::kEdge) n = &normals.edge[topo.face_edges[out.face][out.local_index]];
    if (out.feature == Feature::kVertex) n = &normals.vertex[mesh.faces[out.face][out.local_index]];
    out.signed_distance = (q - out.point).dot(*n) < 0 ? -out.distance : out.distance;
    return out;
  }
};

ClosestPointIndex::ClosestPointIndex(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
ClosestPointIndex::~ClosestPointIndex() = default;

StatusOr<std::unique_ptr<ClosestPointIndex>> ClosestPointIndex::Build(
    TriangleMesh mesh, const IndexSettings& settings) {
  const auto t0 = Clock::now();
  if (mesh.faces.empty()) return InvalidArgumentError("cannot index a mesh with no triangles");
  if (mesh.faces.size() > static_cast<size_t>(INT32_MAX / 3)) {
    return InvalidArgumentError("mesh has too many triangles for the index");
  }
  const int64_t nv = static_cast<int64_t>(mesh.vertices.size());
  for (size_t f = 0; f < mesh.faces.size(); ++f) {
    for (int k = 0; k < 3; ++k) {
      if (mesh.faces[f][k] < 0 || mesh.faces[f][k] >= nv) {
        return InvalidArgumentError("face " + std::to_string(f) + " references vertex " +
                                    std::to_string(mesh.faces[f][k]) + " of " + std::to_string(nv));
      }
    }
  }
  for (const Vec3& v : mesh.vertices) {
    if (!v.allFinite()) return InvalidArgumentError("mesh has a NaN or infinite vertex");
  }
  auto impl = std::make_unique<Impl>();
  impl->mesh = std::move(mesh);
  const TriangleMesh& m = impl->mesh;
  impl->topo = mesh::BuildTopology(m);
  impl->normals = mesh::ComputePseudoNormals(m, impl->topo);

  const Aabb box = ComputeAabb(m.vertices);
  impl->origin = 0.5 * (box.min + box.max);
  // Float rounding of (v - origin) and of the query is below 2^-23 of the largest magnitude;
  // 8 ulps of the half-diagonal is a safe margin (about 1e-5 mm on a 10 m part).
  impl->radius_slack = static_cast<float>(8 * std::ldexp(1.0, -23) * (0.5 * box.diagonal() + 1e-30));

  // No "threads=" config: Embree must not install a process-wide tbb::global_control.
  impl->device = rtcNewDevice(nullptr);
  if (!impl->device) return InternalError("rtcNewDevice failed");
  rtcSetDeviceErrorFunction(impl->device, OnEmbreeError, &impl->errors);
  rtcSetDeviceMemoryMonitorFunction(impl->device, OnEmbreeMemory, &impl->errors);

  const auto t_bvh = Clock::now();
  impl->scene = rtcNewScene(impl->device);
  rtcSetSceneFlags(impl->scene, settings.compact ? RTC_SCENE_FLAG_COMPACT : RTC_SCENE_FLAG_ROBUST);
  rtcSetSceneBuildQuality(impl->scene,
                          settings.high_quality ? RTC_BUILD_QUALITY_HIGH : RTC_BUILD_QUALITY_MEDIUM);
  RTCGeometry geom = rtcNewGeometry(impl->device, RTC_GEOMETRY_TYPE_TRIANGLE);
  auto* vb = static_cast<float*>(rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_VERTEX, 0,
                                                         RTC_FORMAT_FLOAT3, 3 * sizeof(float),
                                                         m.vertices.size()));
  auto* ib = static_cast<uint32_t*>(rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_INDEX, 0,
                                                            RTC_FORMAT_UINT3, 3 * sizeof(uint32_t),
                                                            m.faces.size()));
  if (!vb || !ib) {
    rtcReleaseGeometry(geom);
    return ResourceExhaustedError("Embree could not allocate geometry buffers: " +
                                  impl->errors.first);
  }
  tbb::parallel_for(size_t(0), m.vertices.size(), [&](size_t i) {
    const Vec3 p = m.vertices[i] - impl->origin;
    for (int k = 0; k < 3; ++k) vb[3 * i + k] = static_cast<float>(p[k]);
  });
  tbb::parallel_for(size_t(0), m.faces.size(), [&](size_t f) {
    for (int k = 0; k < 3; ++k) ib[3 * f + k] = static_cast<uint32_t>(m.faces[f][k]);
  });
  rtcSetGeometryPointQueryFunction(geom, &Impl::PointQueryCallback);
  rtcCommitGeometry(geom);
  rtcAttachGeometry(impl->scene, geom);
  rtcReleaseGeometry(geom);
  rtcCommitScene(impl->scene);
  impl->stats.bvh_seconds = Seconds(t_bvh);
  {
    std::lock_guard<std::mutex> lock(impl->errors.mu);
    if (!impl->errors.first.empty()) return InternalError(impl->errors.first);
  }
  impl->stats.bvh_bytes = static_cast<uint64_t>(std::max<int64_t>(0, impl->errors.bytes.load()));
  const auto& t = impl->topo;
  impl->stats.index_bytes =
      m.vertices.size() * sizeof(Vec3) + m.faces.size() * sizeof(Tri) +
      (t.vertex_faces.items.size() + t.edge_faces.items.size() + t.face_faces.items.size()) * 4 +
      (t.vertex_faces.offsets.size() + t.edge_faces.offsets.size() + t.face_faces.offsets.size()) *
          8 +
      t.edges.size() * 8 + t.face_edges.size() * 12 +
      (impl->normals.face.size() + impl->normals.edge.size() + impl->normals.vertex.size()) *
          sizeof(Vec3);
  impl->stats.build_seconds = Seconds(t0);
  return std::unique_ptr<ClosestPointIndex>(new ClosestPointIndex(std::move(impl)));
}

ClosestPoint ClosestPointIndex::Query(const Vec3& q, double max_distance) const {
  if (!q.allFinite()) return ClosestPoint();
  return impl_->Run(q, max_distance, -1);
}

std::vector<ClosestPoint> ClosestPointIndex::QueryBatch(std::span<const Vec3> points,
                                                        const QuerySettings& settings) const {
  std::vector<ClosestPoint> out(points.size());
  std::vector<uint32_t> order;
  if (settings.sort_queries) order = MortonOrder(points);
  const size_t block = std::max<size_t>(1, settings.block_size);
  // simple_partitioner + fixed block: the same blocks, hence the same seeds, for any thread count.
  tbb::parallel_for(
      tbb::blocked_range<size_t>(0, points.size(), block),
      [&](const tbb::blocked_range<size_t>& r) {
        int32_t prev_face = -1;
        for (size_t k = r.begin(); k != r.end(); ++k) {
          const size_t i = order.empty() ? k : order[k];
          if (!points[i].allFinite()) {
            out[i] = ClosestPoint();
            continue;
          }
          out[i] = impl_->Run(points[i], settings.max_distance,
                              settings.seed_radius ? prev_face : -1);
          if (out[i].found()) prev_face = out[i].face;
        }
      },
      tbb::simple_partitioner());
  return out;
}

const TriangleMesh& ClosestPointIndex::mesh() const { return impl_->mesh; }
const mesh::MeshTopology& ClosestPointIndex::topology() const { return impl_->topo; }
const mesh::PseudoNormals& ClosestPointIndex::pseudo_normals() const { return impl_->normals; }
const IndexStats& ClosestPointIndex::stats() const { return impl_->stats; }

}  // namespace deltavol::spatial
