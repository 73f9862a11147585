#include "spatial/closest_point_index.h"

#include <embree3/rtcore.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>
#include <tbb/partitioner.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstring>
#include <mutex>
#include <string>

#include "common/memory.h"
#include "spatial/morton.h"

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

// Embree's build progress: false stops the build (rtcSetSceneProgressMonitorFunction).
bool OnBuildProgress(void* cancel, double /*fraction*/) {
  return !static_cast<const CancelToken*>(cancel)->cancelled();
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
  const float e =
      std::max({0.0f, Plane(t.m0, x, y, z), Plane(t.m1, x, y, z), Plane(t.m2, x, y, z)});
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

// Neighbourhood balls (see ScanHood): radius in units of the face's circumradius, and the most
// faces a list holds (a face with more within that radius gets a smaller ball).
constexpr double kHoodFactor = 1.5;
constexpr size_t kMaxHood = 24;
// Batch scratch kept for the next batch (Impl::pool).
constexpr size_t kPooledBuffers = 2;
constexpr size_t kMaxPooledBytes = size_t(64) << 20;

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
  // Neighbourhood ball of each internal face f (IndexSettings::neighbourhoods): every face at
  // distance < s from the centroid c (mesh frame) is listed in hood_faces[f * kMaxHood, + count),
  // nearest first (by a lower bound of that distance). See ScanHood.
  struct Hood {
    Vec3 c;
    double s;
    uint32_t count;
  };
  // c at Build; s and count written once, by the thread that builds the face's list.
  mutable std::vector<Hood> hoods;
  struct HoodFace {
    int32_t face;
    float delta;  // distance from the ball's centre, rounded down
  };
  // Lists are built on demand, the second time a batch query needs one (HoodReady): 0 = never
  // asked for, 3 = asked for once, 1 = being built by some thread, 2 = ready (release/acquire on
  // this flag publishes the list). Their storage is reserved whole but only touched where
  // queries land.
  std::unique_ptr<std::atomic<uint8_t>[]> hood_state;
  std::unique_ptr<HoodFace[]> hood_faces;
  std::vector<double> rho;  // circumradius of each internal face (distance centroid-corner)
  // Internal id of the face across edge k of each internal face (-1: boundary or non-manifold).
  std::vector<std::array<int32_t, 3>> across;
  IndexStats stats;
  Vec3 origin = Vec3::Zero();  // Embree and the float bounds see (v - origin)
  float radius_slack = 0;      // covers float rounding of bounds and query positions
  DeviceErrors errors;
  // Scratch of earlier batches (Morton keys and sorted queries), kept for the next batch: fresh
  // memory costs first-touch page faults, and ICP queries the same index with the same number of
  // points many times. At most kPooledBuffers buffers of at most kMaxPooledBytes each.
  mutable std::mutex pool_mu;
  mutable std::vector<ByteBuffer> pool;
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
    // Building a neighbourhood (HoodReady): collect the faces near q instead of the closest one.
    std::vector<int32_t>* collect = nullptr;
    double collect_r = 0;
  };

  Search NewSearch(const Vec3& q, double max_distance) const {
    const Vec3 l = q - origin;
    // Float rounding of bounds and query grows with |q - origin|: 8 ulps of it on top of the
    // mesh's own margin.
    const float slack = radius_slack + static_cast<float>(8 * std::ldexp(1.0, -23) * l.norm());
    Search s{this,
             q,
             static_cast<float>(l.x()),
             static_cast<float>(l.y()),
             static_cast<float>(l.z()),
             slack,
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
    if (s->collect) {
      // Build time: every face whose bounding sphere (centroid, circumradius) reaches into the
      // ball of radius collect_r around q.
      const Hood& h = impl->hoods[f];
      const double reach = s->collect_r + impl->rho[f] + s->slack;
      if ((h.c - s->q).squaredNorm() <= reach * reach) s->collect->push_back(f);
      return false;
    }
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

  // Scans the neighbourhood of internal face b behind the float bound, then returns whether the
  // scan is a certificate. Every face at distance <= d from q (d: the best distance found, or the
  // cut-off while there is none) lies within qc + d of the ball's centre (qc = |q - c_b|); the list
  // is sorted by that distance, so the scan stops at the first face beyond it, and if qc + d < s_b
  // every such face is in the list: the best one found is the answer.
  bool ScanHood(Search* s, int32_t b, bool* hopeless) const {
    if (!HoodReady(b)) {
      *hopeless = true;  // another thread is building it: the BVH answers this one
      return false;
    }
    const Hood& h = hoods[b];
    const double qc = (s->q - h.c).norm();
    // q outside the ball: no certificate here, and the list is unlikely to lead closer.
    if (qc >= h.s) {
      *hopeless = true;
      return false;
    }
    const HoodFace* items = hood_faces.get() + static_cast<size_t>(b) * kMaxHood;
    // Float bounds of every face within reach first; then the exact tests, the face with the
    // smallest bound first (usually the answer, after which the radius rejects the rest).
    float bound[kMaxHood];
    int32_t face[kMaxHood];
    int n = 0;
    const double reach = qc + std::sqrt(s->best_d2);
    for (uint32_t k = 0; k < h.count && items[k].delta <= reach; ++k) {
      const int32_t g = items[k].face;
      if (g == s->best_face) continue;
      face[n] = g;
      bound[n++] = LowerBound2(prisms[g], s->qx, s->qy, s->qz);
    }
    if (n > 0) {
      int first = 0;
      for (int k = 1; k < n; ++k) first = bound[k] < bound[first] ? k : first;
      float r = BestRadius(*s);
      if (bound[first] <= r * r) Consider(s, face[first]);
      for (int k = 0; k < n; ++k) {
        r = BestRadius(*s);
        if (k != first && bound[k] <= r * r) Consider(s, face[k]);
      }
    }
    return qc + std::sqrt(s->best_d2) < h.s;
  }

  // Walks from internal face f across the edge whose plane q lies farthest beyond (a point-location
  // walk on the surface, at most kMaxSteps faces) and returns the face reached: one whose prism
  // holds q's projection when the walk ends early. Only a start for the scans, never an answer.
  int32_t Walk(const Search& s, int32_t f) const {
    constexpr int kMaxSteps = 8;
    for (int step = 0; step < kMaxSteps; ++step) {
      const Prism& p = prisms[f];
      const float e[3] = {Plane(p.m0, s.qx, s.qy, s.qz), Plane(p.m1, s.qx, s.qy, s.qz),
                          Plane(p.m2, s.qx, s.qy, s.qz)};
      const int k = e[0] >= e[1] ? (e[0] >= e[2] ? 0 : 2) : (e[1] >= e[2] ? 1 : 2);
      if (!(e[k] > 0) || across[f][k] < 0) return f;
      f = across[f][k];
    }
    return f;
  }

  // Closest point from a seed face (the previous query's answer), or the face a walk from it
  // reaches: its exact distance bounds the answer; the neighbourhood of the best face so far is
  // scanned until one scan certifies the result (at most kMaxHops scans), else Embree finishes
  // with the best radius found.
  void LocalSearch(Search* s, int32_t seed) const {
    constexpr int kMaxHops = 3;
    int32_t b = seed;
    {
      // q outside the seed's ball (the previous query was a face or more away): walk towards it
      // when it is a few balls away; a jump of the curve goes to the BVH at once.
      constexpr double kWalkReach = 6;
      if (!HoodReady(b)) {
        Traverse(s, seed);
        return;
      }
      const Hood& h = hoods[b];
      const double d2 = (s->q - h.c).squaredNorm();
      if (d2 >= h.s * h.s) {
        if (d2 >= kWalkReach * kWalkReach * h.s * h.s) {
          Traverse(s, seed);
          return;
        }
        b = Walk(*s, b);
      }
    }
    Consider(s, b);
    bool hopeless = false;
    for (int hop = 0; hop < kMaxHops; ++hop) {
      if (ScanHood(s, b, &hopeless)) return;
      if (hopeless || s->best_face < 0 || s->best_face == b) break;
      b = s->best_face;
    }
    EmbreeQuery(s, BestRadius(*s));
  }

  void PrepareHoods();
  void OrderFaces();
  Status BuildBvh(const IndexSettings& settings);
  uint64_t IndexBytes() const;
  bool HoodReady(int32_t f) const;

  ByteBuffer TakeScratch(size_t bytes) const {
    {
      std::lock_guard<std::mutex> lock(pool_mu);
      for (size_t i = 0; i < pool.size(); ++i) {
        if (pool[i].size >= bytes) {
          ByteBuffer b = std::move(pool[i]);
          pool.erase(pool.begin() + i);
          return b;
        }
      }
    }
    return AllocateBytes(bytes);
  }

  void ReturnScratch(ByteBuffer b) const {
    if (b.size == 0 || b.size > kMaxPooledBytes) return;
    std::lock_guard<std::mutex> lock(pool_mu);
    if (pool.size() < kPooledBuffers) {
      pool.push_back(std::move(b));
      return;
    }
    auto smallest = std::min_element(pool.begin(), pool.end(),
                                     [](const auto& x, const auto& y) { return x.size < y.size; });
    if (smallest->size < b.size) *smallest = std::move(b);
  }

  ClosestPoint Finish(const Search& s, double max_distance) const {
    ClosestPoint out;
    if (s.best_face < 0 || s.best_d2 > max_distance * max_distance) return out;
    out.face = orig[s.best_face];
    out.point = s.best.point;
    out.bary = s.best.bary;
    const double distance = std::sqrt(s.best_d2);
    out.feature = s.best.feature;
    out.local_index = s.best.local_index;
    const Vec3* n = &normals.face[out.face];
    if (out.feature == Feature::kEdge)
      n = &normals.edge[topo.face_edges[out.face][out.local_index]];
    if (out.feature == Feature::kVertex) n = &normals.vertex[mesh.faces[out.face][out.local_index]];
    out.signed_distance = (s.q - out.point).dot(*n) < 0 ? -distance : distance;
    return out;
  }
};

// What the neighbourhood lists need, for every face: the internal ids across its edges (the
// walk), its centroid and circumradius (the balls), and the lists' storage and flags.
void ClosestPointIndex::Impl::PrepareHoods() {
  const size_t nf = corners.size();
  std::vector<int32_t> internal(nf);
  for (size_t f = 0; f < nf; ++f) internal[orig[f]] = static_cast<int32_t>(f);
  ResizeLarge(&across, nf);
  ResizeLarge(&hoods, nf);
  ResizeLarge(&rho, nf);
  hood_state.reset(new std::atomic<uint8_t>[nf]);
  hood_faces.reset(new HoodFace[nf * kMaxHood]);  // not initialised: pages stay untouched
  tbb::parallel_for(size_t(0), nf, [&](size_t f) {
    const int32_t mf = orig[f];
    for (int k = 0; k < 3; ++k) {
      const auto row = topo.edge_faces.row(topo.face_edges[mf][k]);
      across[f][k] = -1;
      if (row.size() == 2) across[f][k] = internal[row[0] == mf ? row[1] : row[0]];
    }
    const auto& t = corners[f];
    const Vec3 c = (t[0] + t[1] + t[2]) / 3.0;
    rho[f] = std::max({(t[0] - c).norm(), (t[1] - c).norm(), (t[2] - c).norm()});
    hoods[f] = Hood{c, 0, 0};
    hood_state[f].store(0, std::memory_order_relaxed);
  });
}

// True when face f's list is ready, building it first if no thread has: one Embree query around
// its centroid c gathers the faces whose bounding sphere reaches within s of c, and those whose
// float bound from c is below s stay, nearest first; a face with more than kMaxHood of them gets
// the smaller ball that holds kMaxHood. False while another thread builds it.
bool ClosestPointIndex::Impl::HoodReady(int32_t f) const {
  uint8_t state = hood_state[f].load(std::memory_order_acquire);
  if (state == 2) return true;
  if (state == 1) return false;
  // The first time a face is asked for, its list is not built: a query costs less than a list
  // (about one BVH traversal against several), and on a mesh with about as many faces as scan
  // points, or for queries that land on new faces every time (pose hypotheses, turns), most
  // faces are never asked for again. The second time it is.
  if (state == 0) {
    hood_state[f].compare_exchange_strong(state, 3, std::memory_order_relaxed);
    return false;
  }
  if (!hood_state[f].compare_exchange_strong(state, 1)) return false;
  thread_local std::vector<int32_t> near;
  thread_local std::vector<std::pair<double, int32_t>> found;
  Hood& h = hoods[f];  // this thread owns the list until it publishes it
  const Vec3& c = h.c;
  const double want = kHoodFactor * rho[f];
  Search s = NewSearch(c, std::numeric_limits<double>::infinity());
  near.clear();
  s.collect = &near;
  s.collect_r = want;
  EmbreeQuery(&s, Radius(want, s.slack));
  found.clear();
  for (const int32_t g : near) {
    const double lb =
        std::sqrt(static_cast<double>(LowerBound2(prisms[g], s.qx, s.qy, s.qz))) - s.slack;
    if (lb < want) found.emplace_back(std::max(0.0, lb), g);
  }
  double radius = want;
  if (found.size() > kMaxHood) {
    std::nth_element(found.begin(), found.begin() + kMaxHood, found.end());
    radius = found[kMaxHood].first;
    found.resize(kMaxHood);
    found.erase(std::remove_if(found.begin(), found.end(),
                               [radius](const auto& e) { return e.first >= radius; }),
                found.end());
  }
  std::sort(found.begin(), found.end());
  h.s = radius * (1 - 1e-9);
  h.count = static_cast<uint32_t>(found.size());
  HoodFace* items = hood_faces.get() + static_cast<size_t>(f) * kMaxHood;
  for (size_t k = 0; k < found.size(); ++k) {
    items[k] = {found[k].second, std::nextafter(static_cast<float>(found[k].first), 0.0f)};
  }
  hood_state[f].store(2, std::memory_order_release);
  return true;
}

ClosestPointIndex::ClosestPointIndex(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
ClosestPointIndex::~ClosestPointIndex() = default;

// Internal face order (Morton curve of the centroids) and per-face data in that order (Build):
// corners for the exact tests, float bounds (prism, bounding sphere), and the mean edge length.
void ClosestPointIndex::Impl::OrderFaces() {
  const TriangleMesh& m = mesh;
  {
    std::vector<Vec3> centroids(m.faces.size());
    tbb::parallel_for(size_t(0), m.faces.size(), [&](size_t f) {
      const Tri& t = m.faces[f];
      centroids[f] = (m.vertices[t[0]] + m.vertices[t[1]] + m.vertices[t[2]]) / 3.0;
    });
    const std::vector<uint32_t> order = MortonOrder(centroids);
    orig.assign(order.begin(), order.end());
  }
  const size_t nf = m.faces.size();
  ResizeLarge(&corners, nf);
  ResizeLarge(&prisms, nf);
  tbb::parallel_for(size_t(0), nf, [&](size_t f) {
    const Tri& t = m.faces[orig[f]];
    corners[f] = {m.vertices[t[0]], m.vertices[t[1]], m.vertices[t[2]]};
    prisms[f] =
        MakePrism(m.vertices[t[0]] - origin, m.vertices[t[1]] - origin, m.vertices[t[2]] - origin);
  });
}

// The Embree device, scene and BVH over the faces in their internal order (Build).
Status ClosestPointIndex::Impl::BuildBvh(const IndexSettings& settings) {
  const TriangleMesh& m = mesh;
  const auto cancelled = [&] { return settings.cancel && settings.cancel->cancelled(); };
  // No "threads=" config: Embree must not install a process-wide tbb::global_control. Huge pages
  // for the BVH: first-touch faults and TLB misses dominate on large meshes (common/memory.h).
  device = rtcNewDevice("hugepages=1");
  if (!device) return InternalError("rtcNewDevice failed");
  rtcSetDeviceErrorFunction(device, OnEmbreeError, &errors);
  rtcSetDeviceMemoryMonitorFunction(device, OnEmbreeMemory, &errors);

  const auto t_bvh = Clock::now();
  scene = rtcNewScene(device);
  rtcSetSceneFlags(scene, settings.compact ? RTC_SCENE_FLAG_COMPACT : RTC_SCENE_FLAG_ROBUST);
  rtcSetSceneBuildQuality(
      scene, settings.high_quality ? RTC_BUILD_QUALITY_HIGH : RTC_BUILD_QUALITY_MEDIUM);
  if (settings.cancel) {
    rtcSetSceneProgressMonitorFunction(scene, OnBuildProgress,
                                       const_cast<CancelToken*>(settings.cancel));
  }
  if (cancelled()) return CancelledError("job cancelled");
  RTCGeometry geom = rtcNewGeometry(device, RTC_GEOMETRY_TYPE_TRIANGLE);
  auto* vb = static_cast<float*>(rtcSetNewGeometryBuffer(
      geom, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 3 * sizeof(float), m.vertices.size()));
  auto* ib = static_cast<uint32_t*>(rtcSetNewGeometryBuffer(
      geom, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 3 * sizeof(uint32_t), m.faces.size()));
  if (!vb || !ib) {
    rtcReleaseGeometry(geom);
    return ResourceExhaustedError("Embree could not allocate geometry buffers: " + errors.first);
  }
  tbb::parallel_for(size_t(0), m.vertices.size(), [&](size_t i) {
    const Vec3 p = m.vertices[i] - origin;
    for (int k = 0; k < 3; ++k) vb[3 * i + k] = static_cast<float>(p[k]);
  });
  tbb::parallel_for(size_t(0), m.faces.size(), [&](size_t f) {
    for (int k = 0; k < 3; ++k) ib[3 * f + k] = static_cast<uint32_t>(m.faces[orig[f]][k]);
  });
  rtcSetGeometryPointQueryFunction(geom, &Impl::PointQueryCallback);
  rtcCommitGeometry(geom);
  rtcAttachGeometry(scene, geom);
  rtcReleaseGeometry(geom);
  rtcCommitScene(scene);
  stats.bvh_seconds = Seconds(t_bvh);
  // A build stopped by the progress monitor reports RTC_ERROR_CANCELLED to the error callback.
  if (cancelled()) return CancelledError("job cancelled");
  {
    std::lock_guard<std::mutex> lock(errors.mu);
    if (!errors.first.empty()) return InternalError(errors.first);
  }
  return OkStatus();
}

// The index's memory beside the BVH: mesh, topology, per-face data, normals, neighbourhoods.
uint64_t ClosestPointIndex::Impl::IndexBytes() const {
  const TriangleMesh& m = mesh;
  const auto& t = topo;
  return m.vertices.size() * sizeof(Vec3) + m.faces.size() * sizeof(Tri) +
         (t.vertex_faces.items.size() + t.edge_faces.items.size() + t.face_faces.items.size()) * 4 +
         (t.vertex_faces.offsets.size() + t.edge_faces.offsets.size() +
          t.face_faces.offsets.size()) *
             8 +
         t.edges.size() * 8 + t.face_edges.size() * 12 +
         prisms.size() * (sizeof(Prism) + 4 + 9 * sizeof(double)) +
         (normals.face.size() + normals.edge.size() + normals.vertex.size()) * sizeof(Vec3) +
         hoods.size() *
             (sizeof(Impl::Hood) + 1 + sizeof(double) + kMaxHood * sizeof(Impl::HoodFace)) +
         across.size() * sizeof(across[0]);
}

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
  const auto cancelled = [&] { return settings.cancel && settings.cancel->cancelled(); };
  impl->topo = mesh::BuildTopology(m);
  if (cancelled()) return CancelledError("job cancelled");
  impl->normals = mesh::ComputePseudoNormals(m, impl->topo);

  const Aabb box = ComputeAabb(m.vertices);
  impl->origin = 0.5 * (box.min + box.max);
  // Float rounding of (v - origin) and of the query is below 2^-23 of the largest magnitude;
  // 8 ulps of the half-diagonal is a safe margin (about 1e-5 mm on a 10 m part).
  impl->radius_slack =
      static_cast<float>(8 * std::ldexp(1.0, -23) * (0.5 * box.diagonal() + 1e-30));
  impl->OrderFaces();
  DELTAVOL_RETURN_IF_ERROR(impl->BuildBvh(settings));
  impl->stats.bvh_bytes = static_cast<uint64_t>(std::max<int64_t>(0, impl->errors.bytes.load()));
  if (settings.neighbourhoods) impl->PrepareHoods();
  impl->stats.index_bytes = impl->IndexBytes();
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
// blocks, one task each. Within a block each query starts from the face its predecessor found
// (LocalSearch: the neighbourhood certificate, else the BVH with the radius found so far).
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
  const size_t n = points.size();
  // One scratch block, from the index's pool (huge pages when fresh: first-touch faults of 4 KiB
  // pages would cost more than the sort): Morton keys, the radix sort's second buffer, and the
  // queries in curve order.
  ByteBuffer scratch;
  std::span<const uint64_t> keys;
  std::span<const Vec3> queries = points;
  if (settings.sort_queries && n > 1) {
    scratch = impl_->TakeScratch(n * (2 * sizeof(uint64_t) + sizeof(Vec3)));
    auto* key_data = reinterpret_cast<uint64_t*>(scratch.data.get());
    auto* sorted = reinterpret_cast<Vec3*>(key_data + 2 * n);
    MortonSort(points, {key_data, n}, {key_data + n, n});
    tbb::parallel_for(size_t(0), n, [&](size_t k) {
      new (&sorted[k]) Vec3(points[static_cast<uint32_t>(key_data[k])]);
    });
    keys = {key_data, n};
    queries = {sorted, n};
  }
  const size_t block = std::max<size_t>(1, settings.block_size);
  const Impl& impl = *impl_;
  const bool local = settings.local_search && !impl.hoods.empty();
  // simple_partitioner + fixed block: the same blocks, hence the same seeds, for any thread count.
  tbb::parallel_for(
      tbb::blocked_range<size_t>(0, n, block),
      [&](const tbb::blocked_range<size_t>& r) {
        // Results in curve order first, then scattered to input order in one burst: random
        // stores between the searches stall them (docs/benchmarks.md).
        thread_local std::vector<ClosestPoint> staged;
        staged.resize(r.size());
        int32_t prev_face = -1;
        for (size_t k = r.begin(); k != r.end(); ++k) {
          ClosestPoint& result = staged[k - r.begin()];
          const Vec3& q = queries[k];
          if (!q.allFinite()) {
            result = ClosestPoint();
            continue;
          }
          Impl::Search s = impl.NewSearch(q, settings.max_distance);
          const int32_t seed = settings.seed_radius ? prev_face : -1;
          if (seed >= 0 && local) {
            impl.LocalSearch(&s, seed);
          } else {
            impl.Traverse(&s, seed);
          }
          result = impl.Finish(s, settings.max_distance);
          if (s.best_face >= 0) prev_face = s.best_face;
        }
        for (size_t k = r.begin(); k != r.end(); ++k) {
          (*out)[keys.empty() ? k : static_cast<uint32_t>(keys[k])] = staged[k - r.begin()];
        }
      },
      tbb::simple_partitioner());
  impl_->ReturnScratch(std::move(scratch));
}

const TriangleMesh& ClosestPointIndex::mesh() const { return impl_->mesh; }
const mesh::MeshTopology& ClosestPointIndex::topology() const { return impl_->topo; }
const mesh::PseudoNormals& ClosestPointIndex::pseudo_normals() const { return impl_->normals; }
const IndexStats& ClosestPointIndex::stats() const { return impl_->stats; }

size_t ClosestPointIndex::neighbourhoods_built() const {
  size_t n = 0;
  if (impl_->hood_state) {
    for (size_t f = 0; f < impl_->hoods.size(); ++f) {
      n += impl_->hood_state[f].load(std::memory_order_acquire) == 2;
    }
  }
  return n;
}

}  // namespace deltavol::spatial
