#include "preprocess/point_normals.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>

#include "spatial/point_grid.h"

namespace deltavol::preprocess {
namespace {

// Weighted second moments of offsets: sum w, sum w q, sum w q q^T (upper triangle).
struct Moments {
  double w = 0, x = 0, y = 0, z = 0, xx = 0, xy = 0, xz = 0, yy = 0, yz = 0, zz = 0;
  void Add(const Vec3& q, double wt) {
    w += wt;
    x += wt * q.x(), y += wt * q.y(), z += wt * q.z();
    xx += wt * q.x() * q.x(), xy += wt * q.x() * q.y(), xz += wt * q.x() * q.z();
    yy += wt * q.y() * q.y(), yz += wt * q.y() * q.z(), zz += wt * q.z() * q.z();
  }
  // Adds moments taken about a point `shift` away from this one's centre (q -> q + shift).
  void AddShifted(const Moments& m, const Vec3& t) {
    const double sx = m.x, sy = m.y, sz = m.z;
    w += m.w;
    x += sx + m.w * t.x(), y += sy + m.w * t.y(), z += sz + m.w * t.z();
    xx += m.xx + 2 * sx * t.x() + m.w * t.x() * t.x();
    yy += m.yy + 2 * sy * t.y() + m.w * t.y() * t.y();
    zz += m.zz + 2 * sz * t.z() + m.w * t.z() * t.z();
    xy += m.xy + sx * t.y() + sy * t.x() + m.w * t.x() * t.y();
    xz += m.xz + sx * t.z() + sz * t.x() + m.w * t.x() * t.z();
    yz += m.yz + sy * t.z() + sz * t.y() + m.w * t.y() * t.z();
  }
  // The covariance's eigen decomposition; false when the weights vanish.
  bool Plane(Vec3* centre, Vec3* normal, Vec3* eigenvalues) const {
    if (!(w > 0)) return false;
    const Vec3 c(x / w, y / w, z / w);
    Eigen::Matrix3d cov;
    cov << xx / w - c.x() * c.x(), xy / w - c.x() * c.y(), xz / w - c.x() * c.z(), 0,
        yy / w - c.y() * c.y(), yz / w - c.y() * c.z(), 0, 0, zz / w - c.z() * c.z();
    cov(1, 0) = cov(0, 1), cov(2, 0) = cov(0, 2), cov(2, 1) = cov(1, 2);
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig;
    eig.computeDirect(cov);
    *centre = c;
    *eigenvalues = eig.eigenvalues();  // ascending
    *normal = eig.eigenvectors().col(0).normalized();
    return true;
  }
};

// Robust PCA (iteratively reweighted): a neighbour's weight falls with its distance from the
// current plane, so a point near a crease (a pocket's rim, a dent's edge) takes the plane of its
// own sheet instead of a bevel between the two. Offsets d are relative to the point (no
// cancellation far from the origin). Returns false with fewer than min_count neighbours.
bool RobustPlane(std::span<const Vec3> d, int passes, double scale, uint32_t min_count,
                 Vec3* normal, Vec3* eigenvalues) {
  if (d.size() < min_count) return false;
  Vec3 centre = Vec3::Zero();
  // Tukey's biweight (1 - (off / 2 scale)^2)^2: close to exp(-(off / scale)^2) for small
  // offsets, zero beyond 2 scales (where that is below 2 %), and no exp per neighbour.
  // The passes stop once the plane no longer moves (a flat neighbourhood after one reweighting).
  const double inv_c = 0.5 / scale;
  for (int pass = 0; pass < 1 + passes; ++pass) {
    Moments m;
    for (const Vec3& q : d) {
      double w = 1;
      if (pass > 0) {
        const double u = normal->dot(q - centre) * inv_c;
        const double t = std::max(0.0, 1 - u * u);
        w = t * t;
      }
      if (w > 0) m.Add(q, w);
    }
    const Vec3 before = *normal, before_c = centre;
    if (!m.Plane(&centre, normal, eigenvalues)) return pass > 0;
    if (pass > 0 && std::abs(normal->dot(before)) > 1 - 1e-8 &&
        std::abs(normal->dot(centre - before_c)) < 1e-4 * scale) {
      break;
    }
  }
  return true;
}

Vec3 PlainNormal(std::span<const Vec3> d) {
  Moments m;
  for (const Vec3& q : d) m.Add(q, 1);
  Vec3 centre = Vec3::Zero(), normal = Vec3::Zero(), ev = Vec3::Zero();
  m.Plane(&centre, &normal, &ev);
  return normal;
}

// A binary max-heap of vertices keyed by (agreement, from) with decrease-key: Prim's method
// touches every edge once and the heap holds each vertex at most once. Order: higher agreement
// first, then the lower vertex, then (within a vertex) the lower `from`, so the tree does not
// depend on the thread count or on the order edges are seen in.
class VertexHeap {
 public:
  explicit VertexHeap(size_t n) : key_(n, -1), from_(n, 0), pos_(n, -1) {}
  bool empty() const { return heap_.empty(); }
  // Offers `from` as v's parent with `agreement`; keeps the better of it and v's current offer.
  void Offer(uint32_t v, double agreement, uint32_t from) {
    if (pos_[v] >= 0 && !(agreement > key_[v] || (agreement == key_[v] && from < from_[v]))) {
      return;
    }
    key_[v] = agreement;
    from_[v] = from;
    if (pos_[v] < 0) {
      pos_[v] = static_cast<int64_t>(heap_.size());
      heap_.push_back(v);
    }
    Up(static_cast<size_t>(pos_[v]));
  }
  // The best vertex and its parent (from == v: a seed).
  uint32_t Pop(uint32_t* from) {
    const uint32_t v = heap_[0];
    *from = from_[v];
    pos_[v] = -2;  // done: never offered again
    heap_[0] = heap_.back();
    heap_.pop_back();
    if (!heap_.empty()) {
      pos_[heap_[0]] = 0;
      Down(0);
    }
    return v;
  }
  bool Done(uint32_t v) const { return pos_[v] == -2; }
  // Marks a vertex done without passing through the heap (a fixed seed).
  void Settle(uint32_t v) { pos_[v] = -2; }

 private:
  bool Better(uint32_t a, uint32_t b) const {
    return key_[a] != key_[b] ? key_[a] > key_[b] : a < b;
  }
  void Up(size_t i) {
    while (i > 0) {
      const size_t p = (i - 1) / 2;
      if (!Better(heap_[i], heap_[p])) break;
      Swap(i, p);
      i = p;
    }
  }
  void Down(size_t i) {
    for (;;) {
      size_t best = i;
      for (size_t c = 2 * i + 1; c <= 2 * i + 2 && c < heap_.size(); ++c) {
        if (Better(heap_[c], heap_[best])) best = c;
      }
      if (best == i) return;
      Swap(i, best);
      i = best;
    }
  }
  void Swap(size_t i, size_t j) {
    std::swap(heap_[i], heap_[j]);
    pos_[heap_[i]] = static_cast<int64_t>(i);
    pos_[heap_[j]] = static_cast<int64_t>(j);
  }
  std::vector<double> key_;
  std::vector<uint32_t> from_;
  std::vector<int64_t> pos_;  // -1 never offered, -2 popped
  std::vector<uint32_t> heap_;
};

// VoteOrientation (point_normals.h) on a grid of cell >= radius. Where a dent meets the
// intact surface at a knife edge, the points of the dent's wall within the on-surface band
// near the edge are reached from the intact surface first, across the edge, and face into the
// part (libcgal's anchor: 5 points at its tip, whose fits made 0.4 mm^3 of removed material
// look intact); the rest of the wall, oriented along it, surrounds them.
uint64_t Vote(const spatial::PointGrid& grid, std::span<const Vec3> points,
              std::span<const uint8_t> may_flip, double radius, double same_cos, double plane_tol,
              OrientedNormals* out) {
  constexpr int kVotePasses = 3;
  const size_t n = points.size();
  std::vector<uint8_t> flip(n, 0), changed(n, 0);
  for (int pass = 0; pass < kVotePasses; ++pass) {
    tbb::parallel_for(tbb::blocked_range<size_t>(0, n, 1024), [&](const auto& r) {
      for (size_t i = r.begin(); i < r.end(); ++i) {
        flip[i] = 0;
        if (!out->valid[i] || !may_flip[i]) continue;
        const Vec3& ni = out->normals[i];
        uint32_t same = 0, other = 0;
        grid.ForEachWithin(points[i], radius, [&](uint32_t j, double d2) {
          if (j == i || !out->valid[j]) return;
          const double c = ni.dot(out->normals[j]);
          if (std::abs(c) < same_cos) return;  // another sheet
          // Off its plane by more than the noise: across a wall (the far side of a knife edge
          // of 8 degrees lies 0.1 mm off where it is 0.7 mm from the edge). One facing the other
          // way counts only within the noise of the plane itself; one facing the same way also
          // where the sheet curves away (a fifth of the offset's length).
          const double off = std::abs(ni.dot(points[j] - points[i]));
          if (off > (c > 0 ? std::max(0.5 * plane_tol, 0.2 * std::sqrt(d2)) : 0.5 * plane_tol)) {
            return;
          }
          (c > 0 ? same : other) += 1;
        });
        flip[i] = other > same;
      }
    });
    size_t flipped = 0;
    for (size_t i = 0; i < n; ++i) {
      if (flip[i]) out->normals[i] = -out->normals[i], ++flipped, ++changed[i];
    }
    if (flipped == 0) break;
  }
  uint64_t net = 0;
  for (uint8_t c : changed) net += c & 1;
  return net;
}

// The normal estimation's shared state: inputs, outputs, the plain PCA guides and the
// orientation graph (each point's PCA neighbours, radius or knn where sparse; row i:
// adj[i * cap, i * cap + deg[i]), flat: no allocation per point; plus the reverse edges of sparse
// points as a second CSR graph, rows by the dense point).
struct NormalFit {
  std::span<const Vec3> points;
  const NormalSettings& s;
  const spatial::PointGrid& grid;  // cell = radius
  OrientedNormals& out;
  std::vector<Vec3> guide;      // plain PCA normals, for the orientation
  std::vector<uint8_t> reason;  // 1 too few neighbours, 2 not flat
  size_t cap;
  std::vector<uint32_t> adj, deg;
  std::vector<uint32_t> extra_start, extra;
};

// The grid coordinates x[3] of cell c (cells numbered x fastest).
void CellCoords(int64_t c, const int* dims, int* x) {
  x[0] = static_cast<int>(c % dims[0]);
  x[1] = static_cast<int>(c / dims[0] % dims[1]);
  x[2] = static_cast<int>(c / (int64_t{dims[0]} * dims[1]));
}

// Each grid cell's moments about its centre.
std::vector<Moments> CellMoments(const spatial::PointGrid& grid, std::span<const Vec3> points,
                                 double r) {
  const int* dims = grid.dims();
  const int64_t cells = int64_t{dims[0]} * dims[1] * dims[2];
  std::vector<Moments> cell_moments(static_cast<size_t>(cells));
  const Vec3 origin = grid.origin();
  tbb::parallel_for(tbb::blocked_range<int64_t>(0, cells, 256), [&](const auto& range) {
    for (int64_t c = range.begin(); c < range.end(); ++c) {
      int x[3];
      CellCoords(c, dims, x);
      const Vec3 centre = origin + r * (Vec3(x[0], x[1], x[2]) + Vec3::Constant(0.5));
      for (const uint32_t i : grid.CellPoints(x[0], x[1], x[2])) {
        cell_moments[c].Add(points[i] - centre, 1);
      }
    }
  });
  return cell_moments;
}

// The guide of cell x: plain PCA over its 3 x 3 x 3 block (the moments shifted to its centre; a
// cube of 3 radii, about the 2-radius ball's volume); false when the block holds fewer than half
// of guide_knn points.
bool CellGuide(const std::vector<Moments>& cell_moments, const int* dims, const int* x, double r,
               uint32_t guide_knn, Vec3* cell_guide) {
  Moments block;
  for (int dz = -1; dz <= 1; ++dz) {
    for (int dy = -1; dy <= 1; ++dy) {
      for (int dx = -1; dx <= 1; ++dx) {
        const int y[3] = {x[0] + dx, x[1] + dy, x[2] + dz};
        if (y[0] < 0 || y[1] < 0 || y[2] < 0 || y[0] >= dims[0] || y[1] >= dims[1] ||
            y[2] >= dims[2]) {
          continue;
        }
        block.AddShifted(cell_moments[(int64_t{y[2]} * dims[1] + y[1]) * dims[0] + y[0]],
                         r * Vec3(dx, dy, dz));
      }
    }
  }
  Vec3 unused_c = Vec3::Zero(), unused_ev = Vec3::Zero();
  *cell_guide = Vec3::Zero();
  const bool block_guide = block.w >= guide_knn / 2;
  if (block_guide) block.Plane(&unused_c, cell_guide, &unused_ev);
  return block_guide;
}

// Point i's robust normal from its neighbours among `cand` (its cell's block; the knn nearest
// where the radius holds too few), its row of the orientation graph and its guide.
void FitPoint(NormalFit& f, uint32_t i, std::span<const uint32_t> cand_ids,
              std::span<const Vec3> cand, bool block_guide, const Vec3& cell_guide,
              double knn_reach) {
  thread_local std::vector<uint32_t> near_ids;
  thread_local std::vector<double> near_d2;
  thread_local std::vector<std::pair<double, uint32_t>> order;
  thread_local std::vector<Vec3> near_d, wide_d;
  thread_local std::vector<int32_t> knn_ids;
  thread_local std::vector<double> knn_d2;
  const uint32_t min_count = std::min<uint32_t>(f.s.min_neighbours, 6);
  const double r2 = f.s.radius_mm * f.s.radius_mm;
  const Vec3& p = f.points[i];
  std::vector<uint32_t>& near = near_ids;
  near.clear();
  near_d.clear();
  near_d2.clear();
  for (size_t k = 0; k < cand.size(); ++k) {
    const Vec3 d = cand[k] - p;
    const double d2 = d.squaredNorm();
    if (d2 > r2) continue;
    near.push_back(cand_ids[k]);
    near_d.push_back(d);
    near_d2.push_back(d2);
  }
  // Where the radius holds too few points (a wall seen at a grazing angle), the knn
  // nearest.
  if (near.size() < f.s.min_neighbours && f.s.knn > near.size()) {
    knn_ids.resize(f.s.knn);
    knn_d2.resize(f.s.knn);
    const size_t k = f.grid.Nearest(p, f.s.knn, knn_reach, knn_ids.data(), knn_d2.data());
    near.clear();
    near_d.clear();
    near_d2.clear();
    for (size_t q = 0; q < k; ++q) {
      near.push_back(static_cast<uint32_t>(knn_ids[q]));
      near_d.push_back(f.points[knn_ids[q]] - p);
      near_d2.push_back(knn_d2[q]);
    }
    if (k > 0) f.out.support_mm[i] = static_cast<float>(std::sqrt(knn_d2[k - 1]));
  }
  // The orientation graph keeps the graph_neighbours nearest (memory: 4 B each per point).
  order.clear();
  for (size_t q = 0; q < near.size(); ++q) order.emplace_back(near_d2[q], near[q]);
  if (order.size() > f.s.graph_neighbours) {
    std::nth_element(order.begin(), order.begin() + f.s.graph_neighbours, order.end());
    order.resize(f.s.graph_neighbours);
  }
  for (const auto& [d2, j] : order) f.adj[i * f.cap + f.deg[i]++] = j;
  Vec3 normal = Vec3::Zero(), ev = Vec3::Zero();
  if (!RobustPlane(near_d, f.s.robust_passes, f.s.robust_scale_mm, min_count, &normal, &ev)) {
    f.reason[i] = 1;
    return;
  }
  if (!(ev[1] > 0) || ev[0] > f.s.max_flatness * ev[1]) {
    f.reason[i] = 2;
    return;
  }
  f.out.normals[i] = normal;
  f.out.valid[i] = 1;
  // The orientation guide: the block's plain PCA (or that of the guide_knn nearest points
  // where the block holds fewer than half as many), wide enough to turn gradually over a
  // crease and to bridge a gap in the scan along it (a pocket's wall meets its floor where
  // neither station saw the corner).
  if (block_guide) {
    f.guide[i] = cell_guide;
    return;
  }
  knn_ids.resize(f.s.guide_knn);
  knn_d2.resize(f.s.guide_knn);
  const size_t k = f.grid.Nearest(p, f.s.guide_knn, knn_reach, knn_ids.data(), knn_d2.data());
  wide_d.clear();
  for (size_t q = 0; q < k; ++q) wide_d.push_back(f.points[knn_ids[q]] - p);
  f.guide[i] = PlainNormal(wide_d);
}

// Every point's normal and guide, cell by cell in parallel.
void FitAll(NormalFit& f) {
  // The k nearest (sparse points, guides) within kKnnReach radii: the grid's shells of cells.
  constexpr double kKnnReach = 8;
  const double knn_reach = kKnnReach * f.s.radius_mm;
  const double r = f.s.radius_mm;
  const int* dims = f.grid.dims();
  const int64_t cells = int64_t{dims[0]} * dims[1] * dims[2];
  const std::vector<Moments> cell_moments = CellMoments(f.grid, f.points, r);
  tbb::parallel_for(tbb::blocked_range<int64_t>(0, cells, 64), [&](const auto& range) {
    thread_local std::vector<uint32_t> cand_ids;
    thread_local std::vector<Vec3> cand;
    for (int64_t c = range.begin(); c < range.end(); ++c) {
      int x[3];
      CellCoords(c, dims, x);
      const std::span<const uint32_t> members = f.grid.CellPoints(x[0], x[1], x[2]);
      if (members.empty()) continue;
      cand_ids.clear();
      cand.clear();
      f.grid.ForEachInBlock(x[0], x[1], x[2], 1, [&](uint32_t j) {
        cand_ids.push_back(j);
        cand.push_back(f.points[j]);
      });
      Vec3 cell_guide;
      const bool block_guide = CellGuide(cell_moments, dims, x, r, f.s.guide_knn, &cell_guide);
      for (const uint32_t i : members) {
        FitPoint(f, i, cand_ids, cand, block_guide, cell_guide, knn_reach);
      }
    }
  });
}

// A sparse point lists dense neighbours that do not list it (knn against a radius): the graph
// gets both directions of its edges (f.extra_start, f.extra).
void AddReverseEdges(NormalFit& f) {
  const size_t n = f.points.size();
  f.extra_start.assign(n + 1, 0);
  {
    std::vector<std::pair<uint32_t, uint32_t>> rev;  // (dense j, sparse i)
    for (size_t i = 0; i < n; ++i) {
      if (!(f.out.support_mm[i] > f.s.radius_mm)) continue;
      for (size_t q = 0; q < f.deg[i]; ++q) {
        const uint32_t j = f.adj[i * f.cap + q];
        if (f.out.support_mm[j] <= f.s.radius_mm) rev.emplace_back(j, static_cast<uint32_t>(i));
      }
    }
    for (const auto& e : rev) ++f.extra_start[e.first + 1];
    for (size_t i = 0; i < n; ++i) f.extra_start[i + 1] += f.extra_start[i];
    f.extra.resize(rev.size());
    std::vector<uint32_t> fill(f.extra_start.begin(), f.extra_start.end() - 1);
    for (const auto& e : rev) f.extra[fill[e.first]++] = e.second;
  }
}

// The orientation's seeds from the CAD: points whose guide and own normal are parallel to their
// closest CAD face (turned to its side), and the far side of a thin wall (below); `settled` the
// on-surface ones, `deep_seeds` the rest. Counts the invalid points' reasons and the seeds.
void ChooseSeeds(NormalFit& f, std::span<const Vec3> cad_normals,
                 std::span<const float> cad_distance, std::vector<uint32_t>* settled,
                 std::vector<uint32_t>* deep_seeds) {
  const size_t n = f.points.size();
  // A point below the on-surface band (deeper than shallow_mm) and at most kThinWall
  // neighbourhoods below its closest CAD face, parallel to it by its own normal, where that face
  // is intact all around the point's projection (scan points on it, centred on the projection):
  // the material between them is there, so the point is the far side of a thin wall (a pocket's
  // wall beside a bore, a pit's floor in a thin plate) and faces away from the face. A worn face
  // projects near its rim there, where the intact points lie on one side of the projection, so
  // it does not qualify. These seed with the on-surface ones: where the two sheets meet at a
  // knife edge, the propagation from the face carried its side over. (Deeper than kThinWall
  // neighbourhoods, the face's closest point can lie past the rim of a pocket on a curved face,
  // whose floor then looks like such a wall.)
  constexpr double kThinWall = 3;
  auto far_side_of_thin_wall = [&](size_t i) {
    const double depth = -cad_distance[i];
    if (!(depth > f.s.shallow_mm) || depth > kThinWall * f.s.radius_mm) return false;
    // Parallel by its own normal: the guide's wider block reaches the face's points too.
    if (std::abs(f.out.normals[i].dot(cad_normals[i])) < f.s.seed_cos) return false;
    const Vec3 q = f.points[i] + depth * cad_normals[i];  // the projection onto the face
    // Intact all around q, not on one side of it (q near the rim of a pocket whose floor p is
    // on: the intact points' centroid lies ~0.42 radii off q there, for a half disc).
    Vec3 sum = Vec3::Zero();
    uint32_t count = 0;
    f.grid.ForEachWithin(q, f.s.radius_mm, [&](uint32_t j, double) {
      if (std::abs(cad_distance[j]) <= f.s.shallow_mm) sum += f.points[j], ++count;
    });
    return count >= f.s.min_neighbours && (sum / count - q).norm() < 0.25 * f.s.radius_mm;
  };
  for (size_t i = 0; i < n; ++i) {
    if (!f.out.valid[i]) {
      (f.reason[i] == 1 ? f.out.too_few_neighbours : f.out.not_flat) += 1;
      continue;
    }
    if (far_side_of_thin_wall(i)) {  // its own normal, away from the face
      f.guide[i] =
          f.out.normals[i].dot(cad_normals[i]) > 0 ? Vec3(-f.out.normals[i]) : f.out.normals[i];
      ++f.out.seeds;
      settled->push_back(static_cast<uint32_t>(i));
      continue;
    }
    // The guide and the point's own normal both parallel to the CAD face: next to a knife edge
    // the guide (a wider block) lies between the two sheets, and a point of the far sheet whose
    // guide is parallel to the face took the face's side (libcgal's anchor: the removed tip's
    // points faced into the part, and their fits made 0.4 mm^3 of removed material intact).
    const double c = f.guide[i].dot(cad_normals[i]);
    if (std::abs(c) < f.s.seed_cos ||
        std::abs(f.out.normals[i].dot(cad_normals[i])) < f.s.seed_cos) {
      continue;
    }
    if (c < 0) f.guide[i] = -f.guide[i];
    ++f.out.seeds;
    if (std::abs(cad_distance[i]) <= f.s.shallow_mm) {
      settled->push_back(static_cast<uint32_t>(i));
    } else {
      deep_seeds->push_back(static_cast<uint32_t>(i));
    }
  }
}

// Orientation: seeds from the CAD, then Prim's maximum spanning tree over |n_i . n_j|, in
// two rounds. First only the points on the CAD surface (within shallow_mm of it: the undamaged
// surface, whose closest CAD face is the face they lie on) seed, and the orientation spreads
// from them over everything they connect to. Then, for what that did not reach, deeper points
// seed too, the shallow ones first (confidence |n . n_cad| exp(-depth / seed_depth_mm)): deep
// down the closest CAD face may be the far side of a thin wall (a pocket's wall 0.5 mm from a
// bore faces away from it), so a deep seed must never override the propagation.
void Propagate(NormalFit& f, std::span<const Vec3> cad_normals, std::span<const float> cad_distance,
               const std::vector<uint32_t>& settled, const std::vector<uint32_t>& deep_seeds,
               std::vector<uint8_t>* oriented_out, std::vector<uint8_t>* seeded_out) {
  const size_t n = f.points.size();
  VertexHeap heap(n);
  // An edge carries the orientation only if it runs along both points' surfaces (within 30
  // degrees of both guide planes, or closer to them than the robust scale): across a wall
  // thinner than a neighbourhood (or a k-nearest list reaching the far side of a thin wall) the
  // two sheets' guides are parallel, and the propagation would give them the same side.
  const double plane_tol = 2 * f.s.robust_scale_mm;
  auto tangential = [&](uint32_t a, uint32_t b) {
    const Vec3 d = f.points[b] - f.points[a];
    const double len = d.norm();
    const double off = std::max(std::abs(f.guide[a].dot(d)), std::abs(f.guide[b].dot(d)));
    return off <= plane_tol || off <= 0.5 * len;
  };
  std::vector<uint8_t>& oriented = *oriented_out;
  std::vector<uint8_t>& seeded = *seeded_out;
  oriented.assign(n, 0);
  seeded.assign(n, 0);
  auto relax = [&](uint32_t v) {
    auto edge = [&](uint32_t j) {
      if (j != v && f.out.valid[j] && !heap.Done(j) && tangential(v, j)) {
        heap.Offer(j, std::abs(f.guide[v].dot(f.guide[j])), v);
      }
    };
    for (size_t q = 0; q < f.deg[v]; ++q) edge(f.adj[v * f.cap + q]);
    for (uint32_t q = f.extra_start[v]; q < f.extra_start[v + 1]; ++q) edge(f.extra[q]);
  };
  auto grow = [&] {
    while (!heap.empty()) {
      uint32_t from = 0;
      const uint32_t v = heap.Pop(&from);
      // from == v: a seed, already turned to the CAD's side.
      if (from != v && f.guide[from].dot(f.guide[v]) < 0) f.guide[v] = -f.guide[v];
      seeded[v] |= from == v;
      oriented[v] = 1;
      relax(v);
    }
  };
  // The on-surface seeds are fixed (one root of the tree, never re-oriented by a neighbour):
  // only the points they do not cover pass through the heap.
  for (const uint32_t i : settled) heap.Settle(i), oriented[i] = seeded[i] = 1;
  for (const uint32_t i : settled) relax(i);
  grow();
  for (const uint32_t i : deep_seeds) {
    if (heap.Done(i)) continue;
    const double c = std::abs(f.guide[i].dot(cad_normals[i]));
    heap.Offer(i, c * std::exp(-std::abs(cad_distance[i]) / f.s.seed_depth_mm), i);
  }
  grow();
}

}  // namespace

StatusOr<OrientedNormals> EstimateOrientedNormals(std::span<const Vec3> points,
                                                  std::span<const Vec3> cad_normals,
                                                  std::span<const float> cad_distance,
                                                  const NormalSettings& s) {
  if (points.size() != cad_normals.size() || points.size() != cad_distance.size()) {
    return InvalidArgumentError("normals: points and CAD normals differ in number");
  }
  if (!(s.radius_mm > 0)) return InvalidArgumentError("normals: radius must be positive");
  // A grid of cell = radius: a point's radius neighbours lie in the 27 cells around its own.
  DELTAVOL_ASSIGN_OR_RETURN(auto grid, spatial::PointGrid::Build(points, s.radius_mm));
  const size_t n = points.size();
  OrientedNormals out;
  out.normals.assign(n, Vec3::Zero());
  out.valid.assign(n, 0);
  out.support_mm.assign(n, static_cast<float>(s.radius_mm));
  const size_t cap = std::max<uint32_t>(s.graph_neighbours, 1);
  NormalFit f{points,
              s,
              grid,
              out,
              std::vector<Vec3>(n, Vec3::Zero()),
              std::vector<uint8_t>(n, 0),
              cap,
              std::vector<uint32_t>(n * cap),
              std::vector<uint32_t>(n, 0),
              {},
              {}};
  FitAll(f);
  AddReverseEdges(f);
  std::vector<uint32_t> settled, deep_seeds;
  ChooseSeeds(f, cad_normals, cad_distance, &settled, &deep_seeds);
  std::vector<uint8_t> oriented, seeded;
  Propagate(f, cad_normals, cad_distance, settled, deep_seeds, &oriented, &seeded);
  for (size_t i = 0; i < n; ++i) {
    // The robust normal takes the side of the plain PCA normal, which turns gradually over a
    // crease (so the propagation above can follow it) where the robust one jumps by 90 degrees.
    if (oriented[i] && f.out.normals[i].dot(f.guide[i]) < 0) f.out.normals[i] = -f.out.normals[i];
    if (f.out.valid[i] && !oriented[i]) {
      f.out.valid[i] = 0;
      f.out.normals[i] = Vec3::Zero();
      ++f.out.unreached;
    }
  }
  // Seeds keep the CAD's side (a thin wall's far side beside a knife edge among them, whose
  // neighbours next to the edge face the other way as often as not); the rest took theirs from
  // the propagation.
  std::vector<uint8_t> may_flip(n);
  for (size_t i = 0; i < n; ++i) may_flip[i] = !seeded[i];
  Vote(f.grid, f.points, may_flip, f.s.radius_mm, f.s.seed_cos, 2 * f.s.robust_scale_mm, &f.out);
  return out;
}

StatusOr<uint64_t> VoteOrientation(std::span<const Vec3> points, std::span<const uint8_t> may_flip,
                                   double radius_mm, double same_cos, double plane_tol_mm,
                                   OrientedNormals* normals) {
  if (normals->normals.size() != points.size() || normals->valid.size() != points.size() ||
      may_flip.size() != points.size()) {
    return InvalidArgumentError("orientation vote: points, normals and mask differ in size");
  }
  if (!(radius_mm > 0)) return InvalidArgumentError("orientation vote: radius must be positive");
  DELTAVOL_ASSIGN_OR_RETURN(auto grid, spatial::PointGrid::BuildForRadius(points, radius_mm));
  return Vote(grid, points, may_flip, radius_mm, same_cos, plane_tol_mm, normals);
}

}  // namespace deltavol::preprocess
