#include "segmentation/segmentation.h"

#include <algorithm>
#include <functional>
#include <queue>

#include "spatial/point_grid.h"

namespace deltavol::segmentation {
namespace {

bool InsideAlphaBox(const TriangleMesh& m, int32_t f, const Vec3& p, double alpha) {
  Aabb box;
  for (int k = 0; k < 3; ++k) box.Extend(m.vertices[m.faces[f][k]]);
  const double margin = alpha * box.extent().maxCoeff();
  return (p.array() >= box.min.array() - margin).all() &&
         (p.array() <= box.max.array() + margin).all();
}

double FaceArea(const TriangleMesh& m, int32_t f) {
  const Tri& t = m.faces[f];
  return 0.5 *
         (m.vertices[t[1]] - m.vertices[t[0]]).cross(m.vertices[t[2]] - m.vertices[t[0]]).norm();
}

// Labels edge-connected components of the faces with in_set[f] == want; -1 elsewhere.
int32_t Components(const mesh::MeshTopology& topo, const std::vector<uint8_t>& in_set, uint8_t want,
                   std::vector<int32_t>* label) {
  const size_t nf = in_set.size();
  label->assign(nf, -1);
  int32_t count = 0;
  std::queue<int32_t> q;
  for (size_t f0 = 0; f0 < nf; ++f0) {
    if (in_set[f0] != want || (*label)[f0] >= 0) continue;
    (*label)[f0] = count;
    q.push(static_cast<int32_t>(f0));
    while (!q.empty()) {
      const int32_t f = q.front();
      q.pop();
      for (int32_t g : topo.face_faces.row(f)) {
        if (in_set[g] == want && (*label)[g] < 0) {
          (*label)[g] = count;
          q.push(g);
        }
      }
    }
    ++count;
  }
  return count;
}

// Adds every face that shares a vertex with a face of the set.
void DilateByVertexRing(const TriangleMesh& m, const mesh::MeshTopology& topo,
                        std::vector<uint8_t>* in_set) {
  std::vector<uint8_t> touched(m.vertices.size(), 0);
  for (size_t f = 0; f < m.faces.size(); ++f) {
    if ((*in_set)[f]) {
      for (int k = 0; k < 3; ++k) touched[m.faces[f][k]] = 1;
    }
  }
  for (size_t v = 0; v < touched.size(); ++v) {
    if (!touched[v]) continue;
    for (int32_t f : topo.vertex_faces.row(v)) (*in_set)[f] = 1;
  }
}

// Marks both nodes of every pinch edge (an edge inside the set whose nodes are both on the set's
// boundary). Returns whether there is any.
bool MarkPinchNodes(const TriangleMesh& m, const mesh::MeshTopology& topo,
                    const std::vector<uint8_t>& in_set, std::vector<uint8_t>* pinch) {
  std::vector<uint8_t> on_boundary(m.vertices.size(), 0);
  for (size_t e = 0; e < topo.edges.size(); ++e) {
    int inside = 0, total = 0;
    for (int32_t f : topo.edge_faces.row(e)) inside += in_set[f], ++total;
    if (inside > 0 && inside < total)
      on_boundary[topo.edges[e][0]] = on_boundary[topo.edges[e][1]] = 1;
    if (inside > 0 && total == 1) on_boundary[topo.edges[e][0]] = on_boundary[topo.edges[e][1]] = 1;
  }
  pinch->assign(m.vertices.size(), 0);
  bool any = false;
  for (size_t e = 0; e < topo.edges.size(); ++e) {
    const auto row = topo.edge_faces.row(e);
    if (row.size() != 2 || !in_set[row[0]] || !in_set[row[1]]) continue;
    const int32_t a = topo.edges[e][0], b = topo.edges[e][1];
    if (on_boundary[a] && on_boundary[b]) {
      (*pinch)[a] = (*pinch)[b] = 1;
      any = true;
    }
  }
  return any;
}

// Point-level hysteresis (DamageSettings::cluster_spacings): clears `low[i]` for the points of
// every cluster of low points (at most `link` apart) that holds fewer than `min_deep` points
// deeper than `high` and none deeper than kNoNoiseDip x high. Returns how many it cleared.
template <typename Depth>
StatusOr<uint64_t> DropSmallClusters(std::span<const Vec3> points,
                                     const std::vector<spatial::ClosestPoint>& hits, Depth depth,
                                     double high, double link, uint64_t min_deep,
                                     std::vector<uint8_t>* low) {
  std::vector<Vec3> pts;
  std::vector<uint32_t> id;
  for (size_t i = 0; i < points.size(); ++i) {
    if ((*low)[i]) pts.push_back(points[i]), id.push_back(static_cast<uint32_t>(i));
  }
  if (pts.empty()) return uint64_t{0};
  DELTAVOL_ASSIGN_OR_RETURN(const std::vector<uint32_t> cluster, spatial::PointClusters(pts, link));
  std::vector<double> d(pts.size());
  for (size_t k = 0; k < pts.size(); ++k) d[k] = depth(hits[id[k]]);
  const std::vector<uint8_t> damage = DamageClusterFlags(cluster, d, high, min_deep);
  uint64_t cleared = 0;
  for (size_t k = 0; k < pts.size(); ++k) {
    if (damage[cluster[k]]) continue;
    (*low)[id[k]] = 0;
    ++cleared;
  }
  return cleared;
}

}  // namespace

std::vector<uint8_t> DamageClusterFlags(std::span<const uint32_t> cluster,
                                        std::span<const double> depth, double high,
                                        uint64_t min_deep, bool dip_rule) {
  const size_t n = cluster.empty() ? 0 : *std::max_element(cluster.begin(), cluster.end()) + 1;
  std::vector<uint64_t> deep(n, 0);
  std::vector<double> deepest(n, 0);
  for (size_t k = 0; k < cluster.size(); ++k) {
    deep[cluster[k]] += depth[k] < -high;
    deepest[cluster[k]] = std::min(deepest[cluster[k]], depth[k]);
  }
  std::vector<uint8_t> out(n);
  for (size_t c = 0; c < n; ++c) {
    out[c] = deep[c] >= min_deep || (dip_rule && deepest[c] < -kNoNoiseDip * high);
  }
  return out;
}

namespace {

Status CheckDamageSettings(const DamageSettings& s) {
  if (!(s.threshold_mm >= 0))
    return InvalidArgumentError("threshold_mm must be >= 0 (0 = automatic)");
  if (!(s.low_fraction > 0 && s.low_fraction <= 1) || !(s.high_sigmas > 0) ||
      !(s.low_sigmas > 0 && s.low_sigmas <= s.high_sigmas) || !(s.min_threshold_mm > 0)) {
    return InvalidArgumentError(
        "damage: need 0 < low_fraction <= 1, 0 < low_sigmas <= high_sigmas, "
        "min_threshold_mm > 0");
  }
  if (!(s.alpha >= 0)) return InvalidArgumentError("alpha must be >= 0");
  if (!(s.cluster_spacings >= 0)) return InvalidArgumentError("cluster_spacings must be >= 0");
  return OkStatus();
}

// Thresholds: fixed, or from the robust noise of the signed distances (1.4826 x their median
// absolute value).
void SetThresholds(const DamageSettings& s, SegmentationResult* r) {
  std::vector<double> a;
  a.reserve(r->hits.size());
  for (const auto& h : r->hits) {
    if (h.found()) a.push_back(std::abs(h.signed_distance));
  }
  if (!a.empty()) {
    std::nth_element(a.begin(), a.begin() + a.size() / 2, a.end());
    r->noise_sigma_mm = 1.4826 * a[a.size() / 2];
  }
  if (s.threshold_mm > 0) {
    r->high_threshold_mm = s.threshold_mm;
    r->low_threshold_mm = s.low_fraction * s.threshold_mm;
  } else {
    r->high_threshold_mm = std::max(s.high_sigmas * r->noise_sigma_mm, s.min_threshold_mm);
    r->low_threshold_mm = std::max(s.low_sigmas * r->noise_sigma_mm, s.min_threshold_mm);
  }
}

// Hysteresis on the faces: the faces receiving a `deep` point deeper than high seed, those
// receiving one deeper than low may join; grown from the seeds over edge-adjacent faces (Sec.
// 4.3's M_segmented). `depth(i)`: point i's signed depth on the segmented side.
std::vector<uint8_t> GrowFromSeeds(const TriangleMesh& m, const mesh::MeshTopology& topo,
                                   const SegmentationResult& r, const std::vector<uint8_t>& deep,
                                   const std::function<double(size_t)>& depth) {
  std::vector<uint8_t> seed(m.faces.size(), 0), weak(m.faces.size(), 0);
  for (size_t i = 0; i < deep.size(); ++i) {
    if (!deep[i]) continue;
    weak[r.hits[i].face] = 1;
    if (depth(i) < -r.high_threshold_mm) seed[r.hits[i].face] = 1;
  }
  std::vector<uint8_t> segmented = seed;
  std::queue<int32_t> q;
  for (size_t f = 0; f < seed.size(); ++f) {
    if (seed[f]) q.push(static_cast<int32_t>(f));
  }
  while (!q.empty()) {
    const int32_t f = q.front();
    q.pop();
    for (int32_t g : topo.face_faces.row(f)) {
      if (weak[g] && !segmented[g]) {
        segmented[g] = 1;
        q.push(g);
      }
    }
  }
  return segmented;
}

// One ring of faces around the damaged ones: the shallow rim of the damage, below the threshold,
// joins the region, and its boundary nodes sit where the surface is undamaged. Pinch edges
// (interior edges whose two nodes are both boundary nodes: the offset moves neither, so the
// shell would touch itself along the edge) get the faces around both nodes, until none is left
// (at most 8 rounds).
void DilateWithoutPinches(const TriangleMesh& m, const mesh::MeshTopology& topo,
                          std::vector<uint8_t>* segmented) {
  DilateByVertexRing(m, topo, segmented);
  std::vector<uint8_t> pinch;
  for (int round = 0; round < 8 && MarkPinchNodes(m, topo, *segmented, &pinch); ++round) {
    for (size_t v = 0; v < pinch.size(); ++v) {
      if (!pinch[v]) continue;
      for (int32_t f : topo.vertex_faces.row(v)) (*segmented)[f] = 1;
    }
  }
}

// Components of the rest of the mesh: each one, except the largest (by area), that borders a
// single region and is smaller than it is enclosed by it: a hole, filled (its faces take the
// region's label). Returns the faces filled.
uint64_t FillHoles(const TriangleMesh& m, const mesh::MeshTopology& topo,
                   const std::vector<uint8_t>& segmented, int32_t n_regions,
                   std::vector<int32_t>* label) {
  std::vector<int32_t> rest;
  const int32_t n_rest = Components(topo, segmented, 0, &rest);
  std::vector<double> rest_area(n_rest, 0), region_area(n_regions, 0);
  std::vector<int32_t> border(n_rest, -1);  // the single bordering region, or -2 for several
  for (size_t f = 0; f < m.faces.size(); ++f) {
    const double a = FaceArea(m, static_cast<int32_t>(f));
    if ((*label)[f] >= 0) {
      region_area[(*label)[f]] += a;
      continue;
    }
    rest_area[rest[f]] += a;
    for (int32_t g : topo.face_faces.row(f)) {
      if ((*label)[g] < 0) continue;
      int32_t& b = border[rest[f]];
      b = (b == -1 || b == (*label)[g]) ? (*label)[g] : -2;
    }
  }
  const int32_t largest = static_cast<int32_t>(
      std::max_element(rest_area.begin(), rest_area.end()) - rest_area.begin());
  uint64_t filled = 0;
  for (size_t f = 0; f < m.faces.size(); ++f) {
    if ((*label)[f] >= 0) continue;
    const int32_t c = rest[f];
    if (c == largest || border[c] < 0 || rest_area[c] >= region_area[border[c]]) continue;
    (*label)[f] = border[c];
    ++filled;
  }
  return filled;
}

}  // namespace

StatusOr<SegmentationResult> Segment(const spatial::ClosestPointIndex& index,
                                     std::span<const Vec3> points, const DamageSettings& s,
                                     const CancelToken* cancel, Side side,
                                     const std::vector<spatial::ClosestPoint>* hits,
                                     double spacing_mm) {
  DELTAVOL_RETURN_IF_ERROR(CheckDamageSettings(s));
  // Signed depth below the surface on the side that is segmented.
  const double sign = side == Side::kExcess ? -1.0 : 1.0;
  auto depth = [sign](const spatial::ClosestPoint& h) { return sign * h.signed_distance; };
  const TriangleMesh& m = index.mesh();
  const mesh::MeshTopology& topo = index.topology();
  SegmentationResult r;
  r.hits = hits && hits->size() == points.size() ? *hits : index.QueryBatch(points);
  if (cancel && cancel->cancelled()) return CancelledError("segmentation cancelled");
  SetThresholds(s, &r);
  const double high = r.high_threshold_mm, low = r.low_threshold_mm;
  std::vector<uint8_t> deep(points.size(), 0);  // deeper than low, inside the alpha box
  for (size_t i = 0; i < points.size(); ++i) {
    const auto& h = r.hits[i];
    if (!h.found()) continue;
    if (depth(h) > high) {
      ++r.excess_points;
      continue;
    }
    if (depth(h) >= -low) continue;
    if (s.alpha > 0 && !InsideAlphaBox(m, h.face, points[i], s.alpha)) {
      ++r.outside_alpha_boxes;
      continue;
    }
    deep[i] = 1;
  }
  if (s.cluster_spacings > 0 && spacing_mm > 0) {
    DELTAVOL_ASSIGN_OR_RETURN(
        r.noise_points,
        DropSmallClusters(points, r.hits, depth, high, s.cluster_spacings * spacing_mm,
                          std::max<uint64_t>(1, s.min_region_points), &deep));
  }
  std::vector<uint8_t> segmented =
      GrowFromSeeds(m, topo, r, deep, [&](size_t i) { return depth(r.hits[i]); });
  std::vector<uint8_t> damaged(points.size(), 0);
  for (size_t i = 0; i < points.size(); ++i) {
    if (deep[i] && segmented[r.hits[i].face]) {
      damaged[i] = 1;
      ++r.damaged_points;
    }
  }
  if (s.dilate) DilateWithoutPinches(m, topo, &segmented);
  std::vector<int32_t> label;
  const int32_t n_regions = Components(topo, segmented, 1, &label);
  if (s.fill_holes && n_regions > 0) {
    r.filled_hole_faces = FillHoles(m, topo, segmented, n_regions, &label);
  }
  std::vector<Region> regions(n_regions);
  for (size_t f = 0; f < m.faces.size(); ++f) {
    if (label[f] >= 0) regions[label[f]].faces.push_back(static_cast<int32_t>(f));
  }
  // Offset input: every point that projects onto the region and is not above the threshold
  // (damaged points and the undamaged ones around the rim on the same faces).
  for (size_t i = 0; i < points.size(); ++i) {
    const auto& h = r.hits[i];
    if (!h.found() || label[h.face] < 0 || depth(h) > high) continue;
    Region& reg = regions[label[h.face]];
    reg.points.push_back(static_cast<uint32_t>(i));
    reg.damaged_points += damaged[i];
  }
  for (Region& reg : regions) {
    (reg.damaged_points >= s.min_region_points ? r.regions : r.ignored).push_back(std::move(reg));
  }
  return r;
}

}  // namespace deltavol::segmentation
