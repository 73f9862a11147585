#include "spatial/closest_point_index.h"

#include "common/memory.h"

#include <embree3/rtcore.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstring>
#include <mutex>
#include <string>

#include <tbb/blocked_range.h>
#include <tbb/parallel_reduce.h>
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

// Conservative lower bound of the distance from a point to a triangle, in float, index frame:
// the triangle lies in its plane n.x = w and inside its three edge half-planes m_k.x <= u_k (m_k
// in the plane, perpendicular to edge k, pointing away from the triangle), so
//   dist(q, T)^2 >= h^2 + max(0, e_0, e_1, e_2)^2,  h = n.q - w,  e_k = m_k.q - u_k,
// which is exact when q projects inside T. Rejects neighbours of the closest triangle at the cost
// of four dot products. A degenerate triangle stores zeros (bound 0: always tested exactly).
struct Prism {
  float n[4], m0[4], m1[4], m2[4];  // (x, y, z, offset)
};

inline float Plane(const float* p, float x, float y, float z) {
  return p[0] * x + p[1] * y + p[2] * z - p[3];
}

inline float LowerBound2(const Prism& t, float x, float y, float z) {
  const float h = Plane(t.n, x, y, z);
  const float e = std::max({0.0f, Plane(t.m0, x, y, z), Plane(t.m1, x, y, z), Plane(t.m2, x, y, z)});
  return h * h + e * e;
}

Prism MakePrism(const Vec3& a, const Vec3& b, const Vec3& c) {
  Prism p{};
  const Vec3 n = (b - a).cross(c - a);
  const double len = n.norm();
  const double scale = std::max({(b - a).norm(), (c - b).norm(), (a - c).norm()});
  if (!(len > 1e-12 * scale * scale)) return p;  // degenerate: bound 0
  const Vec3 un = n / len;
  auto store = [](float* out, const Vec3& dir, const Vec3& on) {
    for (int k = 0; k < 3; ++k) out[k] = static_cast<float>(dir[k]);
    out[3] = static_cast<float>(dir.dot(on));
  };
  store(p.n, un, a);
  const Vec3* v[3] = {&a, &b, &c};
  float* m[3] = {p.m0, p.m1, p.m2};
  for (int k = 0; k < 3; ++k) {
    const Vec3& from = *v[k];
    const Vec3& to = *v[(k + 1) % 3];
    store(m[k], (to - from).cross(un).normalized(), from);  // outward for a CCW triangle
  }
  return p;
}

struct ClosestPointIndex::Impl {
  TriangleMesh mesh;
  mesh::MeshTopology topo;
  mesh::PseudoNormals normals;
  // Per-face data in "internal" order: faces sorted along a Morton curve of their centroids, so
  // that nearby faces are nearby in memory (queries are Morton-sorted too). Embree's primID is the
  // internal id; results report the mesh's face id, orig[internal].
  std::vector<int32_t> orig;
  std::vector<std::array<Vec3, 3>> corners;  // per internal face, mesh frame (exact tests)
  std::vector<Prism> prisms;                 // per internal face, index frame
  IndexStats stats;
  Vec3 origin = Vec3::Zero();  // Embree and the float bounds see (v - origin)
  float radius_slack = 0;       // covers float rounding of bounds and query positions
  DeviceErrors errors;
  RTCDevice device = nullptr;
  RTCScene scene = nullptr;

  ~Impl() {
    if (scene) rtcReleaseScene(scene);
    if (device) rtcReleaseDevice(device);
  }

  // State of one query; passed to the Embree callback as userPtr.
  struct Search {
    const Impl* impl;
    Vec3 q;
    float qx, qy, qz;  // q - origin, float
    float slack;       // rounding margin of float bounds at this q
    double best_d2;
    int32_t best_face = -1;
    TrianglePoint best{Vec3::Zero(), Vec3::Zero(), 0, Feature::kNone, 0};
  };

  Search NewSearch(const Vec3& q, double max_distance) const {
    const Vec3 l = q - origin;
    // Float rounding of bounds and query grows with |q - origin|: 8 ulps of it on top of the
    // mesh's own margin.
    const float slack = radius_slack + static_cast<float>(8 * std::ldexp(1.0, -23) * l.norm());
    Search s{this, q, static_cast<float>(l.x()), static_cast<float>(l.y()),
             static_cast<float>(l.z()), slack,
             std::isinf(max_distance) ? std::numeric_limits<double>::infinity()
                                      : max_distance * max_distance};
    return s;
  }

  static float Radius(double d, float slack) { return static_cast<float>(d) * (1 + 1e-6f) + slack; }
  static float BestRadius(const Search& s) {
    return std::isinf(s.best_d2) ? std::numeric_limits<float>::infinity()
                                 : Radius(std::sqrt(s.best_d2), s.slack);
  }

  // Exact distance of q to internal face f (double precision); keeps the best, lowest mesh face
  // id on ties.
  bool Consider(Search* s, int32_t f) const {
    const auto& t = corners[f];
    const TrianglePoint tp = ClosestPointOnTriangle(s->q, t[0], t[1], t[2]);
    if (tp.squared_distance < s->best_d2 ||
        (tp.squared_distance == s->best_d2 && s->best_face >= 0 && orig[f] < orig[s->best_face])) {
      s->best_d2 = tp.squared_distance;
      s->best_face = f;
      s->best = tp;
      return true;
    }
    return false;
  }

  // Consider() behind the float lower bound; `radius` is BestRadius(*s).
  bool ConsiderBounded(Search* s, int32_t f, float radius) const {
    if (LowerBound2(prisms[f], s->qx, s->qy, s->qz) > radius * radius) return false;
    return Consider(s, f);
  }

  static bool PointQueryCallback(RTCPointQueryFunctionArguments* args) {
    auto* s = static_cast<Search*>(args->userPtr);
    const Impl* impl = s->impl;
    const int32_t f = static_cast<int32_t>(args->primID);
    if (!impl->ConsiderBounded(s, f, args->query->radius)) return false;
    const float r = impl->BestRadius(*s);
    if (r < args->query->radius) {
      args->query->radius = r;
      return true;  // the search sphere shrank
    }
    return false;
  }

  void EmbreeQuery(Search* s, float radius) const {
    RTCPointQuery query;
    query.x = s->qx;
    query.y = s->qy;
    query.z = s->qz;
    query.time = 0;
    query.radius = radius;
    RTCPointQueryContext context;
    rtcInitPointQueryContext(&context);
    rtcPointQuery(scene, &query, &context, nullptr, s);
  }

  // Closest point to s->q by BVH traversal; `seed_face` (or -1) is tried first: the exact
  // distance to it is an upper bound of the answer and the initial search radius.
  void Traverse(Search* s, int32_t seed_face) const {
    if (seed_face >= 0) Consider(s, seed_face);
    EmbreeQuery(s, BestRadius(*s));
  }

  ClosestPoint Finish(const Search& s, double max_distance) const {
    ClosestPoint out;
    if (s.best_face < 0 || s.best_d2 > max_distance * max_distance) return out;
    out.face = orig[s.best_face];
    out.point = s.best.point;
    out.bary = s.best.bary;
    out.distance = std::sqrt(s.best_d2);
    out.feature = s.best.feature;
    out.local_index = s.best.local_index;
    const Vec3* n = &normals.face[out.face];
    if (out.feature == Feature::kEdge) n = &normals.edge[topo.face_edges[out.face][out.local_index]];
    if (out.feature == Feature::kVertex) n = &normals.vertex[mesh.faces[out.face][out.local_index]];
    out.signed_distance = (s.q - out.point).dot(*n) < 0 ? -out.distance : out.distance;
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
  DELTAVOL_RETURN_IF_ERROR(ValidateMesh(mesh));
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

  // Internal face order (Morton curve of the centroids) and per-face data in that order: corners
  // for the exact tests, float bounds (prism, bounding sphere), and the mean edge length.
  {
    std::vector<Vec3> centroids(m.faces.size());
    tbb::parallel_for(size_t(0), m.faces.size(), [&](size_t f) {
      const Tri& t = m.faces[f];
      centroids[f] = (m.vertices[t[0]] + m.vertices[t[1]] + m.vertices[t[2]]) / 3.0;
    });
    const std::vector<uint32_t> order = MortonOrder(centroids);
    impl->orig.assign(order.begin(), order.end());
  }
  const size_t nf = m.faces.size();
  ResizeLarge(&impl->corners, nf);
  ResizeLarge(&impl->prisms, nf);
  tbb::parallel_for(size_t(0), nf, [&](size_t f) {
    const Tri& t = m.faces[impl->orig[f]];
    impl->corners[f] = {m.vertices[t[0]], m.vertices[t[1]], m.vertices[t[2]]};
    impl->prisms[f] = MakePrism(m.vertices[t[0]] - impl->origin, m.vertices[t[1]] - impl->origin,
                                m.vertices[t[2]] - impl->origin);
  });

  // No "threads=" config: Embree must not install a process-wide tbb::global_control. Huge pages
  // for the BVH: first-touch faults and TLB misses dominate on large meshes (common/memory.h).
  impl->device = rtcNewDevice("hugepages=1");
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
    for (int k = 0; k < 3; ++k) ib[3 * f + k] = static_cast<uint32_t>(m.faces[impl->orig[f]][k]);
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
      t.edges.size() * 8 + t.face_edges.size() * 12 + impl->prisms.size() * (sizeof(Prism) + 4 + 9 * sizeof(double)) +
      (impl->normals.face.size() + impl->normals.edge.size() + impl->normals.vertex.size()) *
          sizeof(Vec3);
  impl->stats.build_seconds = Seconds(t0);
  return std::unique_ptr<ClosestPointIndex>(new ClosestPointIndex(std::move(impl)));
}

ClosestPoint ClosestPointIndex::Query(const Vec3& q, double max_distance) const {
  if (!q.allFinite()) return ClosestPoint();
  Impl::Search s = impl_->NewSearch(q, max_distance);
  impl_->Traverse(&s, -1);
  return impl_->Finish(s, max_distance);
}

// Batch queries: sorted along a Morton curve (gathered into a contiguous array, so that the
// queries that follow each other are near each other in space and memory), split into fixed
// blocks, one task each. Within a block each query is seeded with the face its predecessor found:
// the exact distance to it bounds the answer, so the traversal starts with a small radius.
// Together with the Morton-ordered face data this keeps the working set of consecutive queries in
// cache. Every answer is exact, with the same tie-break, so results do not depend on the order.
std::vector<ClosestPoint> ClosestPointIndex::QueryBatch(std::span<const Vec3> points,
                                                        const QuerySettings& settings) const {
  std::vector<ClosestPoint> out;
  QueryBatch(points, settings, &out);
  return out;
}

void ClosestPointIndex::QueryBatch(std::span<const Vec3> points, const QuerySettings& settings,
                                   std::vector<ClosestPoint>* out) const {
  ResizeLarge(out, points.size());
  std::vector<uint32_t> order;
  std::vector<Vec3> sorted;
  std::span<const Vec3> queries = points;
  if (settings.sort_queries) {
    order = MortonOrder(points);
    ResizeLarge(&sorted, points.size());
    tbb::parallel_for(size_t(0), points.size(), [&](size_t k) { sorted[k] = points[order[k]]; });
    queries = sorted;
  }
  const size_t block = std::max<size_t>(1, settings.block_size);
  const Impl& impl = *impl_;
  // simple_partitioner + fixed block: the same blocks, hence the same seeds, for any thread count.
  tbb::parallel_for(
      tbb::blocked_range<size_t>(0, queries.size(), block),
      [&](const tbb::blocked_range<size_t>& r) {
        int32_t prev_face = -1;
        for (size_t k = r.begin(); k != r.end(); ++k) {
          ClosestPoint& result = (*out)[order.empty() ? k : order[k]];
          if (!queries[k].allFinite()) {
            result = ClosestPoint();
            continue;
          }
          Impl::Search s = impl.NewSearch(queries[k], settings.max_distance);
          impl.Traverse(&s, settings.seed_radius ? prev_face : -1);
          result = impl.Finish(s, settings.max_distance);
          if (s.best_face >= 0) prev_face = s.best_face;
        }
      },
      tbb::simple_partitioner());
}

const TriangleMesh& ClosestPointIndex::mesh() const { return impl_->mesh; }
const mesh::MeshTopology& ClosestPointIndex::topology() const { return impl_->topo; }
const mesh::PseudoNormals& ClosestPointIndex::pseudo_normals() const { return impl_->normals; }
const IndexStats& ClosestPointIndex::stats() const { return impl_->stats; }

}  // namespace deltavol::spatial
