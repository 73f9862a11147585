// ClosestPointIndex: point-to-mesh closest points, unsigned and signed distances, on an Embree 3
// BVH (Embree stays behind the PIMPL, after Open3D's RaycastingScene).
//
// Build once per reference mesh, then query from any number of threads: every method is const and
// thread-safe. The mesh must be indexed (welded) for signed distances to be meaningful; the sign
// comes from the angle-weighted pseudo-normal of the closest feature (face, edge or vertex), which
// is exact for a closed, consistently oriented mesh (Baerentzen & Aanaes 2005).
//
// Frames and units: queries and results are in the mesh frame, mm.
//
// Batch queries (QueryBatch) run in parallel with TBB in the caller's task arena. They are sorted
// along a Morton curve and each query starts from the face its predecessor found: the exact
// distance d to it bounds the answer. Every face has a neighbourhood, built the second time a
// batch needs it (a face asked for once, by a pass of about one query per face or by queries
// that land somewhere new every time, gets the BVH instead): a ball B(c, s) around its centroid
// and the list of all faces that come within s of c (IndexSettings::neighbourhoods). A face
// closer to q than d lies within |q - c| + d of c, so when |q - c| + d < s the list holds the
// answer and scanning it (float bounds first, exact tests after) is a certificate; otherwise a
// walk across edges or the best face found picks the next ball, and after a few balls, or when q
// lies outside the ball, Embree's BVH traversal finishes with radius d. Ties between triangles at
// the same distance go to the lowest face id, so results are bit-identical for any thread count,
// any batching and the naive per-point query.
#pragma once

#include <cmath>
#include <cstdint>
#include <limits>
#include <memory>
#include <span>
#include <vector>

#include "common/cancel.h"
#include "common/geometry.h"
#include "common/status.h"
#include "mesh/normals.h"
#include "mesh/topology.h"
#include "spatial/point_triangle.h"

namespace deltavol::spatial {

struct IndexSettings {
  // Embree scene layout. false (default): RTC_SCENE_FLAG_ROBUST, 8-wide BVH, ~81 B/triangle.
  // true: RTC_SCENE_FLAG_COMPACT, 4-wide BVH with index-only leaves, ~54 B/triangle, slower
  // for point queries (docs/benchmarks.md).
  bool compact = false;
  // RTC_BUILD_QUALITY_HIGH (SAH with spatial splits off) instead of MEDIUM.
  bool high_quality = false;
  // Per-face neighbourhoods for batch queries, each built the second time a batch needs it
  // (about 2 us per face; 244 B per triangle reserved, touched only where queries land;
  // docs/benchmarks.md). Without them batches use the seeded BVH traversal alone.
  bool neighbourhoods = true;
  // Checked between the build's steps and by Embree during the BVH build (its progress
  // monitor): Build returns CANCELLED soon after it is set. Not owned; may be null.
  const CancelToken* cancel = nullptr;
};

struct QuerySettings {
  // Points farther than this from the mesh get no result (face == -1). mm.
  double max_distance = std::numeric_limits<double>::infinity();
  // Spatially coherent order (Morton curve) for batch queries.
  bool sort_queries = true;
  // Seed each query's radius from its predecessor's triangle (needs a predecessor in the batch).
  bool seed_radius = true;
  // From the seed, certify the answer from the face neighbourhoods before any BVH traversal
  // (needs seed_radius and an index built with neighbourhoods).
  bool local_search = true;
  // Queries per task; seeding runs within one block. Results do not depend on this value.
  size_t block_size = 256;
};

// 64 bytes, one cache line: batches scatter results to input order, one line per result.
struct alignas(64) ClosestPoint {
  Vec3 point = Vec3::Zero();  // closest point on the mesh
  Vec3 bary = Vec3::Zero();   // barycentric weights of `point` in `face` (a, b, c)
  double signed_distance = std::numeric_limits<double>::infinity();  // > 0 outside
  int32_t face = -1;  // -1: nothing within max_distance
  Feature feature = Feature::kNone;
  uint8_t local_index = 0;  // vertex or edge of `face` for kVertex / kEdge

  bool found() const { return face >= 0; }
  double distance() const { return std::abs(signed_distance); }  // |q - point|
};
static_assert(sizeof(ClosestPoint) == 64);

struct IndexStats {
  double build_seconds = 0;  // topology, pseudo-normals, per-face data, BVH
  double bvh_seconds = 0;    // Embree BVH commit alone
  uint64_t bvh_bytes = 0;    // bytes Embree allocated for the scene (memory monitor)
  uint64_t index_bytes = 0;  // our own arrays (mesh copy, topology, pseudo-normals,
                             // neighbourhoods)
};

class ClosestPointIndex {
 public:
  // INVALID_ARGUMENT for an empty mesh, indices out of range or non-finite vertices;
  // INTERNAL if Embree fails (its message is included); CANCELLED (settings.cancel).
  static StatusOr<std::unique_ptr<ClosestPointIndex>> Build(TriangleMesh mesh,
                                                            const IndexSettings& settings = {});
  ~ClosestPointIndex();
  ClosestPointIndex(const ClosestPointIndex&) = delete;
  ClosestPointIndex& operator=(const ClosestPointIndex&) = delete;

  // One point. Unsorted and unseeded: the reference behaviour of the batch query.
  ClosestPoint Query(const Vec3& q,
                     double max_distance = std::numeric_limits<double>::infinity()) const;

  // N points in parallel; out[i] answers points[i]. The second form reuses the caller's buffer.
  // The index keeps the scratch of a batch (40 B per point, buffers up to 64 MiB) for the next.
  std::vector<ClosestPoint> QueryBatch(std::span<const Vec3> points,
                                       const QuerySettings& settings = {}) const;
  void QueryBatch(std::span<const Vec3> points, const QuerySettings& settings,
                  std::vector<ClosestPoint>* out) const;

  const TriangleMesh& mesh() const;
  const mesh::MeshTopology& topology() const;
  const mesh::PseudoNormals& pseudo_normals() const;
  const IndexStats& stats() const;
  // Faces whose neighbourhood list has been built so far (on demand, by batch queries).
  size_t neighbourhoods_built() const;

 private:
  struct Impl;
  explicit ClosestPointIndex(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// Morton (Z-order) permutation of points: order[k] is the index of the k-th point along the curve
// (a 1024^3 grid over the points' bounding box, stable radix sort: ties keep input order).
std::vector<uint32_t> MortonOrder(std::span<const Vec3> points);

}  // namespace deltavol::spatial
