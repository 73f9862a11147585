#include "pipeline/pipeline.h"

#include <tbb/info.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <exception>
#include <functional>
#include <map>
#include <new>
#include <optional>

#include "common/union_find.h"
#include "mesh/analysis.h"
#include "mesh/normals.h"
#include "mesh/refine.h"
#include "mesh/submesh.h"
#include "mesh/topology.h"
#include "offset/least_squares_offset.h"
#include "preprocess/outlier_removal.h"
#include "segmentation/wall_share.h"
#include "spatial/closest_point_index.h"
#include "spatial/crop.h"
#include "spatial/point_grid.h"

namespace deltavol::pipeline {
namespace {

using Clock = std::chrono::steady_clock;

class StageTimer {
 public:
  explicit StageTimer(PipelineResult* r) : r_(r), t0_(Clock::now()) {}
  void Done(const char* stage) {
    const auto now = Clock::now();
    r_->timings_s.emplace_back(stage, std::chrono::duration<double>(now - t0_).count());
    t0_ = now;
  }

 private:
  PipelineResult* r_;
  Clock::time_point t0_;
};

// Adds `seconds` to the sub-stage `name` (PipelineResult::substage_timings_s).
void AddSubstage(PipelineResult* r, const std::string& name, double seconds) {
  for (auto& [n, t] : r->substage_timings_s) {
    if (n == name) {
      t += seconds;
      return;
    }
  }
  r->substage_timings_s.emplace_back(name, seconds);
}

// The seconds from construction to destruction, added to a sub-stage.
class SubstageTimer {
 public:
  SubstageTimer(PipelineResult* r, const char* name) : r_(r), name_(name), t0_(Clock::now()) {}
  ~SubstageTimer() {
    AddSubstage(r_, name_, std::chrono::duration<double>(Clock::now() - t0_).count());
  }
  SubstageTimer(const SubstageTimer&) = delete;
  SubstageTimer& operator=(const SubstageTimer&) = delete;

 private:
  PipelineResult* r_;
  const char* name_;
  Clock::time_point t0_;
};

// Damage settings that reuse the thresholds a first segmentation derived (fixed high and low).
segmentation::DamageSettings SameThresholds(const segmentation::DamageSettings& base,
                                            const segmentation::SegmentationResult& first) {
  segmentation::DamageSettings ds = base;
  ds.threshold_mm = first.high_threshold_mm;
  ds.low_fraction = first.low_threshold_mm / first.high_threshold_mm;
  return ds;
}

double MedianFaceArea(const TriangleMesh& m) {
  std::vector<double> a(m.faces.size());
  for (size_t f = 0; f < a.size(); ++f) {
    const Tri& t = m.faces[f];
    a[f] = 0.5 *
           (m.vertices[t[1]] - m.vertices[t[0]]).cross(m.vertices[t[2]] - m.vertices[t[0]]).norm();
  }
  if (a.empty()) return 0;
  std::nth_element(a.begin(), a.begin() + a.size() / 2, a.end());
  return a[a.size() / 2];
}

// Refines `coarse` to edges of at most e, starting at e = h, so that the refined faces hold a
// few points each: midpoint splits of long thin CAD triangles (the strips of a tessellated
// cylinder) leave many faces far smaller than h^2, so while the median face is below h^2 / 8
// (the smallest a split of an equilateral face of side h leaves), e grows by 1.5 (at most 8
// times, and not past half the longest coarse edge). `crop(e)`: the boxes the refinement to
// edges of e is kept to (mesh::RefineLongEdges' keep; empty: all of `coarse`).
StatusOr<TriangleMesh> RefineToHoldPoints(const TriangleMesh& coarse, double h,
                                          uint64_t max_triangles,
                                          const std::function<std::vector<Aabb>(double)>& crop) {
  const double target = h * h / 8;
  const double longest = mesh::MaxEdgeLength(coarse);
  double e = h;
  for (int attempt = 0;; ++attempt) {
    DELTAVOL_ASSIGN_OR_RETURN(TriangleMesh fine,
                              mesh::RefineLongEdges(coarse, e, max_triangles, crop(e)));
    if (MedianFaceArea(fine) >= target || attempt >= 8 || 1.5 * e >= longest / 2) return fine;
    e *= 1.5;
  }
}

// A point keeps its projection in a cropped refinement (see the refinement in RunStages) when
// its distance to the crop is its distance to the whole coarse segment within this (mm): the
// refinement moves the surface by up to ~1e-4 mm (grids of quads planar to 1e-9 in the cosine of
// their normals), and a point that projects outside the crop is farther by its distance to the
// crop's edge, which lies 4 edges beyond the damage.
constexpr double kSameProjection = 1e-3;

// Points of the unrefined fit that confirms a long-edge segment's damage (RunStages).
constexpr size_t kConfirmPoints = 100000;

// One region's offset fit and its closed shell.
struct Fitted {
  mesh::Submesh sub;
  offset::OffsetResult off;
  volume::DeltaVolume dv;
  bool checked = false;  // dv.self_intersections counted
};

// The output check of a shell that will be reported (self-intersections through the BVH).
void CheckShell(const PipelineSettings& s, Fitted* f, PipelineResult* r) {
  if (s.volume.check_self_intersections && !f->checked) {
    SubstageTimer t(r, "shell_check");
    f->dv.self_intersections = volume::CountSelfIntersections(f->dv.shell);
  }
  f->checked = true;
}

// A region kept after its offset fit, before its construction is chosen.
struct Candidate {
  Fitted fitted;
  bool has_fit = true;  // false: sent to the scan construction first, for `reason`
  size_t region = 0;    // its segmentation region (for the late fit when has_fit is false)
  std::string reason;
  double steep_points = 0;  // the region's share of damaged points on steep walls
  bool reported = false;    // a late-fitted candidate, reported already (FinishRegions)
  uint64_t damaged = 0;
  size_t points = 0;
  Aabb box;                // its points below the low threshold (mesh frame)
  std::vector<Vec3> deep;  // its points below the high threshold
};

// The offset fit of a candidate sent to the scan construction first (RunStages' late fit): the
// candidates fitted from its segmentation region.
using LateFit = std::function<StatusOr<std::vector<Candidate>>(const Candidate&)>;

// SteepPointShare's cells: cubes of this many median point spacings.
constexpr double kWallCells = 2;

// Share of `deep` farther than `tolerance` from `shell` (1 when the shell is empty).
double Misfit(const TriangleMesh& shell, std::span<const Vec3> deep, double tolerance) {
  if (deep.empty()) return 0;
  auto idx = spatial::ClosestPointIndex::Build(shell);
  if (!idx.ok()) return 1;
  spatial::QuerySettings qs;
  qs.max_distance = tolerance;
  const std::vector<spatial::ClosestPoint> at = (*idx)->QueryBatch(deep, qs);
  uint64_t far = 0;
  for (const auto& p : at) far += !p.found();
  return static_cast<double>(far) / deep.size();
}

// Share of the offset fit's damaged surface (fitted faces whose nodes average deeper than
// `min_depth`, by fitted area) whose normal turns more than `wall_deg` from its CAD face's: the
// walls of a height field over the segment. A node offset along the CAD normal places a wall of
// slope theta only to within the node spacing x tan(theta), so steep walls are built from the
// scan.
double SteepShare(const Fitted& f, double wall_deg, double min_depth) {
  const TriangleMesh& cad = f.sub.mesh;
  const std::vector<Vec3>& fit = f.off.positions;
  if (fit.size() != cad.vertices.size() || f.off.offsets.size() != cad.vertices.size()) return 0;
  const double cos_wall = std::cos(wall_deg * M_PI / 180);
  double steep = 0, all = 0;
  for (const Tri& t : cad.faces) {
    if (f.off.offsets[t[0]] + f.off.offsets[t[1]] + f.off.offsets[t[2]] > -3 * min_depth) continue;
    const Vec3 nc =
        (cad.vertices[t[1]] - cad.vertices[t[0]]).cross(cad.vertices[t[2]] - cad.vertices[t[0]]);
    const Vec3 nf = (fit[t[1]] - fit[t[0]]).cross(fit[t[2]] - fit[t[0]]);
    const double a = nf.norm();
    if (!(a > 0) || !(nc.norm() > 0)) continue;
    all += a;
    if (nc.dot(nf) < cos_wall * nc.norm() * a) steep += a;
  }
  return all > 0 ? steep / all : 0;
}

// Adds a finished region to the result, with the warnings its shell calls for.
void AddRegion(RegionResult rr, bool excess, bool whole_component, PipelineResult* r) {
  auto& list = excess ? r->excess_regions : r->regions;
  rr.id = static_cast<int>(list.size());
  const std::string name = (excess ? "excess region " : "region ") + std::to_string(rr.id);
  if (!rr.volume.closed) r->warnings.push_back(name + ": the shell is not closed (check failed)");
  if (rr.volume.self_intersections > 0) {
    r->warnings.push_back(name + ": the shell intersects itself (" +
                          std::to_string(rr.volume.self_intersections) +
                          " edge crossings; check failed)");
  }
  if (whole_component) {
    r->warnings.push_back(name +
                          " covers a whole closed component of the mesh (its triangles "
                          "are larger than the damage: coarse CAD tessellation?)");
  }
  if (rr.volume.volume_mm3 < 0) {
    r->warnings.push_back(name +
                          " has a negative volume: its fitted surface lies above the CAD "
                          "surface");
  }
  if (rr.construction == "offset" && !rr.offset_converged) {
    r->warnings.push_back(name + ": mesh offset stopped after " +
                          std::to_string(rr.offset_iterations) + " iterations (last mean move " +
                          std::to_string(rr.offset_last_move_mm) + " mm)");
  }
  if (rr.construction == "scan" && rr.unseen_area_mm2 > 0.01 * rr.scan_area_mm2) {
    r->warnings.push_back(
        name + ": " + std::to_string(rr.unseen_area_mm2) + " mm^2 of its damaged surface (" +
        std::to_string(100 * rr.unseen_area_mm2 / std::max(rr.scan_area_mm2, 1e-12)) +
        " %) has no scan point near it (occluded?): the volume there is filled in, not measured");
  }
  (excess ? r->total_excess_volume_mm3 : r->total_volume_mm3) += rr.volume.volume_mm3;
  r->scan_regions += rr.construction == "scan";
  list.push_back(std::move(rr));
}

// The region as its offset fit built it, its shell checked.
RegionResult FromOffset(const PipelineSettings& s, Candidate* c, std::string reason, double misfit,
                        double steep, PipelineResult* r) {
  CheckShell(s, &c->fitted, r);
  RegionResult rr;
  rr.points = c->points;
  rr.damaged_points = c->damaged;
  rr.triangles_segment = c->fitted.sub.mesh.faces.size();
  rr.offset_iterations = c->fitted.off.iterations;
  rr.offset_converged = c->fitted.off.converged;
  rr.offset_last_move_mm = c->fitted.off.last_mean_move_mm;
  rr.volume = c->fitted.dv;
  rr.construction = "offset";
  rr.construction_reason = std::move(reason);
  rr.misfit_fraction = misfit;
  rr.wall_share = steep;
  rr.steep_point_share = c->steep_points;
  return rr;
}

// The segment has no boundary node: it is a whole closed component of the mesh.
bool CoversWholeComponent(const Candidate& c) {
  const auto& b = c.fitted.off.boundary;
  return std::find(b.begin(), b.end(), uint8_t{1}) == b.end();
}

bool Overlap(const Aabb& a, const Aabb& b, double margin) {
  return !a.empty() && !b.empty() && (a.min.array() - margin <= b.max.array()).all() &&
         (b.min.array() - margin <= a.max.array()).all();
}

// The median area spacing (preprocess::MedianAreaSpacing) of the scan points within 1 mm of a
// region's box: where stations overlap, the nearest neighbour lies much closer than the points'
// density says (the scan-wide median nearest-neighbour distance is a fraction of it). 0 for fewer
// than 50 points.
double LocalSpacing(std::span<const Vec3> points, const Aabb& box) {
  const std::vector<Vec3> near =
      spatial::PointsInBox(points, box.min - Vec3::Constant(1.0), box.max + Vec3::Constant(1.0));
  return near.size() < 50 ? 0.0 : preprocess::MedianAreaSpacing(near);
}

// The clusters of a region's points below the low threshold (`low`, at signed depth `depth`
// < 0 below the surface; points at most `link` apart: DamageSettings::cluster_spacings) that
// hold at least `min_deep` points below the high threshold `high` (the segmentation's
// hysteresis on the points, on the region's own points), or, with `dip_rule`, one below
// segmentation::kNoNoiseDip x high, as the segmentation keeps them: each one's box and deepest
// point (mm, > 0). Noise dips below the thresholds a point at a time, far apart, so over a
// segment of long CAD triangles they no longer stretch the box to the whole segment (the scan
// construction's grid, the refinement). None when link <= 0.
struct DamageCluster {
  Aabb box;
  double depth = 0;
};

StatusOr<std::vector<DamageCluster>> DamageClusters(std::span<const Vec3> low,
                                                    std::span<const double> depth, double high,
                                                    double link, uint64_t min_deep, bool dip_rule) {
  if (low.empty() || !(link > 0)) return std::vector<DamageCluster>{};
  DELTAVOL_ASSIGN_OR_RETURN(const std::vector<uint32_t> cluster, spatial::PointClusters(low, link));
  const std::vector<uint8_t> damage =
      segmentation::DamageClusterFlags(cluster, depth, high, min_deep, dip_rule);
  std::vector<DamageCluster> all(damage.size());
  for (size_t i = 0; i < low.size(); ++i) {
    all[cluster[i]].box.Extend(low[i]);
    all[cluster[i]].depth = std::max(all[cluster[i]].depth, -depth[i]);
  }
  std::vector<DamageCluster> out;
  for (size_t c = 0; c < all.size(); ++c) {
    if (damage[c]) out.push_back(all[c]);
  }
  return out;
}

// Each cluster's box grown by depth_factor x its depth + margin on every side.
std::vector<Aabb> GrownBoxes(std::span<const DamageCluster> clusters, double depth_factor,
                             double margin) {
  std::vector<Aabb> boxes;
  for (const DamageCluster& c : clusters) {
    const Vec3 grow = Vec3::Constant(depth_factor * c.depth + margin);
    boxes.push_back({c.box.min - grow, c.box.max + grow});
  }
  return boxes;
}

// The points of `pts` whose projection a cropped refinement (`crop`, kept to the boxes of
// `clusters`) keeps: among those within 2 x depth + 5 e of a cluster's box (a kept face meets
// the box grown by depth + 4 e and is at most e across), the ones whose distance to the crop is
// their distance to the whole coarse segment (kSameProjection), with their projections onto the
// crop. Without clusters (no crop): every point, and no projections.
struct OnCrop {
  std::vector<uint32_t> kept;               // ids into pts, ascending
  std::vector<spatial::ClosestPoint> hits;  // #kept (cropped only)
};

StatusOr<OnCrop> PointsOnCrop(std::span<const Vec3> pts, std::span<const DamageCluster> clusters,
                              const spatial::ClosestPointIndex& crop, const TriangleMesh& whole) {
  OnCrop out;
  if (clusters.empty()) {
    out.kept.resize(pts.size());
    for (size_t i = 0; i < pts.size(); ++i) out.kept[i] = static_cast<uint32_t>(i);
    return out;
  }
  const std::vector<Aabb> reach = GrownBoxes(clusters, 2, 5 * mesh::MaxEdgeLength(crop.mesh()));
  std::vector<uint8_t> in(pts.size(), 0);
  tbb::parallel_for(size_t(0), pts.size(), [&](size_t i) {
    for (const Aabb& b : reach) {
      if ((pts[i].array() >= b.min.array()).all() && (pts[i].array() <= b.max.array()).all()) {
        in[i] = 1;
        return;
      }
    }
  });
  std::vector<Vec3> near;
  for (size_t i = 0; i < pts.size(); ++i) {
    if (in[i]) near.push_back(pts[i]), out.kept.push_back(static_cast<uint32_t>(i));
  }
  DELTAVOL_ASSIGN_OR_RETURN(auto whole_index, spatial::ClosestPointIndex::Build(whole));
  const auto on_crop = crop.QueryBatch(near);
  const auto on_whole = whole_index->QueryBatch(near);
  size_t w = 0;
  for (size_t j = 0; j < near.size(); ++j) {
    if (!(std::abs(on_crop[j].distance() - on_whole[j].distance()) <= kSameProjection)) continue;
    out.kept[w++] = out.kept[j];
    out.hits.push_back(on_crop[j]);
  }
  out.kept.resize(w);
  return out;
}

// The reference must bound a solid: the delta is "inside the CAD", and the signed distance,
// the segments' boundaries and the volumes all assume it. A hole, a non-manifold fin, faces of
// mixed orientation or two overlapping shells gave wrong volumes with no warning (a hole near a
// dent: 2.81 mm^3 for 8.43; two overlapping shells 4.18 for 8.47).
Status CheckClosedReference(const TriangleMesh& mesh, const mesh::MeshTopology& topo) {
  if (mesh::IsWatertight(topo)) {
    const auto [a, b] = mesh::OverlappingShells(mesh, topo);
    if (a < 0) return OkStatus();
    return InvalidArgumentError(
        "the reference mesh has overlapping shells (components " + std::to_string(a) + " and " +
        std::to_string(b) +
        " of its faces: each is closed, but their solids overlap, so the part's "
        "inside is counted twice there); merge them into one surface (a Boolean union)");
  }
  return InvalidArgumentError("the reference mesh is not a closed solid (" +
                              mesh::WatertightDefects(topo) +
                              " after welding): the delta volume needs an inside; close or repair "
                              "the mesh (`deltavol inspect` lists what is wrong)");
}

// A scan far larger than its part is in other units (a mesh in metres with a scan in mm: about
// 1000 x) or of something else; registration would fail on it with no word about units. (A scan
// far smaller than the part is a partial scan as often as a unit error: not refused.)
constexpr double kMaxScanToMeshExtent = 20;
Status CheckUnits(const TriangleMesh& mesh, std::span<const Vec3> scan) {
  // The scan's extent from its 1st to 99th percentiles per axis: stray outliers do not count.
  Vec3 extent;
  std::vector<double> v(scan.size());
  for (int a = 0; a < 3; ++a) {
    for (size_t i = 0; i < scan.size(); ++i) v[i] = scan[i][a];
    const size_t lo = v.size() / 100, hi = v.size() - 1 - v.size() / 100;
    std::nth_element(v.begin(), v.begin() + lo, v.end());
    const double low = v[lo];
    std::nth_element(v.begin(), v.begin() + hi, v.end());
    extent[a] = v[hi] - low;
  }
  const double part = ComputeAabb(mesh.vertices).diagonal(), seen = extent.norm();
  if (!(part > 0) || seen <= kMaxScanToMeshExtent * part) return OkStatus();
  const double ratio = seen / part;
  char text[400];
  std::snprintf(text, sizeof text,
                "the scan is %.0f x larger than the reference mesh (%.4g against %.4g units "
                "across): are both in mm? A mesh in metres with a scan in mm gives about 1000 x, "
                "in inches about 25 x (convert the mesh; or crop a scanned background, or the "
                "scan is of another object)",
                ratio, seen, part);
  return FailedPreconditionError(text);
}

// The box of a region's damage: the clusters above without the dip rule (DamageClusters); all
// low points when no cluster qualifies.
StatusOr<Aabb> DamageBox(std::span<const Vec3> low, std::span<const double> depth, double high,
                         double link, uint64_t min_deep) {
  Aabb box, all;
  for (const Vec3& p : low) all.Extend(p);
  DELTAVOL_ASSIGN_OR_RETURN(const auto clusters,
                            DamageClusters(low, depth, high, link, min_deep, false));
  for (const DamageCluster& c : clusters) box.Extend(c.box.min), box.Extend(c.box.max);
  return box.empty() ? all : box;
}

// Chooses each candidate's construction (PipelineSettings::Construction), builds the regions
// taken from the scan (one grid per group of overlapping ones) and adds every region to `r` in
// the order of the candidates.
Status FinishRegions(const spatial::ClosestPointIndex& index, std::span<const Vec3> registered,
                     const segmentation::SegmentationResult& seg, double spacing,
                     const PipelineSettings& s, std::vector<Candidate> cands, bool excess,
                     const LateFit& late_fit, const CancelToken* cancel, PipelineResult* r) {
  using Mode = PipelineSettings::Construction::Mode;
  const size_t n = cands.size();
  std::vector<uint8_t> scan(n, 0);
  std::vector<uint8_t> offset_failed(n, 0);  // auto chose the scan: the offset fit misfits or fails
  std::vector<std::string> reason(n);
  std::vector<double> misfit(n, 0), steep(n, 0);
  // Late fits of regions sent to the scan first, by segmentation region.
  std::map<size_t, std::vector<Candidate>> late;
  for (size_t i = 0; i < n; ++i) {
    Candidate& c = cands[i];
    if (excess || s.construction.mode == Mode::kOffset) {
      reason[i] = excess ? "excess regions use the offset construction" : "setting";
      continue;
    }
    if (cancel && cancel->cancelled()) return CancelledError("job cancelled");
    if (!c.has_fit) {
      scan[i] = 1, offset_failed[i] = 1, reason[i] = c.reason;
      continue;
    }
    CheckShell(s, &c.fitted, r);
    misfit[i] =
        Misfit(c.fitted.dv.shell, c.deep, s.construction.misfit_sigmas * seg.noise_sigma_mm);
    steep[i] = SteepShare(c.fitted, s.construction.wall_deg, seg.high_threshold_mm);
    if (s.construction.mode == Mode::kScan) {
      scan[i] = 1, reason[i] = "setting";
    } else if (!c.fitted.dv.valid()) {
      scan[i] = 1, offset_failed[i] = 1, reason[i] = "offset shell invalid";
    } else if (misfit[i] > s.construction.max_misfit_fraction) {
      scan[i] = 1, offset_failed[i] = 1, reason[i] = "offset misfit";
    } else if (steep[i] > s.construction.max_wall_share) {
      char why[96];
      std::snprintf(why, sizeof why, "offset walls steeper than %g degrees (%.0f %% of its area)",
                    s.construction.wall_deg, 100 * steep[i]);
      scan[i] = 1, reason[i] = why;
    } else {
      reason[i] = "offset fit represents the region";
    }
  }
  // The scan construction's spacing, per candidate: the median area each scan point around it
  // covers (LocalSpacing), at least the scan-wide spacing.
  std::vector<double> station(n, spacing);
  if (std::find(scan.begin(), scan.end(), uint8_t{1}) != scan.end()) {  // else no grid is built
    for (size_t i = 0; i < n; ++i) {
      station[i] = std::max(spacing, LocalSpacing(registered, cands[i].box));
    }
  }
  // Groups: a region whose grid would overlap a scan region's is built on the same grid.
  const double sigma = seg.noise_sigma_mm;
  auto margin = [&](double h) {  // twice a grid's margin around its damage (scan_shell.cc)
    return 2 * (2 * std::max(s.scan.kernel_factor * h, 4 * sigma) +
                4 * std::max(s.scan.voxel_factor * h, s.scan.min_voxel_mm));
  };
  UnionFind<size_t> groups(n);  // a group's root is its first member
  for (bool changed = true; changed;) {
    changed = false;
    for (size_t i = 0; i < n; ++i) {
      for (size_t j = i + 1; j < n; ++j) {
        if (!(scan[i] || scan[j]) ||
            !Overlap(cands[i].box, cands[j].box, margin(std::max(station[i], station[j])))) {
          continue;
        }
        groups.Union(i, j);
        for (size_t k : {i, j}) {
          if (!scan[k]) scan[k] = 1, reason[k] = "grid shared with a scan region", changed = true;
        }
      }
    }
  }
  for (size_t i = 0; i < n; ++i) {
    if (!scan[i]) {
      AddRegion(FromOffset(s, &cands[i], reason[i], misfit[i], steep[i], r), excess,
                CoversWholeComponent(cands[i]), r);
      continue;
    }
    if (groups.Find(i) != i) continue;  // built with its group's first member
    volume::ScanShellInput in;
    std::vector<Vec3> seeds;
    std::vector<size_t> members;
    double group_spacing = 0;
    for (size_t j = i; j < n; ++j) {
      if (scan[j] && groups.Find(j) == i) {
        members.push_back(j);
        group_spacing = std::max(group_spacing, station[j]);
        in.box.Extend(cands[j].box.min);
        in.box.Extend(cands[j].box.max);
        seeds.insert(seeds.end(), cands[j].deep.begin(), cands[j].deep.end());
      }
    }
    in.seeds = seeds;
    in.spacing_mm = group_spacing;
    in.noise_sigma_mm = sigma;
    in.min_depth_mm = seg.high_threshold_mm;
    auto built = in.box.empty() || seeds.empty()
                     ? StatusOr<volume::ScanShellResult>(
                           FailedPreconditionError("scan construction: no damaged point"))
                     : [&] {
                         SubstageTimer t(r, "scan_shell");
                         return volume::BuildScanShells(index, registered, in, s.scan, cancel);
                       }();
    // A shell next to the grid's faces is cut there: the damage reaches past its box. Growing
    // the box and building again was tried: it fired only on pockets beside a bore whose unseen
    // walls the hole fill had carried to the edge (+0.61 -> +0.15, +2.07 -> +1.87, +6 -> +17 %).
    if (built.ok() &&
        std::any_of(built->shells.begin(), built->shells.end(),
                    [](const volume::ScanShell& sh) { return sh.reaches_grid_edge; })) {
      r->warnings.push_back(
          "scan construction: a shell reaches the edge of its grid (the damage, "
          "or the fill of an unseen wall, goes on past it): its volume may be "
          "cut there");
    }
    if (built.ok()) {
      for (const auto& [part, seconds] : built->timings_s) {
        AddSubstage(r, "scan_shell." + part, seconds);
      }
    }
    if (!built.ok() &&
        (built.status().code() == StatusCode::kCancelled || s.construction.mode == Mode::kScan)) {
      return Status(built.status().code(), "region " + std::to_string(r->regions.size()) +
                                               " (construction scan): " + built.status().message());
    }
    if (!built.ok() || built->shells.empty()) {
      const std::string why =
          built.ok() ? "the scan construction found no delta volume" : built.status().message();
      bool warned = false;
      // `may_be_noise`: the region went to the scan because the offset could not represent it.
      auto fall_back = [&](Candidate* c, const std::string& reason_j, double misfit_j,
                           double steep_j, bool may_be_noise) {
        // The scan shows nothing deeper than the threshold, and the offset fit barely reaches
        // below it (an outlier cluster the offset surface bent to): noise, not damage.
        if (may_be_noise && built.ok() && c->fitted.dv.max_depth_mm < 2 * seg.high_threshold_mm) {
          r->ignored_regions.push_back(
              {c->fitted.sub.mesh.faces.size(), c->damaged, c->fitted.dv.max_depth_mm,
               "the scan shows no delta volume deeper than the threshold (" + reason_j + ")"});
          return;
        }
        if (!warned) {
          r->warnings.push_back("a region the offset fit misfits (" + reason[members[0]] +
                                ") is reported from its offset fit: " + why);
          warned = true;
        }
        AddRegion(
            FromOffset(s, c, reason_j + "; scan construction failed: " + why, misfit_j, steep_j, r),
            excess, CoversWholeComponent(*c), r);
      };
      for (size_t j : members) {
        if (cands[j].has_fit) {
          fall_back(&cands[j], reason[j], misfit[j], steep[j], offset_failed[j]);
          continue;
        }
        // Sent to the scan first: its region fitted now (once for all its clusters), and the
        // fitted candidates in this one's box reported.
        auto cached = late.find(cands[j].region);
        if (cached == late.end()) {
          DELTAVOL_ASSIGN_OR_RETURN(std::vector<Candidate> fitted, late_fit(cands[j]));
          cached = late.emplace(cands[j].region, std::move(fitted)).first;
        }
        for (Candidate& f : cached->second) {
          if (f.reported || !Overlap(f.box, cands[j].box, 0)) continue;
          f.reported = true;
          CheckShell(s, &f.fitted, r);
          const double m =
              Misfit(f.fitted.dv.shell, f.deep, s.construction.misfit_sigmas * seg.noise_sigma_mm);
          const double st = SteepShare(f.fitted, s.construction.wall_deg, seg.high_threshold_mm);
          fall_back(&f, reason[j], m, st, true);
        }
      }
      continue;
    }
    for (const std::string& note : built->notes)
      r->warnings.push_back("scan construction: " + note);
    for (volume::ScanShell& sh : built->shells) {
      RegionResult rr;
      rr.points = built->points_used;
      rr.damaged_points = sh.seed_points;
      rr.construction = "scan";
      rr.construction_reason = reason[members[0]];
      rr.offset_fitted = cands[members[0]].has_fit;
      rr.misfit_fraction = misfit[members[0]];
      rr.wall_share = steep[members[0]];
      rr.steep_point_share = cands[members[0]].steep_points;
      rr.scan_area_mm2 = sh.scan_area_mm2;
      rr.unseen_area_mm2 = sh.unseen_area_mm2;
      rr.voxel_mm = built->voxel_mm;
      rr.grid_nodes = built->grid_nodes;
      rr.grid_rebuilt = built->grid_rebuilt;
      rr.volume = std::move(sh.volume);
      if (s.volume.check_self_intersections) {
        rr.volume.self_intersections = volume::CountSelfIntersections(rr.volume.shell);
      }
      rr.offset_converged = true;
      AddRegion(std::move(rr), excess, false, r);
    }
  }
  return OkStatus();
}

// `prebuilt` (may be null) is the mesh's index built beforehand (the daemon's BVH cache).
StatusOr<PipelineResult> RunStages(const TriangleMesh& mesh,
                                   const spatial::ClosestPointIndex* prebuilt,
                                   const PointCloud& scan, const PipelineSettings& s,
                                   const std::optional<registration::Transform>& initial,
                                   const ProgressFn& progress, const CancelToken* cancel) {
  auto report = [&](const char* stage, double f) {
    if (progress) progress(stage, f);
  };
  auto check = [&]() -> Status {
    return cancel && cancel->cancelled() ? CancelledError("job cancelled") : OkStatus();
  };
  if (mesh.faces.empty()) return InvalidArgumentError("the reference mesh has no triangles");
  if (scan.points.empty()) return InvalidArgumentError("the scan has no points");
  DELTAVOL_RETURN_IF_ERROR(ValidatePoints(scan.points, "scan point"));
  DELTAVOL_RETURN_IF_ERROR(CheckUnits(mesh, scan.points));
  PipelineResult r;
  r.scan_points = scan.points.size();
  StageTimer timer(&r);

  // 1. Preprocessing (Sec. 4.1): radius outlier removal.
  report("preprocess", 0.0);
  DELTAVOL_ASSIGN_OR_RETURN(auto outliers,
                            preprocess::RemoveRadiusOutliers(scan.points, s.outliers));
  std::vector<Vec3> clean;
  clean.reserve(scan.points.size() - outliers.removed);
  for (size_t i = 0; i < scan.points.size(); ++i) {
    if (outliers.keep[i]) clean.push_back(scan.points[i]);
  }
  DELTAVOL_ASSIGN_OR_RETURN(auto stat,
                            preprocess::RemoveStatisticalOutliers(clean, s.statistical_outliers));
  if (stat.removed > 0) {
    size_t w = 0;
    for (size_t i = 0; i < clean.size(); ++i) {
      if (stat.keep[i]) clean[w++] = clean[i];
    }
    clean.resize(w);
  }
  if (s.outputs.deviation_ply || s.outputs.html) {
    r.point_removed.assign(scan.points.size(), 0);
    for (size_t i = 0, c = 0; i < scan.points.size(); ++i) {
      if (!outliers.keep[i]) {
        r.point_removed[i] = 1;
      } else if (stat.removed > 0 && !stat.keep[c++]) {
        r.point_removed[i] = 2;
      }
    }
  }
  r.statistical_outliers_removed = stat.removed;
  r.outliers_removed = outliers.removed;
  r.outlier_radius_mm = outliers.radius_mm;
  r.median_spacing_mm = outliers.median_spacing_mm;
  if (clean.size() < 3)
    return InvalidArgumentError("fewer than 3 scan points survive outlier removal");
  timer.Done("preprocess");
  DELTAVOL_RETURN_IF_ERROR(check());

  report("index", 0.1);
  std::unique_ptr<spatial::ClosestPointIndex> owned;
  const spatial::ClosestPointIndex* index = prebuilt;
  if (index == nullptr) {
    DELTAVOL_ASSIGN_OR_RETURN(owned, spatial::ClosestPointIndex::Build(mesh));
    index = owned.get();
  }
  timer.Done("index");
  DELTAVOL_RETURN_IF_ERROR(CheckClosedReference(index->mesh(), index->topology()));

  // 2. Registration (Sec. 4.1, Eq. 1; robust by default).
  report("registration", 0.15);
  const registration::Transform T0 = initial.value_or(registration::Transform::Identity());
  r.registration.T_mesh_scan = T0;
  if (s.registration.enabled &&
      s.registration.method == PipelineSettings::Registration::Method::kPaperIcp) {
    DELTAVOL_ASSIGN_OR_RETURN(r.registration,
                              registration::RegisterIcp(clean, *index, s.icp, T0, cancel));
  } else if (s.registration.enabled) {
    DELTAVOL_ASSIGN_OR_RETURN(auto robust,
                              registration::RegisterRobust(clean, *index, s.robust_registration,
                                                           initial.has_value(), T0, cancel));
    r.registration = robust.fit;
    r.registration_sigma_mm = robust.sigma_mm;
    r.hypothesis_score = robust.hypothesis_score;
    r.runner_up_score = robust.runner_up_score;
    r.translation_stddev_mm = robust.translation_stddev_mm;
    r.rotation_stddev_deg = robust.rotation_stddev_deg;
    r.free_dofs = robust.free_dofs;
    for (const auto& [part, seconds] : robust.timings_s) {
      AddSubstage(&r, "registration." + part, seconds);
    }
    r.turn_searched = robust.turn_searched;
    r.turn_deg = robust.turn_deg;
    r.rotation_searched = robust.rotation_searched;
    r.rotation_deg = robust.rotation_deg;
    if (robust.free_dofs > 0) {
      r.warnings.push_back("registration: " + std::to_string(robust.free_dofs) +
                           " pose direction(s) are not constrained by the surface (a symmetric "
                           "part): equivalent poses give the same delta volume");
    }
    if (robust.hypothesis >= 0 && robust.runner_up_score > 0.95 * robust.hypothesis_score) {
      r.warnings.push_back("registration: another pose fits almost as well (inlier fraction " +
                           std::to_string(robust.runner_up_score) + " vs " +
                           std::to_string(robust.hypothesis_score) +
                           "): the part may be symmetric");
    }
  }
  const std::vector<Vec3> registered =
      registration::TransformPoints(r.registration.T_mesh_scan, clean);
  if (s.registration.enabled && !r.registration.converged) {
    r.warnings.push_back("registration did not converge in " +
                         std::to_string(r.registration.iterations) + " iterations");
  }
  timer.Done("registration");
  DELTAVOL_RETURN_IF_ERROR(check());

  // 3-4. Damaged points (Sec. 4.2) and mesh segments (Sec. 4.3).
  report("segmentation", 0.4);
  // The point clusters' spacing (DamageSettings::cluster_spacings): outlier removal's median.
  const double cluster_spacing =
      r.median_spacing_mm > 0 ? r.median_spacing_mm : preprocess::MedianSpacing(registered);
  DELTAVOL_ASSIGN_OR_RETURN(
      auto seg, segmentation::Segment(*index, registered, s.damage, cancel,
                                      segmentation::Side::kMissing, nullptr, cluster_spacing));
  r.damaged_points = seg.damaged_points;
  r.excess_points = seg.excess_points;
  r.outside_alpha_boxes = seg.outside_alpha_boxes;
  r.filled_hole_faces = seg.filled_hole_faces;
  r.noise_points = seg.noise_points;
  r.noise_sigma_mm = seg.noise_sigma_mm;
  r.high_threshold_mm = seg.high_threshold_mm;
  r.low_threshold_mm = seg.low_threshold_mm;
  for (const auto& ig : seg.ignored) {
    r.ignored_regions.push_back(
        {ig.faces.size(), ig.damaged_points, 0.0, "too few damaged points"});
  }
  timer.Done("segmentation");

  // 5-6. Offset (Sec. 4.4, Algorithm 1) and delta volume (Secs. 4.4-4.5), region by region.
  // One region's offset, shell and report entry (or its place among the ignored ones).
  // Excess regions are the mirror image: reversed faces and normals turn material above the CAD
  // surface into material "below" it, so the same offset and shell apply (outward oriented).
  bool excess = false;
  auto fit = [&](const mesh::Submesh& in_sub, const std::vector<Vec3>& in_normals,
                 const std::vector<Vec3>& pts) -> StatusOr<Fitted> {
    // Interior edges between two boundary nodes would pinch the shell (fixed boundary): split.
    size_t pinches = 0;
    mesh::Submesh sub = mesh::SplitPinchEdges(in_sub, &pinches);
    std::vector<Vec3> sub_normals = in_normals;
    if (pinches > 0) {
      const std::vector<Vec3> fresh = mesh::VertexNormals(sub.mesh, mesh::BuildTopology(sub.mesh));
      sub_normals.insert(sub_normals.end(), fresh.begin() + in_normals.size(), fresh.end());
    }
    if (excess) {
      for (Tri& f : sub.mesh.faces) std::swap(f[1], f[2]);
      for (Vec3& n : sub_normals) n = -n;
    }
    std::optional<SubstageTimer> timer_fit(std::in_place, &r, "offset.fit");
    offset::OffsetResult off;
    if (s.offset.method == offset::OffsetSettings::Method::kPaper) {
      DELTAVOL_ASSIGN_OR_RETURN(off,
                                offset::OffsetSegment(sub, sub_normals, pts, s.offset, cancel));
    } else {
      // Across a sharp edge, one common direction instead of the fanning vertex normals.
      const std::optional<Vec3> along =
          offset::CommonOffsetDirection(sub.mesh, s.offset.sharp_edge_deg);
      DELTAVOL_ASSIGN_OR_RETURN(
          off,
          offset::LeastSquaresOffset(sub, sub_normals, pts, {s.offset.smoothness}, along, cancel));
    }
    // Nodes within their own noise of the CAD surface go back on it (the undamaged surface
    // around a dent); then patches of the fitted surface shallower than the high threshold are
    // noise, as whole regions are below (the cut would keep their negative half).
    offset::DropInsignificantNodes(sub.mesh, seg.noise_sigma_mm, s.offset.significance_sigmas,
                                   &off);
    offset::DropShallowPatches(sub.mesh, seg.high_threshold_mm, &off);
    timer_fit.reset();
    SubstageTimer timer_shell(&r, "offset.shell");
    volume::VolumeSettings vs = s.volume;
    vs.check_self_intersections = false;  // only for the regions kept, below
    volume::DeltaVolume dv = volume::BuildDeltaVolume(sub, off, vs);
    return Fitted{std::move(sub), std::move(off), std::move(dv), false};
  };
  // Regions kept after their offset fit; the construction is chosen once all are known
  // (FinishRegions), so that regions built from the scan can share a grid.
  std::vector<Candidate> candidates, excess_candidates;
  double spacing = r.median_spacing_mm;  // (0 until needed when outlier removal gave none)
  auto record = [&](Fitted fitted, uint64_t damaged, const std::vector<Vec3>& pts) -> Status {
    if (fitted.dv.max_depth_mm < seg.high_threshold_mm) {
      // The fitted damaged surface never gets below the high threshold: noise, not damage.
      r.ignored_regions.push_back({fitted.sub.mesh.faces.size(), damaged, fitted.dv.max_depth_mm,
                                   "fitted surface shallower than the high threshold"});
      return OkStatus();
    }
    Candidate c;
    c.damaged = damaged;
    c.points = pts.size();
    if (!excess) {
      const std::vector<spatial::ClosestPoint> at = index->QueryBatch(pts);
      std::vector<Vec3> low;
      std::vector<double> depth;
      for (size_t i = 0; i < pts.size(); ++i) {
        if (!(at[i].signed_distance < -seg.low_threshold_mm)) continue;
        low.push_back(pts[i]);
        depth.push_back(at[i].signed_distance);
        if (depth.back() < -seg.high_threshold_mm) c.deep.push_back(pts[i]);
      }
      if (spacing <= 0) spacing = preprocess::MedianSpacing(registered);
      DELTAVOL_ASSIGN_OR_RETURN(
          c.box, DamageBox(low, depth, seg.high_threshold_mm, s.damage.cluster_spacings * spacing,
                           std::max<uint64_t>(1, s.damage.min_region_points)));
    }
    c.fitted = std::move(fitted);
    (excess ? excess_candidates : candidates).push_back(std::move(c));
    return OkStatus();
  };
  auto emit = [&](const mesh::Submesh& sub, const std::vector<Vec3>& normals_in,
                  const std::vector<Vec3>& pts, uint64_t damaged) -> Status {
    DELTAVOL_ASSIGN_OR_RETURN(Fitted f, fit(sub, normals_in, pts));
    return record(std::move(f), damaged, pts);
  };
  const std::vector<Vec3> normals = mesh::VertexNormals(mesh, index->topology());
  std::vector<std::array<Vec3, 3>> corner_normals;  // of `mesh`, computed when first needed
  // One segmentation region's offset candidates: its fit, refined where its CAD triangles are
  // long (each refined region a candidate), or its place among the ignored ones.
  auto fit_region = [&](const segmentation::SegmentationResult& found, size_t k) -> Status {
    const segmentation::Region& reg = found.regions[k];
    const mesh::Submesh sub = mesh::ExtractSubmesh(mesh, reg.faces);
    std::vector<Vec3> pts(reg.points.size());
    for (size_t i = 0; i < pts.size(); ++i) pts[i] = registered[reg.points[i]];
    std::vector<Vec3> sub_normals(sub.parent_vertex.size());
    for (size_t v = 0; v < sub_normals.size(); ++v) sub_normals[v] = normals[sub.parent_vertex[v]];
    // Coarse CAD triangles, two cases (PipelineSettings::Refine):
    //  - the segment leaves Algorithm 1 (almost) no internal node to move, or covers a whole
    //    closed component: refine it to edges of h = edge_factor x the median point spacing and
    //    segment again at that level, so that the offset has nodes to move and the region is no
    //    larger than the damage;
    //  - (long_edges) it has nodes, but edges longer than 2 h, with h from the spacing of its own
    //    damaged points (a dent's points are often sparser than the scan's median, e.g. on a
    //    steep groove wall): when its unrefined fit confirms damage, refine and segment again;
    //    if a refined shell fails the output check, the unrefined fit is kept.
    bool coarse = false;
    double h = 0;
    if (s.refine.enabled) {
      const mesh::MeshTopology st = mesh::BuildTopology(sub.mesh);
      uint64_t internal = 0, boundary = 0;
      for (uint8_t b : st.boundary_vertex) (b ? boundary : internal) += 1;
      coarse = boundary == 0 || internal < s.refine.min_internal_nodes;
      if ((coarse || s.refine.long_edges) && spacing <= 0) {
        spacing = preprocess::MedianSpacing(registered);
      }
      h = s.refine.edge_factor * spacing;
      if (!coarse && s.refine.long_edges) {
        std::vector<Vec3> deep;
        const double sign = excess ? -1.0 : 1.0;
        for (size_t i = 0; i < reg.points.size(); ++i) {
          if (sign * found.hits[reg.points[i]].signed_distance < -found.low_threshold_mm) {
            deep.push_back(pts[i]);
          }
        }
        h = s.refine.edge_factor * std::max(spacing, preprocess::MedianAreaSpacing(deep));
      }
    }
    const bool refine = (coarse || (s.refine.enabled && s.refine.long_edges)) && h > 0 &&
                        mesh::MaxEdgeLength(sub.mesh) > 2 * h;
    if (!refine) {
      DELTAVOL_RETURN_IF_ERROR(emit(sub, sub_normals, pts, reg.damaged_points));
      return OkStatus();
    }
    // The unrefined fit confirms the damage before the refinement (on at most
    // kConfirmPoints of the segment's points, strided: a long CAD strip holds a million, and the
    // fit's cost follows them); it is fitted again on all of them only if it is reported.
    std::optional<Fitted> unrefined;
    bool confirmed_on_all = true;
    if (!coarse) {
      std::vector<Vec3> few;
      const size_t stride = (pts.size() + kConfirmPoints - 1) / kConfirmPoints;
      for (size_t i = 0; stride > 1 && i < pts.size(); i += stride) few.push_back(pts[i]);
      confirmed_on_all = few.empty();
      DELTAVOL_ASSIGN_OR_RETURN(Fitted f, fit(sub, sub_normals, confirmed_on_all ? pts : few));
      if (f.dv.max_depth_mm < seg.high_threshold_mm) {  // noise at this level: stays ignored
        DELTAVOL_RETURN_IF_ERROR(record(std::move(f), reg.damaged_points, pts));
        return OkStatus();
      }
      unrefined = std::move(f);
    }
    std::optional<SubstageTimer> timer_refine(std::in_place, &r, "offset.refine");
    // Only around the damage: the segmentation at the refined level keeps the point
    // clusters of DamageClusters (same distances: the refined faces lie on the coarse ones), so
    // its regions take the faces that receive their points' projections (within the clusters'
    // depth of them), a ring around those and the faces inside: all within depth + 4 e of the
    // clusters' boxes. The refinement is kept to those grown boxes, and the points whose
    // projection it keeps (PointsOnCrop) are segmented again; the others project outside, onto
    // faces no region there takes.
    std::vector<DamageCluster> clusters;
    {
      std::vector<Vec3> low;
      std::vector<double> depth;
      const double sign = excess ? -1.0 : 1.0;
      for (size_t i = 0; i < reg.points.size(); ++i) {
        const double d = sign * found.hits[reg.points[i]].signed_distance;
        if (d < -found.low_threshold_mm) low.push_back(pts[i]), depth.push_back(d);
      }
      DELTAVOL_ASSIGN_OR_RETURN(
          clusters, DamageClusters(low, depth, found.high_threshold_mm,
                                   s.damage.cluster_spacings * cluster_spacing,
                                   std::max<uint64_t>(1, s.damage.min_region_points), true));
    }
    auto crop = [&](double e) { return GrownBoxes(clusters, 1, 4 * e); };
    DELTAVOL_ASSIGN_OR_RETURN(TriangleMesh fine,
                              RefineToHoldPoints(sub.mesh, h, s.refine.max_triangles, crop));
    const bool cropped = !clusters.empty();  // (the points' projections then come with them)
    DELTAVOL_ASSIGN_OR_RETURN(auto fine_index, spatial::ClosestPointIndex::Build(std::move(fine)));
    DELTAVOL_ASSIGN_OR_RETURN(const OnCrop on, PointsOnCrop(pts, clusters, *fine_index, sub.mesh));
    const std::vector<uint32_t>& kept = on.kept;
    std::vector<Vec3> kept_pts(kept.size());
    for (size_t j = 0; j < kept.size(); ++j) kept_pts[j] = pts[kept[j]];
    const segmentation::DamageSettings ds = SameThresholds(s.damage, seg);
    DELTAVOL_ASSIGN_OR_RETURN(
        auto fine_seg,
        segmentation::Segment(*fine_index, kept_pts, ds, cancel,
                              excess ? segmentation::Side::kExcess : segmentation::Side::kMissing,
                              cropped ? &on.hits : nullptr, cluster_spacing));
    // Offset directions on the refined segment: the reference mesh's corner normals (smooth
    // fans) interpolated at each new node. The refined faces' own vertex normals would turn
    // abruptly at every mild CAD edge (the strips of a tessellated cylinder), and thin refined
    // faces along such an edge fold when offset along them.
    if (corner_normals.empty()) {
      corner_normals = mesh::CornerNormals(mesh, index->topology(), s.offset.sharp_edge_deg);
    }
    const TriangleMesh& fm = fine_index->mesh();
    const std::vector<spatial::ClosestPoint> at = index->QueryBatch(fm.vertices);
    std::vector<Vec3> fine_normals = mesh::VertexNormals(fm, fine_index->topology());
    for (size_t v = 0; v < fm.vertices.size(); ++v) {
      if (!at[v].found()) continue;  // (cannot happen: every node lies on the mesh)
      Vec3 n = Vec3::Zero();
      for (int c = 0; c < 3; ++c) n += at[v].bary[c] * corner_normals[at[v].face][c];
      if (n.squaredNorm() > 0) fine_normals[v] = n.normalized();
    }
    timer_refine.reset();
    struct FineRegion {
      Fitted fitted;
      uint64_t damaged;
      std::vector<Vec3> points;
    };
    std::vector<FineRegion> fits;
    bool all_valid = true;
    for (const auto& freg : fine_seg.regions) {
      const mesh::Submesh fsub = mesh::ExtractSubmesh(fine_index->mesh(), freg.faces);
      std::vector<Vec3> fn(fsub.parent_vertex.size()), fpts(freg.points.size());
      for (size_t v = 0; v < fn.size(); ++v) fn[v] = fine_normals[fsub.parent_vertex[v]];
      for (size_t i = 0; i < fpts.size(); ++i) fpts[i] = kept_pts[freg.points[i]];
      DELTAVOL_ASSIGN_OR_RETURN(Fitted f, fit(fsub, fn, fpts));
      if (unrefined && f.dv.max_depth_mm >= seg.high_threshold_mm) {
        CheckShell(s, &f, &r);
        all_valid = all_valid && f.dv.valid();
      }
      fits.push_back({std::move(f), freg.damaged_points, std::move(fpts)});
    }
    if (unrefined && !all_valid) {
      r.warnings.push_back(
          "a segment refined for its long CAD triangles gave a shell that fails "
          "the output check: its unrefined fit is reported instead");
      if (!confirmed_on_all) {
        DELTAVOL_ASSIGN_OR_RETURN(unrefined, fit(sub, sub_normals, pts));
      }
      DELTAVOL_RETURN_IF_ERROR(record(std::move(*unrefined), reg.damaged_points, pts));
      return OkStatus();
    }
    ++r.refined_regions;
    for (const auto& ig : fine_seg.ignored) {
      r.ignored_regions.push_back(
          {ig.faces.size(), ig.damaged_points, 0.0, "too few damaged points"});
    }
    for (FineRegion& fr : fits) {
      DELTAVOL_RETURN_IF_ERROR(record(std::move(fr.fitted), fr.damaged, fr.points));
    }
    return OkStatus();
  };
  // Auto (and scan) mode: a region whose scan shows steep walls (segmentation/wall_share.h) goes
  // to the scan construction without an offset fit; it is fitted only if that fails
  // (FinishRegions' late fit).
  auto scan_first = [&](const segmentation::SegmentationResult& found, size_t k) -> Status {
    const segmentation::Region& reg = found.regions[k];
    std::vector<Vec3> projections, low;
    std::vector<double> depths, signed_depth;
    Candidate c;
    c.region = k;
    c.has_fit = false;
    c.damaged = reg.damaged_points;
    c.points = reg.points.size();
    for (const uint32_t i : reg.points) {
      const spatial::ClosestPoint& h = found.hits[i];
      if (!(h.signed_distance < -found.low_threshold_mm)) continue;
      projections.push_back(h.point);
      depths.push_back(-h.signed_distance);
      low.push_back(registered[i]);
      signed_depth.push_back(h.signed_distance);
      if (h.signed_distance < -found.high_threshold_mm) c.deep.push_back(registered[i]);
    }
    if (spacing <= 0) spacing = preprocess::MedianSpacing(registered);
    c.steep_points = segmentation::SteepPointShare(projections, depths, kWallCells * spacing,
                                                   s.construction.wall_deg, found.noise_sigma_mm);
    // Fitted after all: the region's candidates carry its share too.
    auto fit_instead = [&]() -> Status {
      const size_t before = candidates.size();
      DELTAVOL_RETURN_IF_ERROR(fit_region(found, k));
      for (size_t i = before; i < candidates.size(); ++i) {
        candidates[i].steep_points = c.steep_points;
      }
      return OkStatus();
    };
    if (s.construction.mode == PipelineSettings::Construction::Mode::kScan) {
      c.reason = "setting";
    } else if (c.steep_points > s.construction.max_steep_point_share) {
      char why[128];
      std::snprintf(why, sizeof why,
                    "scan walls steeper than %g degrees (%.0f %% of its damaged points)",
                    s.construction.wall_deg, 100 * c.steep_points);
      c.reason = why;
    } else {
      return fit_instead();
    }
    // One candidate per damage cluster (DamageBox's), as the refined regions of a fit would be:
    // two pockets on one long CAD face get a grid each.
    DELTAVOL_ASSIGN_OR_RETURN(
        const std::vector<DamageCluster> clusters,
        DamageClusters(low, signed_depth, found.high_threshold_mm,
                       s.damage.cluster_spacings * spacing,
                       std::max<uint64_t>(1, s.damage.min_region_points), false));
    if (clusters.empty()) return fit_instead();  // no damage for the scan to seed from
    for (const DamageCluster& cl : clusters) {
      Candidate one = c;
      one.box = cl.box;
      one.deep.clear();
      for (const Vec3& p : c.deep) {
        if ((p.array() >= cl.box.min.array()).all() && (p.array() <= cl.box.max.array()).all()) {
          one.deep.push_back(p);
        }
      }
      candidates.push_back(std::move(one));
    }
    return OkStatus();
  };
  auto process = [&](const segmentation::SegmentationResult& found) -> Status {
    for (size_t k = 0; k < found.regions.size(); ++k) {
      DELTAVOL_RETURN_IF_ERROR(check());
      report("offset", 0.5 + 0.45 * static_cast<double>(k) / found.regions.size());
      const bool offset_only =
          excess || s.construction.mode == PipelineSettings::Construction::Mode::kOffset;
      DELTAVOL_RETURN_IF_ERROR(offset_only ? fit_region(found, k) : scan_first(found, k));
    }
    return OkStatus();
  };
  // The late fit of a region sent to the scan construction first (for FinishRegions).
  auto late_fit = [&](const Candidate& c) -> StatusOr<std::vector<Candidate>> {
    std::vector<Candidate> fitted;
    std::swap(fitted, candidates);
    const bool was_excess = excess;
    excess = false;
    const Status st = fit_region(seg, c.region);
    excess = was_excess;
    std::swap(fitted, candidates);
    DELTAVOL_RETURN_IF_ERROR(st);
    for (Candidate& f : fitted) f.steep_points = c.steep_points;
    return fitted;
  };
  DELTAVOL_RETURN_IF_ERROR(process(seg));
  if (s.excess.enabled) {
    // Excess material (Sec. 4.2 mirrored): points above the surface, with the same thresholds.
    const segmentation::DamageSettings ds = SameThresholds(s.damage, seg);
    DELTAVOL_ASSIGN_OR_RETURN(
        auto ex, segmentation::Segment(*index, registered, ds, cancel, segmentation::Side::kExcess,
                                       &seg.hits, cluster_spacing));
    for (const auto& ig : ex.ignored) {
      r.ignored_regions.push_back(
          {ig.faces.size(), ig.damaged_points, 0.0, "excess: too few points above the surface"});
    }
    excess = true;
    DELTAVOL_RETURN_IF_ERROR(process(ex));
  }
  timer.Done("offset_and_volume");
  report("construction", 0.9);
  if (spacing <= 0) spacing = preprocess::MedianSpacing(registered);
  DELTAVOL_RETURN_IF_ERROR(FinishRegions(*index, registered, seg, spacing, s, std::move(candidates),
                                         false, late_fit, cancel, &r));
  DELTAVOL_RETURN_IF_ERROR(FinishRegions(*index, registered, seg, spacing, s,
                                         std::move(excess_candidates), true, late_fit, cancel, &r));
  {
    // Volume uncertainties (pipeline/uncertainty.h), in the mesh frame.
    Vec3 scan_centroid = Vec3::Zero();
    for (const Vec3& p : registered) scan_centroid += p;
    scan_centroid /= static_cast<double>(registered.size());
    std::vector<VolumeUncertainty> all;
    for (auto* list : {&r.regions, &r.excess_regions}) {
      for (RegionResult& reg : *list) {
        UncertaintyInputs u;
        u.area_mm2 = reg.volume.area_mm2;
        u.unseen_area_mm2 = reg.unseen_area_mm2;
        u.max_depth_mm = reg.volume.max_depth_mm;
        u.centroid = reg.volume.centroid;
        u.noise_sigma_mm = r.noise_sigma_mm;
        u.spacing_mm = spacing;
        u.translation_stddev_mm = r.translation_stddev_mm;
        u.rotation_stddev_deg = r.rotation_stddev_deg;
        u.scan_centroid = scan_centroid;
        reg.uncertainty = RegionUncertainty(u);
        if (list == &r.regions) all.push_back(reg.uncertainty);
      }
    }
    r.total_uncertainty = TotalUncertainty(all);
  }
  if (s.output_frame == PipelineSettings::OutputFrame::kScan) {
    // Shells, centroids and boxes into the scan frame: p_scan = T_mesh_scan^-1 p_mesh.
    const registration::Transform T = r.registration.T_mesh_scan.inverse();
    const Eigen::Matrix3d R = T.topLeftCorner<3, 3>();
    const Vec3 t = T.topRightCorner<3, 1>();
    for (RegionResult& reg : r.excess_regions) {
      for (Vec3& v : reg.volume.shell.vertices) v = R * v + t;
      reg.volume.centroid = R * reg.volume.centroid + t;
      reg.volume.bbox = ComputeAabb(reg.volume.shell.vertices);
    }
    for (RegionResult& reg : r.regions) {
      for (Vec3& v : reg.volume.shell.vertices) v = R * v + t;
      reg.volume.centroid = R * reg.volume.centroid + t;
      reg.volume.bbox = ComputeAabb(reg.volume.shell.vertices);
    }
  }
  if (!r.ignored_regions.empty()) {
    r.warnings.push_back(std::to_string(r.ignored_regions.size()) +
                         " candidate region(s) ignored as noise (see ignored_regions)");
  }
  timer.Done("construction");
  report("done", 1.0);
  return r;
}

// The job boundary: the stages run in the job's own task arena (the caller's when it already has
// the concurrency asked for: the daemon runs each job's loading and stages in one arena), and
// exceptions from TBB, Embree or the allocator end here as a status.
StatusOr<PipelineResult> RunInArena(const TriangleMesh& mesh,
                                    const spatial::ClosestPointIndex* prebuilt,
                                    const PointCloud& scan, const PipelineSettings& settings,
                                    const std::optional<registration::Transform>& initial,
                                    const ProgressFn& progress, const CancelToken* cancel) {
  DELTAVOL_RETURN_IF_ERROR(ValidateSettings(settings));
  StatusOr<PipelineResult> out = InternalError("pipeline did not run");
  auto stages = [&] { out = RunStages(mesh, prebuilt, scan, settings, initial, progress, cancel); };
  const int wanted = settings.threads > 0 ? settings.threads : tbb::info::default_concurrency();
  try {
    if (tbb::this_task_arena::max_concurrency() == wanted) {
      stages();
    } else {
      tbb::task_arena arena(wanted);
      arena.execute(stages);
    }
  } catch (const std::bad_alloc&) {
    return ResourceExhaustedError("out of memory while computing the delta volume");
  } catch (const std::exception& e) {
    return InternalError(std::string("internal error: ") + e.what());
  }
  return out;
}

}  // namespace

StatusOr<PipelineResult> Run(const TriangleMesh& mesh, const PointCloud& scan,
                             const PipelineSettings& settings,
                             const std::optional<registration::Transform>& initial,
                             const ProgressFn& progress, const CancelToken* cancel) {
  return RunInArena(mesh, nullptr, scan, settings, initial, progress, cancel);
}

StatusOr<PipelineResult> Run(const spatial::ClosestPointIndex& index, const PointCloud& scan,
                             const PipelineSettings& settings,
                             const std::optional<registration::Transform>& initial,
                             const ProgressFn& progress, const CancelToken* cancel) {
  return RunInArena(index.mesh(), &index, scan, settings, initial, progress, cancel);
}

TriangleMesh MergeShells(const PipelineResult& result) {
  TriangleMesh all;
  for (const RegionResult& r : result.regions) {
    const int32_t base = static_cast<int32_t>(all.vertices.size());
    all.vertices.insert(all.vertices.end(), r.volume.shell.vertices.begin(),
                        r.volume.shell.vertices.end());
    for (const Tri& f : r.volume.shell.faces)
      all.faces.emplace_back(f[0] + base, f[1] + base, f[2] + base);
  }
  return all;
}

}  // namespace deltavol::pipeline
