#include "volume/scan_shell.h"

#include <tbb/parallel_for.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <functional>

#include "common/union_find.h"
#include "mesh/analysis.h"
#include "mesh/topology.h"
#include "preprocess/point_normals.h"
#include "spatial/closest_point_index.h"
#include "spatial/crop.h"
#include "spatial/morton.h"
#include "spatial/point_grid.h"
#include "volume/apss.h"
#include "volume/enclosed.h"
#include "volume/grid_box.h"
#include "volume/hole_fill.h"
#include "volume/max_zero_set.h"
#include "volume/winding.h"

namespace deltavol::volume {
namespace {

// Node states of the scan field.
enum : uint8_t { kFar = 0, kBand = 1, kUnknown = 2 };

struct Grid : NodeGrid {
  bool OnFace(int x, int y, int z) const {
    return x == 0 || y == 0 || z == 0 || x == n[0] - 1 || y == n[1] - 1 || z == n[2] - 1;
  }
};

// f_cad on every node: exact within a few voxels of the CAD surface, elsewhere a bound of the
// right sign. Blocks of nodes whose centre lies farther from the surface than the block's
// half-diagonal plus 2 sqrt(3) h have one sign (the signed distance is 1-Lipschitz); they get
// +-(|d| - half-diagonal), at least 2 sqrt(3) h in magnitude, so no node next to the zero set of
// g is approximated. Others split into octants down to single nodes.
Status EvaluateCad(const spatial::ClosestPointIndex& cad, const Grid& g, std::vector<float>* f,
                   const CancelToken* cancel) {
  struct Block {
    int lo[3];
    int size;
  };
  std::vector<Block> level;
  constexpr int kTop = 8;
  for (int z = 0; z < g.n[2]; z += kTop) {
    for (int y = 0; y < g.n[1]; y += kTop) {
      for (int x = 0; x < g.n[0]; x += kTop) level.push_back({{x, y, z}, kTop});
    }
  }
  const double margin = 2 * std::sqrt(3.0) * g.h;
  std::vector<Vec3> centres;
  std::vector<spatial::ClosestPoint> hits;
  while (!level.empty()) {
    if (cancel && cancel->cancelled()) return CancelledError("job cancelled");
    centres.resize(level.size());
    std::vector<double> half(level.size());
    for (size_t b = 0; b < level.size(); ++b) {
      Vec3 lo, hi;
      for (int a = 0; a < 3; ++a) {
        const int last = std::min(level[b].lo[a] + level[b].size, g.n[a]) - 1;
        lo[a] = level[b].lo[a];
        hi[a] = last;
      }
      centres[b] = g.origin + g.h * 0.5 * (lo + hi);
      half[b] = 0.5 * g.h * (hi - lo).norm();
    }
    cad.QueryBatch(centres, {}, &hits);
    std::vector<Block> next;
    for (size_t b = 0; b < level.size(); ++b) {
      const Block& bl = level[b];
      const double d = hits[b].signed_distance;
      const bool single = bl.size == 1;
      if (single || std::abs(d) > half[b] + margin) {
        const float v = single ? static_cast<float>(d)
                               : static_cast<float>(std::copysign(std::abs(d) - half[b], d));
        for (int z = bl.lo[2]; z < std::min(bl.lo[2] + bl.size, g.n[2]); ++z) {
          for (int y = bl.lo[1]; y < std::min(bl.lo[1] + bl.size, g.n[1]); ++y) {
            for (int x = bl.lo[0]; x < std::min(bl.lo[0] + bl.size, g.n[0]); ++x) {
              (*f)[g.Index(x, y, z)] = v;
            }
          }
        }
        continue;
      }
      const int s = bl.size / 2;
      for (int c = 0; c < 8; ++c) {
        const int lo[3] = {bl.lo[0] + (c & 1 ? s : 0), bl.lo[1] + (c & 2 ? s : 0),
                           bl.lo[2] + (c & 4 ? s : 0)};
        if (lo[0] < g.n[0] && lo[1] < g.n[1] && lo[2] < g.n[2]) {
          next.push_back({{lo[0], lo[1], lo[2]}, s});
        }
      }
    }
    level.swap(next);
  }
  return OkStatus();
}

// Scan band: nodes within r = sqrt(3) h + its local spacing of an oriented point (where f_cad <
// sqrt(3) h; elsewhere g is f_cad and the scan is not needed). Every node of a cell the surface
// crosses lies within sqrt(3) h of it, and the surface within about one spacing of a point, so that
// radius gives every such node a value (a sign filled in next to the surface would move it by a
// fraction of h).
void MarkBand(const Grid& g, std::span<const Vec3> pts, std::span<const float> spacing,
              const std::vector<float>& f_cad, std::vector<uint8_t>* state) {
  const float need = static_cast<float>(std::sqrt(3.0) * g.h);
  // In parallel over the points: balls overlap, and every write stores the same value.
  tbb::parallel_for(tbb::blocked_range<size_t>(0, pts.size(), 512), [&](const auto& range) {
    for (size_t k = range.begin(); k < range.end(); ++k) {
      const Vec3& p = pts[k];
      const double r = std::sqrt(3.0) * g.h + spacing[k], r2 = r * r, rg = r / g.h;
      const Vec3 q = (p - g.origin) / g.h;
      int lo[3], hi[3];
      for (int a = 0; a < 3; ++a) {
        lo[a] = std::max(0, static_cast<int>(std::ceil(q[a] - rg)));
        hi[a] = std::min(g.n[a] - 1, static_cast<int>(std::floor(q[a] + rg)));
      }
      for (int z = lo[2]; z <= hi[2]; ++z) {
        const double dz = g.origin.z() + g.h * z - p.z();
        for (int y = lo[1]; y <= hi[1]; ++y) {
          const double dy = g.origin.y() + g.h * y - p.y(), rest = r2 - dy * dy - dz * dz;
          if (rest < 0) continue;
          // The row's nodes within the ball (one more each side for rounding; tested below).
          const double half = std::sqrt(rest) / g.h;
          const int x0 = std::max(lo[0], static_cast<int>(std::ceil(q.x() - half)) - 1);
          const int x1 = std::min(hi[0], static_cast<int>(std::floor(q.x() + half)) + 1);
          for (int x = x0; x <= x1; ++x) {
            const int64_t i = g.Index(x, y, z);
            if (f_cad[i] < need && (g.Node(x, y, z) - p).squaredNorm() <= r2) {
              std::atomic_ref<uint8_t> at((*state)[i]);
              if (at.load(std::memory_order_relaxed) != kBand)
                at.store(kBand, std::memory_order_relaxed);
            }
          }
        }
      }
    }
  });
}

// Points whose normal turns by more than ~26 degrees from the nearest point's belong to another
// sheet of the surface (the other side of a crease: a pocket's floor and wall, a dent's rim), so
// each side of a crease is fitted alone and the crease stays sharp; a sphere fitted across it
// rounds a dent's rim (docs/accuracy.md).
constexpr double kSameSheetCos = 0.9;

// Signed distance at x to the algebraic sphere fitted to the oriented points around it (APSS,
// Guennebaud & Gross 2007, the fit constrained by the normals: exact on planes and spheres, where
// the tangent-plane mean of IMLS is off by about d^2 / 2R on a dent of radius R), from the points
// whose normal agrees with the nearest one's; false when too few points lie near x.
bool SphereFit(const spatial::PointGrid& grid, std::span<const Vec3> pts, std::span<const Vec3> nrm,
               const Vec3& x, double radius, double* value, double same_sheet = kSameSheetCos) {
  // The points within the kernel radius, or where the scan is sparser than the kernel expects
  // (a wall seen at a grazing angle), the kKnn nearest ones (within 8 radii) within a radius
  // that holds them.
  constexpr uint32_t kMinFit = 12, kKnn = 24;
  thread_local std::vector<std::pair<double, uint32_t>> near;
  if (!grid.WithinOrNearest(x, radius, kMinFit, kKnn, 8 * radius, &near)) {
    if (near.size() < kMinFit) return false;
    radius = std::max(radius, 1.01 * std::sqrt(near.back().first));
  }
  const double inv_r2 = 1.0 / (radius * radius);
  size_t nearest = 0;
  for (size_t k = 1; k < near.size(); ++k) {
    if (near[k] < near[nearest]) nearest = k;
  }
  const Vec3 ref = nrm[near[nearest].second];
  SphereSums sums;
  for (const auto& [d2, i] : near) {
    if (nrm[i].dot(ref) < same_sheet) continue;
    const double t = 1 - d2 * inv_r2;
    sums.Add(pts[i] - x, nrm[i], t * t * t);
  }
  return sums.Value(radius, value);
}

// The scan within snap of the CAD surface is the CAD surface, blended to the scan by 2 snap. A
// snapped scan lies `gap` above the CAD surface, so the delta there is empty with room to spare:
// with the two surfaces equal, {f_cad < 0, f_scan > 0} would be a sheet of zero thickness whose
// rounding noise the exact extraction turns into slivers.
float Snap(float f_scan, float f_cad, double snap, double gap) {
  const double e = static_cast<double>(f_scan) - f_cad;
  const double t = snap > 0 ? std::clamp((std::abs(e) - snap) / snap, 0.0, 1.0) : 1.0;
  const double s = t * t * (3 - 2 * t);
  return static_cast<float>(f_cad + s * e - (1 - s) * gap);
}

// Signs of the unknown nodes (inside the CAD, off the band): per 6-connected component, the sign
// its band neighbours agree on. A component whose neighbours disagree (more than 2 % the other
// way) lies behind a hole in the scan; its nodes are returned, for the winding number of the
// scanned part (volume/winding.h) or the sheets around the hole (volume/hole_fill.h) to decide.
std::vector<int64_t> FillUnknown(const Grid& g, std::vector<uint8_t>* state,
                                 std::vector<float>* f_scan) {
  const int64_t N = g.size();
  std::vector<int32_t> comp(N, -1);
  std::vector<int64_t> stack, members, conflicted;
  const int64_t step[3] = {1, g.n[0], int64_t{g.n[0]} * g.n[1]};
  const float far_value = static_cast<float>(2 * g.h);
  int32_t next_id = 0;
  for (int64_t seed = 0; seed < N; ++seed) {
    if ((*state)[seed] != kUnknown || comp[seed] >= 0) continue;
    const int32_t id = next_id++;
    members.clear();
    stack.assign(1, seed);
    comp[seed] = id;
    uint64_t pos = 0, neg = 0;
    while (!stack.empty()) {
      const int64_t i = stack.back();
      stack.pop_back();
      members.push_back(i);
      const int c[3] = {static_cast<int>(i % g.n[0]), static_cast<int>((i / g.n[0]) % g.n[1]),
                        static_cast<int>(i / step[2])};
      for (int a = 0; a < 3; ++a) {
        for (int dir = -1; dir <= 1; dir += 2) {
          const int ca = c[a] + dir;
          if (ca < 0 || ca >= g.n[a]) continue;
          const int64_t j = i + dir * step[a];
          if ((*state)[j] == kBand) {
            ((*f_scan)[j] > 0 ? pos : neg) += 1;
          } else if ((*state)[j] == kUnknown && comp[j] < 0) {
            comp[j] = id;
            stack.push_back(j);
          }
        }
      }
    }
    const uint64_t minority = std::min(pos, neg), total = pos + neg;
    if (total > 0 && minority * 50 <= total) {
      const float v = pos >= neg ? far_value : -far_value;
      for (int64_t i : members) (*f_scan)[i] = v;
      continue;
    }
    // Behind a hole (or touching no band at all).
    conflicted.insert(conflicted.end(), members.begin(), members.end());
  }
  return conflicted;
}

// Winding numbers of the scanned part between these are next to a hole (1/2 on the smallest
// surface spanning it): there the sheets around the hole decide.
constexpr double kUnclearLow = 0.25, kUnclearHigh = 0.75;

// The side of each node behind a hole (`behind`: node indices, each once): 1 inside the scanned
// part. Its winding number w decides where it is clear (outside [kUnclearLow, kUnclearHigh]),
// the sheets around the hole elsewhere. Off the scanned sheets w is harmonic (continuous across
// the CAD surface, whose jump the clipped faces cancel), so a block of kBlock^3 cells whose
// nodes are all behind the hole (no scan point in it: it would have made band nodes) and whose
// eight corners are all clearly on one side, by a margin, takes that side without evaluating
// its other nodes (most of the evaluations behind a hole otherwise: docs/benchmarks.md).
std::vector<uint8_t> BehindHoleSides(const Grid& g, const std::vector<int64_t>& behind,
                                     const std::vector<float>& f_cad, const PartWinding& winding,
                                     const HoleSides& holes) {
  constexpr int kBlock = 4;
  constexpr double kMargin = 0.1;
  const int64_t N = g.size();
  // Node -> position in `behind` + 1 (0: not behind).
  std::vector<uint32_t> slot(N, 0);
  for (size_t k = 0; k < behind.size(); ++k) slot[behind[k]] = static_cast<uint32_t>(k + 1);
  auto side_of = [&](int64_t i, double w) {
    if (w > kUnclearLow && w < kUnclearHigh) {
      double v = 0;
      return holes.Value(g.Node(i), &v) && v < 0;
    }
    return w > 0.5;
  };
  // Blocks whose (kBlock + 1)^3 nodes all lie behind the hole, and their corners.
  const int nb[3] = {(g.n[0] - 1) / kBlock, (g.n[1] - 1) / kBlock, (g.n[2] - 1) / kBlock};
  std::vector<int64_t> blocks;  // by the index of their lowest corner
  for (int bz = 0; bz < nb[2]; ++bz) {
    for (int by = 0; by < nb[1]; ++by) {
      for (int bx = 0; bx < nb[0]; ++bx) {
        bool all = true;
        for (int z = 0; z <= kBlock && all; ++z) {
          for (int y = 0; y <= kBlock && all; ++y) {
            for (int x = 0; x <= kBlock && all; ++x) {
              all = slot[g.Index(kBlock * bx + x, kBlock * by + y, kBlock * bz + z)] > 0;
            }
          }
        }
        if (all) blocks.push_back(g.Index(kBlock * bx, kBlock * by, kBlock * bz));
      }
    }
  }
  std::vector<double> w(behind.size(), std::nan(""));  // evaluated winding numbers
  std::vector<int64_t> corners;
  for (const int64_t b : blocks) {
    for (int c = 0; c < 8; ++c) {
      corners.push_back(b + (c & 1 ? kBlock : 0) + (c & 2 ? kBlock * int64_t{g.n[0]} : 0) +
                        (c & 4 ? kBlock * int64_t{g.n[0]} * g.n[1] : 0));
    }
  }
  std::sort(corners.begin(), corners.end());
  corners.erase(std::unique(corners.begin(), corners.end()), corners.end());
  tbb::parallel_for(size_t{0}, corners.size(), [&](size_t k) {
    const int64_t i = corners[k];
    w[slot[i] - 1] = winding.Value(g.Node(i), f_cad[i] < 0);
  });
  std::vector<int8_t> decided(behind.size(), -1);  // -1: evaluate the node itself
  for (const int64_t b : blocks) {
    double lo = 1e30, hi = -1e30;
    for (int c = 0; c < 8; ++c) {
      const int64_t i = b + (c & 1 ? kBlock : 0) + (c & 2 ? kBlock * int64_t{g.n[0]} : 0) +
                        (c & 4 ? kBlock * int64_t{g.n[0]} * g.n[1] : 0);
      lo = std::min(lo, w[slot[i] - 1]);
      hi = std::max(hi, w[slot[i] - 1]);
    }
    const int8_t side = lo > kUnclearHigh + kMargin ? 1 : hi < kUnclearLow - kMargin ? 0 : -1;
    if (side < 0) continue;
    const int bx = static_cast<int>(b % g.n[0]), by = static_cast<int>((b / g.n[0]) % g.n[1]),
              bz = static_cast<int>(b / (int64_t{g.n[0]} * g.n[1]));
    for (int z = 0; z <= kBlock; ++z) {
      for (int y = 0; y <= kBlock; ++y) {
        for (int x = 0; x <= kBlock; ++x) decided[slot[g.Index(bx + x, by + y, bz + z)] - 1] = side;
      }
    }
  }
  std::vector<uint8_t> inside(behind.size(), 0);
  tbb::parallel_for(tbb::blocked_range<size_t>(0, behind.size(), 256), [&](const auto& r) {
    for (size_t k = r.begin(); k < r.end(); ++k) {
      if (decided[k] >= 0) {
        inside[k] = static_cast<uint8_t>(decided[k]);
        continue;
      }
      const int64_t i = behind[k];
      inside[k] = side_of(i, std::isnan(w[k]) ? winding.Value(g.Node(i), f_cad[i] < 0) : w[k]);
    }
  });
  return inside;
}

// The area each oriented point stands for (for the winding number): pi d^2 / (k + 1/2), d the
// distance to its k-th nearest neighbour (k + 1/2 points lie within d on a uniform sheet).
std::vector<double> PointAreas(const spatial::PointGrid& grid, std::span<const Vec3> pts,
                               double max_radius) {
  constexpr size_t kK = 8;
  std::vector<double> area(pts.size(), 0);
  tbb::parallel_for(tbb::blocked_range<size_t>(0, pts.size(), 1024), [&](const auto& r) {
    int32_t ids[kK + 1];
    double d2[kK + 1];
    for (size_t i = r.begin(); i < r.end(); ++i) {
      const size_t k = grid.Nearest(pts[i], kK + 1, max_radius, ids, d2);  // itself first
      if (k > 1) area[i] = 3.14159265358979323846 * d2[k - 1] / (static_cast<double>(k - 1) + 0.5);
    }
  });
  return area;
}

// The points along a Morton curve: neighbours in space are neighbours in memory for every
// stage after this one (a scan's order interleaves stations: the band marking and the fits
// waited on memory).
std::vector<Vec3> MortonOrdered(std::vector<Vec3> pts) {
  std::vector<uint64_t> keys(pts.size()), scratch(pts.size());
  spatial::MortonSort(pts, keys, scratch);
  std::vector<Vec3> out(pts.size());
  tbb::parallel_for(size_t{0}, pts.size(), [&](size_t k) { out[k] = pts[keys[k] & 0xffffffffu]; });
  return out;
}

// The shell's measures: volume, the opening (faces on the CAD surface), the scanned and unseen
// areas (no scan point within unseen_r of a face's centre), depth, box, centroid, closedness.
void Measure(const spatial::ClosestPointIndex& cad, const spatial::PointGrid& seen, double unseen_r,
             std::span<const uint8_t> on_cad, ScanShell* shell) {
  const TriangleMesh& m = shell->volume.shell;
  DeltaVolume& dv = shell->volume;
  // Per face (in parallel): its area and, for a scanned face, whether it is unseen; summed in face
  // order, so the sums do not depend on the thread count.
  std::vector<double> area(m.faces.size());
  std::vector<uint8_t> unseen(m.faces.size(), 0);
  std::vector<uint8_t> deep(m.vertices.size(), 0);  // vertices of scanned faces
  tbb::parallel_for(tbb::blocked_range<size_t>(0, m.faces.size(), 2048), [&](const auto& r) {
    for (size_t f = r.begin(); f < r.end(); ++f) {
      const Vec3 a = m.vertices[m.faces[f][0]], b = m.vertices[m.faces[f][1]],
                 c = m.vertices[m.faces[f][2]];
      area[f] = 0.5 * (b - a).cross(c - a).norm();
      if (!on_cad[f]) unseen[f] = !seen.AnyWithin((a + b + c) / 3, unseen_r);
    }
  });
  for (size_t f = 0; f < m.faces.size(); ++f) {
    if (on_cad[f]) {
      dv.area_mm2 += area[f];
      continue;
    }
    shell->scan_area_mm2 += area[f];
    if (unseen[f]) shell->unseen_area_mm2 += area[f];
    for (int j = 0; j < 3; ++j) deep[m.faces[f][j]] = 1;
  }
  dv.volume_mm3 = mesh::SignedVolume(m);
  dv.mean_depth_mm = dv.area_mm2 > 0 ? dv.volume_mm3 / dv.area_mm2 : 0;
  dv.bbox = ComputeAabb(m.vertices);
  dv.centroid = VolumeCentroid(m);
  dv.closed = mesh::IsWatertight(m);
  // The depth: of the scanned faces' vertices (those on the CAD lie at depth 0).
  std::vector<Vec3> deep_vertices;
  for (size_t v = 0; v < m.vertices.size(); ++v) {
    if (deep[v]) deep_vertices.push_back(m.vertices[v]);
  }
  for (const auto& p : cad.QueryBatch(deep_vertices)) {
    if (p.found()) dv.max_depth_mm = std::max(dv.max_depth_mm, -p.signed_distance);
  }
}

// What every grid of one region shares: the oriented scan points around it and the fit's scales.
struct Oriented {
  std::span<const Vec3> opts, onrm;
  std::span<const float> ospacing;  // local spacing per oriented point
  const spatial::PointGrid& kgrid;  // over opts, cells of the kernel radius
  const spatial::PointGrid& seen;   // over every gathered point, cells of unseen_r
  double unseen_r, kernel, sigma;
};

// The band's scan field: f_scan from the sphere fit on the band's nodes (`state`, MarkBand),
// snapped to f_cad near the CAD surface; band nodes without a fit, and nodes near the CAD surface
// off the band, become unknown.
void ScanField(const Grid& g, const Oriented& o, const ScanShellSettings& s,
               const std::vector<float>& f_cad, std::vector<float>* f_scan,
               std::vector<uint8_t>* state_out) {
  const int64_t N = g.size();
  std::vector<uint8_t>& state = *state_out;
  const float need = static_cast<float>(std::sqrt(3.0) * g.h);
  // At least a tenth of a voxel: near a crease the fitted surface bends by that much over a cell.
  const double snap = std::max(s.snap_sigmas * o.sigma, 0.1 * g.h);
  tbb::parallel_for(tbb::blocked_range<int64_t>(0, N, 4096), [&](const auto& r) {
    for (int64_t i = r.begin(); i < r.end(); ++i) {
      if (state[i] == kBand) {
        double v = 0;
        if (SphereFit(o.kgrid, o.opts, o.onrm, g.Node(i), o.kernel, &v)) {
          (*f_scan)[i] = Snap(static_cast<float>(v), f_cad[i], snap, 0.5 * snap);
        } else {
          state[i] = kUnknown;
        }
      } else if (f_cad[i] < need) {
        state[i] = kUnknown;
      }
    }
  });
}

// Nodes behind a hole: the side the scanned part's winding number gives them where it is clear
// (below 1/4 or above 3/4), else that of the sheets around the hole extended. Returns the nodes
// decided so.
StatusOr<uint64_t> ResolveHoles(const spatial::ClosestPointIndex& cad, const Grid& g,
                                const Oriented& o, const std::vector<float>& f_cad,
                                std::vector<uint8_t>* state, std::vector<float>* f_scan) {
  const std::vector<int64_t> conflicted = FillUnknown(g, state, f_scan);
  if (conflicted.empty()) return uint64_t{0};
  const Aabb box{g.origin, g.origin + g.h * Vec3(g.n[0] - 1, g.n[1] - 1, g.n[2] - 1)};
  const std::vector<double> areas = PointAreas(o.kgrid, o.opts, 4 * o.kernel);
  DELTAVOL_ASSIGN_OR_RETURN(auto winding,
                            PartWinding::Build(cad.mesh(), box, o.opts, o.onrm, areas));
  DELTAVOL_ASSIGN_OR_RETURN(auto holes, HoleSides::Build(o.opts, o.onrm, o.kernel, kSameSheetCos));
  const std::vector<uint8_t> inside = BehindHoleSides(g, conflicted, f_cad, *winding, *holes);
  const float far_value = static_cast<float>(2 * g.h);
  for (size_t k = 0; k < conflicted.size(); ++k) {
    (*f_scan)[conflicted[k]] = inside[k] ? -far_value : far_value;
  }
  return static_cast<uint64_t>(conflicted.size());
}

// g = max(f_cad, side) < 0 inside the delta, side = -f_scan (f_cad where the scan is not
// needed); the grid's faces are outside (f_cad raised there), and no value lies within 1e-4 of
// a cell of zero.
void CombineFields(const Grid& g, const std::vector<uint8_t>& state,
                   const std::vector<float>& f_scan, std::vector<float>* f_cad_io,
                   std::vector<float>* side_out, std::vector<float>* gv_out) {
  const int64_t N = g.size();
  std::vector<float>& f_cad = *f_cad_io;
  std::vector<float>& side = *side_out;
  std::vector<float>& gv = *gv_out;
  gv.resize(N);
  side.resize(N);
  const float tiny = static_cast<float>(1e-4 * g.h);
  tbb::parallel_for(tbb::blocked_range<int64_t>(0, N, 4096), [&](const auto& r) {
    for (int64_t i = r.begin(); i < r.end(); ++i) {
      side[i] = state[i] == kFar ? f_cad[i] : -f_scan[i];
      const int x = static_cast<int>(i % g.n[0]), y = static_cast<int>((i / g.n[0]) % g.n[1]),
                z = static_cast<int>(i / (int64_t{g.n[0]} * g.n[1]));
      if (g.OnFace(x, y, z)) f_cad[i] = std::max(f_cad[i], static_cast<float>(g.h));
      // No node value within tiny of zero: a surface through a node would give the extraction
      // zero-area faces of no definite orientation (noise-free planes on grid planes).
      if (std::abs(f_cad[i]) < tiny) f_cad[i] = tiny;
      if (std::abs(side[i]) < tiny) side[i] = tiny;
      gv[i] = std::max(f_cad[i], side[i]);
    }
  });
}

// The components of delta nodes (gv < 0) over the tetrahedra's edges, and those holding at least
// min_seed_points seeds (the delta nodes of the cell each seed lies in): their roots, each root's
// seeds, and how many components were dropped.
struct DeltaComponents {
  UnionFind<int64_t> uf;
  std::vector<int64_t> roots;
  std::vector<uint32_t> seeds_of;  // per root node
  uint64_t dropped = 0;
};

DeltaComponents FindComponents(const Grid& g, const std::vector<float>& gv,
                               std::span<const Vec3> seeds, uint64_t min_seed_points) {
  const int64_t N = g.size();
  DeltaComponents out{UnionFind<int64_t>(static_cast<size_t>(N)), {}, {}, 0};
  UnionFind<int64_t>& uf = out.uf;
  for (int z = 0; z < g.n[2]; ++z) {
    for (int y = 0; y < g.n[1]; ++y) {
      for (int x = 0; x < g.n[0]; ++x) {
        const int64_t i = g.Index(x, y, z);
        if (!(gv[i] < 0)) continue;
        for (const auto& o : kKuhnEdges) {
          const int xx = x + o[0], yy = y + o[1], zz = z + o[2];
          if (xx >= g.n[0] || yy >= g.n[1] || zz >= g.n[2]) continue;
          const int64_t j = g.Index(xx, yy, zz);
          if (gv[j] < 0) uf.Union(i, j);
        }
      }
    }
  }
  // Seeds per component: the delta nodes of the cell each seed lies in.
  std::vector<uint32_t>& seeds_of = out.seeds_of;
  seeds_of.assign(N, 0);
  for (const Vec3& p : seeds) {
    const Vec3 q = (p - g.origin) / g.h;
    int c[3];
    bool inside = true;
    for (int a = 0; a < 3; ++a) {
      c[a] = static_cast<int>(std::floor(q[a]));
      inside = inside && c[a] >= 0 && c[a] + 1 < g.n[a];
    }
    if (!inside) continue;
    int64_t best = -1;
    for (int k = 0; k < 8 && best < 0; ++k) {
      const int64_t j = g.Index(c[0] + (k & 1), c[1] + (k >> 1 & 1), c[2] + (k >> 2 & 1));
      if (gv[j] < 0) best = uf.Find(j);
    }
    if (best >= 0) ++seeds_of[best];
  }
  std::vector<int64_t>& roots = out.roots;
  for (int64_t i = 0; i < N; ++i) {
    if (gv[i] < 0 && uf.Find(i) == i && seeds_of[i] >= min_seed_points) roots.push_back(i);
  }
  uint64_t all_roots = 0;
  for (int64_t i = 0; i < N; ++i) all_roots += gv[i] < 0 && uf.IsRoot(i);
  out.dropped = all_roots - roots.size();
  return out;
}

// The kept component of each node (-1: none), each component's node count, and whether it lies
// next to the grid's faces (which count as outside): cut there, the damage leaves the box
// (ScanShell::reaches_grid_edge; the pipeline warns).
struct ComponentLabels {
  std::vector<int32_t> component;
  std::vector<uint64_t> nodes_of;
  std::vector<uint8_t> at_edge;
};

ComponentLabels LabelComponents(const Grid& g, const std::vector<float>& gv, DeltaComponents* dc) {
  const int64_t N = g.size();
  const std::vector<int64_t>& roots = dc->roots;
  std::vector<int32_t> comp_of_root(N, -1);
  for (size_t k = 0; k < roots.size(); ++k) comp_of_root[roots[k]] = static_cast<int32_t>(k);
  ComponentLabels out;
  std::vector<int32_t>& component = out.component;
  component.assign(N, -1);
  out.nodes_of.assign(roots.size(), 0);
  for (int64_t i = 0; i < N; ++i) {
    if (gv[i] < 0) {
      component[i] = comp_of_root[dc->uf.Find(i)];
      if (component[i] >= 0) ++out.nodes_of[component[i]];
    }
  }
  out.at_edge.assign(roots.size(), 0);
  for (int64_t i = 0; i < N; ++i) {
    if (component[i] < 0 || out.at_edge[component[i]]) continue;
    const int c[3] = {static_cast<int>(i % g.n[0]), static_cast<int>((i / g.n[0]) % g.n[1]),
                      static_cast<int>(i / (int64_t{g.n[0]} * g.n[1]))};
    for (int a = 0; a < 3; ++a) {
      if (c[a] <= 1 || c[a] >= g.n[a] - 2) out.at_edge[component[i]] = 1;
    }
  }
  return out;
}

// The shells of one grid: out->shells and the grid's counters (the rest of *out is kept).
Status ShellsOnGrid(const spatial::ClosestPointIndex& cad, const Grid& g, const Oriented& o,
                    const ScanShellInput& in, const ScanShellSettings& s, const CancelToken* cancel,
                    const std::function<void(const char*)>& lap, ScanShellResult* out) {
  auto cancelled = [&] { return cancel && cancel->cancelled(); };
  out->shells.clear();
  out->voxel_mm = g.h;
  out->grid_nodes = static_cast<uint64_t>(g.size());
  // f_cad everywhere (bounded far from the surface), f_scan on the band, signs filled off it.
  const int64_t N = g.size();
  std::vector<float> f_cad(N), f_scan(N, 0);
  DELTAVOL_RETURN_IF_ERROR(EvaluateCad(cad, g, &f_cad, cancel));
  lap("cad_field");
  std::vector<uint8_t> state(N, kFar);
  MarkBand(g, o.opts, o.ospacing, f_cad, &state);
  lap("band");
  ScanField(g, o, s, f_cad, &f_scan, &state);
  if (cancelled()) return CancelledError("job cancelled");
  lap("scan_field");
  DELTAVOL_ASSIGN_OR_RETURN(out->conflicted_nodes, ResolveHoles(cad, g, o, f_cad, &state, &f_scan));
  if (cancelled()) return CancelledError("job cancelled");
  std::vector<float> gv, side;
  CombineFields(g, state, f_scan, &f_cad, &side, &gv);
  f_scan = {};
  out->enclosed_nodes = FillEnclosed(g, f_cad, side, gv);
  DeltaComponents dc = FindComponents(g, gv, in.seeds, s.min_seed_points);
  out->dropped_components = dc.dropped;
  lap("fill_and_components");
  // The shells: the zero set of g, component by component (volume/max_zero_set.h).
  const ComponentLabels labels = LabelComponents(g, gv, &dc);
  gv = {};
  std::vector<ZeroSetShell> zero_sets =
      ExtractMaxZeroSet(g, f_cad, side, labels.component, static_cast<int>(dc.roots.size()));
  lap("extract");
  if (cancelled()) return CancelledError("job cancelled");
  for (size_t c = 0; c < dc.roots.size(); ++c) {
    ScanShell shell;
    shell.seed_points = dc.seeds_of[dc.roots[c]];
    shell.volume.shell = std::move(zero_sets[c].mesh);
    Measure(cad, o.seen, o.unseen_r, zero_sets[c].face_on_a, &shell);
    shell.grid_nodes = labels.nodes_of[c];
    shell.reaches_grid_edge = labels.at_edge[c];
    // Noise: shallower than the threshold; a void inside the material with no opening on the CAD
    // surface (less than a grid cell of it: stray points, a reflection or a cluster of outliers,
    // enclose such bubbles; damage opens onto the surface, and a scanner cannot see a void); or
    // a mean depth over the opening below 3 sigma (a few noisy points just past the threshold).
    if (shell.volume.max_depth_mm < in.min_depth_mm || shell.volume.area_mm2 < g.h * g.h ||
        shell.volume.mean_depth_mm < 3 * o.sigma) {
      ++out->dropped_components;
      continue;
    }
    out->shells.push_back(std::move(shell));
  }
  lap("measure");
  return OkStatus();
}

// The nodes of `full` inside DeltaBounds of the seeds (its lattice, so its node values).
Grid TightGrid(const TriangleMesh& cad, const Grid& full, std::span<const Vec3> seeds,
               double tangential, double normal) {
  const Aabb limit{full.origin, full.Node(full.n[0] - 1, full.n[1] - 1, full.n[2] - 1)};
  const Aabb box = DeltaBounds(cad, seeds, limit, tangential, normal);
  if (box.empty()) return full;
  Grid g = full;
  for (int a = 0; a < 3; ++a) {
    const int lo = std::clamp(static_cast<int>(std::floor((box.min[a] - full.origin[a]) / full.h)),
                              0, full.n[a] - 1);
    const int hi = std::clamp(static_cast<int>(std::ceil((box.max[a] - full.origin[a]) / full.h)),
                              lo, full.n[a] - 1);
    g.origin[a] = full.origin[a] + lo * full.h;
    g.n[a] = hi - lo + 1;
  }
  return g;
}

}  // namespace

// The damage's depth: the 95th percentile of its seeds' depth below the CAD surface (mm, >= 0).
double SeedDepth(const spatial::ClosestPointIndex& cad, std::span<const Vec3> seeds) {
  std::vector<double> below;
  for (const auto& hit : cad.QueryBatch(seeds)) {
    if (hit.found()) below.push_back(std::max(0.0, -hit.signed_distance));
  }
  if (below.empty()) return 0;
  const size_t q = below.size() * 95 / 100;
  std::nth_element(below.begin(), below.begin() + q, below.end());
  return below[q];
}

// The full grid of step h: the damage's box grown by twice the kernel and a few voxels, so its
// faces lie on undamaged surface (or in the air) where the delta is empty; its step grown (with
// a note) while it would pass max_grid_nodes, at most 8 times.
StatusOr<Grid> FullGrid(const Aabb& box, double kernel, double h, uint64_t max_grid_nodes,
                        std::vector<std::string>* notes) {
  Grid g;
  for (int attempt = 0;; ++attempt) {
    const double margin = 2 * kernel + 4 * h;
    const Vec3 lo = box.min - Vec3::Constant(margin), hi = box.max + Vec3::Constant(margin);
    uint64_t nodes = 1;
    for (int a = 0; a < 3; ++a) {
      g.n[a] = static_cast<int>(std::ceil((hi[a] - lo[a]) / h)) + 1;
      nodes *= static_cast<uint64_t>(g.n[a]);
    }
    g.origin = lo;
    g.h = h;
    if (nodes <= max_grid_nodes) break;
    if (attempt >= 8) {
      return ResourceExhaustedError("scan construction: the region needs more than " +
                                    std::to_string(max_grid_nodes) + " grid nodes");
    }
    const double grow = std::cbrt(static_cast<double>(nodes) / max_grid_nodes) * 1.02;
    notes->push_back("grid step grown from " + std::to_string(h) + " to " +
                     std::to_string(h * grow) + " mm to stay within max_grid_nodes");
    h *= grow;
  }
  return g;
}

// The scan points around a grid (the kernel and the normals need their neighbours: `reach`
// beyond it), in Morton order, with the distance to the CAD surface and the normal of the CAD
// face nearest each.
struct Gathered {
  std::vector<Vec3> pts, cad_n;
  std::vector<float> cad_d;
};

Gathered GatherPoints(const spatial::ClosestPointIndex& cad, std::span<const Vec3> scan_points,
                      const Grid& g, double reach) {
  Gathered out;
  const Vec3 plo = g.origin - Vec3::Constant(reach);
  const Vec3 phi =
      g.origin + g.h * Vec3(g.n[0] - 1, g.n[1] - 1, g.n[2] - 1) + Vec3::Constant(reach);
  out.pts = MortonOrdered(spatial::PointsInBox(scan_points, plo, phi));
  const std::vector<Vec3>& pts = out.pts;
  out.cad_n.assign(pts.size(), Vec3::Zero());
  out.cad_d.assign(pts.size(), 0);
  const std::vector<spatial::ClosestPoint> hits = cad.QueryBatch(pts);
  const TriangleMesh& m = cad.mesh();
  for (size_t i = 0; i < pts.size(); ++i) {
    if (!hits[i].found()) continue;
    out.cad_d[i] = static_cast<float>(hits[i].signed_distance);
    const Tri& t = m.faces[hits[i].face];
    out.cad_n[i] = (m.vertices[t[1]] - m.vertices[t[0]])
                       .cross(m.vertices[t[2]] - m.vertices[t[0]])
                       .normalized();
  }
  return out;
}

// The gathered points with an oriented normal (preprocess/point_normals.h), and each one's local
// spacing: its knn support (16 neighbours ~ 2.3 spacings away), at least `spacing`.
struct OrientedPoints {
  std::vector<Vec3> opts, onrm;
  std::vector<float> ospacing;
};

StatusOr<OrientedPoints> OrientPoints(const Gathered& gp, const ScanShellInput& in, double sigma,
                                      double spacing, double normal_r) {
  preprocess::NormalSettings ns;
  ns.radius_mm = normal_r;
  ns.robust_scale_mm = std::max(3 * sigma, 0.1 * normal_r);
  // On the CAD surface: shallower than the damage threshold (and than 3 sigma of noise).
  ns.shallow_mm = std::max({in.min_depth_mm, 3 * sigma, 1e-3});
  DELTAVOL_ASSIGN_OR_RETURN(auto normals,
                            preprocess::EstimateOrientedNormals(gp.pts, gp.cad_n, gp.cad_d, ns));
  OrientedPoints out;
  for (size_t i = 0; i < gp.pts.size(); ++i) {
    if (normals.valid[i]) {
      out.opts.push_back(gp.pts[i]);
      out.onrm.push_back(normals.normals[i]);
      out.ospacing.push_back(std::max(static_cast<float>(spacing), normals.support_mm[i] / 2.3f));
    }
  }
  return out;
}

StatusOr<ScanShellResult> BuildScanShells(const spatial::ClosestPointIndex& cad,
                                          std::span<const Vec3> scan_points,
                                          const ScanShellInput& in, const ScanShellSettings& s,
                                          const CancelToken* cancel) {
  auto cancelled = [&] { return cancel && cancel->cancelled(); };
  auto t0 = std::chrono::steady_clock::now();
  ScanShellResult out;
  auto lap = [&](const char* stage) {
    const auto now = std::chrono::steady_clock::now();
    out.timings_s.emplace_back(stage, std::chrono::duration<double>(now - t0).count());
    t0 = now;
  };
  if (in.box.empty()) return InvalidArgumentError("scan construction: empty region box");
  if (!(in.spacing_mm > 0) || !std::isfinite(in.spacing_mm)) {
    return InvalidArgumentError("scan construction: the point spacing must be positive");
  }
  if (in.seeds.empty()) return FailedPreconditionError("scan construction: no damaged point");
  const double sigma = std::max(in.noise_sigma_mm, 0.0);
  const double spacing = in.spacing_mm;
  const double kernel = std::max(s.kernel_factor * spacing, 4 * sigma);
  const double normal_r = std::max(s.normal_factor * spacing, 6 * sigma);
  // The grid step: voxel_factor spacings, but at least depth_steps steps over the damage's depth:
  // a flat triangle across a curved surface of radius R cuts h^2 / 8R from it, which over a
  // region of depth d is ~h^2 / 4Rd of its volume.
  const double depth = SeedDepth(cad, in.seeds);
  double h = s.voxel_factor * spacing;
  if (s.depth_steps > 0 && depth > 0) h = std::min(h, depth / s.depth_steps);
  h = std::max(h, s.min_voxel_mm);
  DELTAVOL_ASSIGN_OR_RETURN(const Grid full,
                            FullGrid(in.box, kernel, h, s.max_grid_nodes, &out.notes));
  h = full.h;
  const Gathered gathered = GatherPoints(cad, scan_points, full, kernel + normal_r);
  const std::vector<Vec3>& pts = gathered.pts;
  out.points_in_box = pts.size();
  lap("gather");
  if (cancelled()) return CancelledError("job cancelled");
  DELTAVOL_ASSIGN_OR_RETURN(const OrientedPoints op,
                            OrientPoints(gathered, in, sigma, spacing, normal_r));
  const std::vector<Vec3>& opts = op.opts;
  lap("normals");
  out.points_used = opts.size();
  out.unoriented_points = pts.size() - opts.size();
  if (opts.size() < s.min_points) {
    return FailedPreconditionError("scan construction: " + std::to_string(opts.size()) +
                                   " oriented scan points around the "
                                   "region (" +
                                   std::to_string(pts.size()) + " in its box), at least " +
                                   std::to_string(s.min_points) +
                                   " needed to reconstruct its surface");
  }
  if (cancelled()) return CancelledError("job cancelled");

  DELTAVOL_ASSIGN_OR_RETURN(auto kgrid, spatial::PointGrid::Build(opts, kernel));
  const double unseen_r = s.unseen_factor * spacing;
  DELTAVOL_ASSIGN_OR_RETURN(auto seen_grid, spatial::PointGrid::Build(pts, unseen_r));
  const Oriented o{opts, op.onrm, op.ospacing, kgrid, seen_grid, unseen_r, kernel, sigma};

  // First on the part of the full grid that can hold the delta (volume/grid_box.h): its nodes
  // are the full grid's, so the shells are the same (up to rounding) unless the delta reaches the
  // smaller box's faces; then again on the full grid.
  const Grid tight =
      TightGrid(cad.mesh(), full, in.seeds, kernel + 4 * h, std::sqrt(3.0) * h + spacing + 4 * h);
  const bool smaller = tight.size() < full.size();
  DELTAVOL_RETURN_IF_ERROR(ShellsOnGrid(cad, smaller ? tight : full, o, in, s, cancel, lap, &out));
  if (smaller && std::any_of(out.shells.begin(), out.shells.end(),
                             [](const ScanShell& sh) { return sh.reaches_grid_edge; })) {
    out.grid_rebuilt = true;
    DELTAVOL_RETURN_IF_ERROR(ShellsOnGrid(cad, full, o, in, s, cancel, lap, &out));
  }
  std::stable_sort(out.shells.begin(), out.shells.end(),
                   [](const ScanShell& a, const ScanShell& b) {
                     return a.volume.volume_mm3 > b.volume.volume_mm3;
                   });
  return out;
}

}  // namespace deltavol::volume
