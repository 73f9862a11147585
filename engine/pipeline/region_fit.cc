#include "pipeline/region_fit.h"

#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <memory>
#include <optional>
#include <utility>

#include "mesh/analysis.h"
#include "mesh/normals.h"
#include "mesh/refine.h"
#include "mesh/topology.h"
#include "offset/least_squares_offset.h"
#include "pipeline/damage_clusters.h"
#include "pipeline/stage_timer.h"
#include "preprocess/outlier_removal.h"
#include "segmentation/wall_share.h"
#include "spatial/closest_point_index.h"

namespace deltavol::pipeline {
namespace {

// A point keeps its projection in a cropped refinement (RegionFitter::Refine) when its distance
// to the crop is its distance to the whole coarse segment within this (mm): the refinement moves
// the surface by up to ~1e-4 mm (grids of quads planar to 1e-9 in the cosine of their normals),
// and a point that projects outside the crop is farther by its distance to the crop's edge, which
// lies 4 edges beyond the damage.
constexpr double kSameProjection = 1e-3;

// Points of the unrefined fit that confirms a long-edge segment's damage (FitRegion).
constexpr size_t kConfirmPoints = 100000;

// SteepPointShare's cells: cubes of this many median point spacings.
constexpr double kWallCells = 2;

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

// The points of region `reg` of `found` below its low threshold on `side` (positions and signed
// depths, < 0, mirrored for the excess side), and those below the high threshold.
struct LowPoints {
  std::vector<Vec3> low;
  std::vector<double> depth;
};

LowPoints BelowLow(const segmentation::SegmentationResult& found, const segmentation::Region& reg,
                   std::span<const Vec3> pts, Side side) {
  LowPoints out;
  const double sign = side == Side::kExcess ? -1.0 : 1.0;
  for (size_t i = 0; i < reg.points.size(); ++i) {
    const double d = sign * found.hits[reg.points[i]].signed_distance;
    if (d < -found.low_threshold_mm) out.low.push_back(pts[i]), out.depth.push_back(d);
  }
  return out;
}

}  // namespace

void CheckShell(const PipelineSettings& s, Fitted* f, PipelineResult* r) {
  if (s.volume.check_self_intersections && !f->checked) {
    SubstageTimer t(r, "shell_check");
    f->dv.self_intersections = volume::CountSelfIntersections(f->dv.shell);
  }
  f->checked = true;
}

void AddIgnored(const std::vector<segmentation::Region>& ignored, const std::string& reason,
                PipelineResult* r) {
  for (const auto& ig : ignored) {
    r->ignored_regions.push_back({ig.faces.size(), ig.damaged_points, 0.0, reason});
  }
}

segmentation::DamageSettings SameThresholds(const segmentation::DamageSettings& base,
                                            const segmentation::SegmentationResult& first) {
  segmentation::DamageSettings ds = base;
  ds.threshold_mm = first.high_threshold_mm;
  ds.low_fraction = first.low_threshold_mm / first.high_threshold_mm;
  return ds;
}

// A segment refined around its damage, segmented again at that level.
struct RegionFitter::Refinement {
  std::unique_ptr<spatial::ClosestPointIndex> index;  // owns the refined segment
  std::vector<Vec3> points;                           // the region's points it keeps
  segmentation::SegmentationResult seg;               // of `points` on it
  std::vector<Vec3> normals;                          // offset directions at its nodes
};

RegionFitter::RegionFitter(const spatial::ClosestPointIndex& index,
                           std::span<const Vec3> registered,
                           const segmentation::SegmentationResult& seg, double spacing,
                           const PipelineSettings& s, const CancelToken* cancel, PipelineResult* r)
    : index_(index),
      mesh_(index.mesh()),
      registered_(registered),
      seg_(seg),
      spacing_(spacing),
      s_(s),
      cancel_(cancel),
      r_(r),
      normals_(mesh::VertexNormals(index.mesh(), index.topology())) {}

Status RegionFitter::AddCandidates(const segmentation::SegmentationResult& found, size_t k,
                                   Side side, std::vector<Candidate>* out) {
  const bool offset_only = side == Side::kExcess ||
                           s_.construction.mode == PipelineSettings::Construction::Mode::kOffset;
  return offset_only ? FitRegion(found, k, side, out) : ScanFirst(found, k, out);
}

// Algorithm 1 or the least-squares offset of one segment's nodes to its points (Eq. 4), then
// the closed shell (boundary flattening); the shell's self-intersection check comes later, for
// the regions kept (CheckShell).
StatusOr<Fitted> RegionFitter::Fit(const mesh::Submesh& in_sub, std::span<const Vec3> in_normals,
                                   std::span<const Vec3> pts, Side side) {
  // Interior edges between two boundary nodes would pinch the shell (fixed boundary): split.
  size_t pinches = 0;
  mesh::Submesh sub = mesh::SplitPinchEdges(in_sub, &pinches);
  std::vector<Vec3> sub_normals(in_normals.begin(), in_normals.end());
  if (pinches > 0) {
    const std::vector<Vec3> fresh = mesh::VertexNormals(sub.mesh, mesh::BuildTopology(sub.mesh));
    sub_normals.insert(sub_normals.end(), fresh.begin() + in_normals.size(), fresh.end());
  }
  if (side == Side::kExcess) {
    for (Tri& f : sub.mesh.faces) std::swap(f[1], f[2]);
    for (Vec3& n : sub_normals) n = -n;
  }
  std::optional<SubstageTimer> timer_fit(std::in_place, r_, "offset.fit");
  offset::OffsetResult off;
  if (s_.offset.method == offset::OffsetSettings::Method::kPaper) {
    DELTAVOL_ASSIGN_OR_RETURN(off,
                              offset::OffsetSegment(sub, sub_normals, pts, s_.offset, cancel_));
  } else {
    // Across a sharp edge, one common direction instead of the fanning vertex normals.
    const std::optional<Vec3> along =
        offset::CommonOffsetDirection(sub.mesh, s_.offset.sharp_edge_deg);
    DELTAVOL_ASSIGN_OR_RETURN(
        off,
        offset::LeastSquaresOffset(sub, sub_normals, pts, {s_.offset.smoothness}, along, cancel_));
  }
  // Nodes within their own noise of the CAD surface go back on it (the undamaged surface
  // around a dent); then patches of the fitted surface shallower than the high threshold are
  // noise, as whole regions are below (the cut would keep their negative half).
  offset::DropInsignificantNodes(sub.mesh, seg_.noise_sigma_mm, s_.offset.significance_sigmas,
                                 &off);
  offset::DropShallowPatches(sub.mesh, seg_.high_threshold_mm, &off);
  timer_fit.reset();
  SubstageTimer timer_shell(r_, "offset.shell");
  volume::VolumeSettings vs = s_.volume;
  vs.check_self_intersections = false;  // only for the regions kept (CheckShell)
  volume::DeltaVolume dv = volume::BuildDeltaVolume(sub, off, vs);
  return Fitted{std::move(sub), std::move(off), std::move(dv), false};
}

// A fit as a candidate, with its damage's box and deep points (missing side), or among the
// ignored regions when it never gets below the high threshold.
Status RegionFitter::Record(Fitted fitted, uint64_t damaged, std::span<const Vec3> pts, Side side,
                            std::vector<Candidate>* out) {
  if (fitted.dv.max_depth_mm < seg_.high_threshold_mm) {
    // The fitted damaged surface never gets below the high threshold: noise, not damage.
    r_->ignored_regions.push_back({fitted.sub.mesh.faces.size(), damaged, fitted.dv.max_depth_mm,
                                   "fitted surface shallower than the high threshold"});
    return OkStatus();
  }
  Candidate c;
  c.damaged = damaged;
  c.points = pts.size();
  if (side == Side::kMissing) {
    const std::vector<spatial::ClosestPoint> at = index_.QueryBatch(pts);
    std::vector<Vec3> low;
    std::vector<double> depth;
    for (size_t i = 0; i < pts.size(); ++i) {
      if (!(at[i].signed_distance < -seg_.low_threshold_mm)) continue;
      low.push_back(pts[i]);
      depth.push_back(at[i].signed_distance);
      if (depth.back() < -seg_.high_threshold_mm) c.deep.push_back(pts[i]);
    }
    DELTAVOL_ASSIGN_OR_RETURN(
        c.box, DamageBox(low, depth, seg_.high_threshold_mm, s_.damage.cluster_spacings * spacing_,
                         std::max<uint64_t>(1, s_.damage.min_region_points)));
  }
  c.fitted = std::move(fitted);
  out->push_back(std::move(c));
  return OkStatus();
}

// The refined segment's target edge h (0: no refinement), for the two cases of coarse CAD
// triangles (PipelineSettings::Refine):
//  - the segment leaves Algorithm 1 (almost) no internal node to move, or covers a whole closed
//    component (`*coarse`): h = edge_factor x the median point spacing, so that the offset has
//    nodes to move and the region is no larger than the damage;
//  - (long_edges) it has nodes, but long edges: h from the spacing of its own damaged points (a
//    dent's points are often sparser than the scan's median, e.g. on a steep groove wall).
double RegionFitter::RefineEdge(const segmentation::SegmentationResult& found,
                                const segmentation::Region& reg, const mesh::Submesh& sub,
                                std::span<const Vec3> pts, Side side, bool* coarse) {
  *coarse = false;
  if (!s_.refine.enabled) return 0;
  const mesh::MeshTopology st = mesh::BuildTopology(sub.mesh);
  uint64_t internal = 0, boundary = 0;
  for (uint8_t b : st.boundary_vertex) (b ? boundary : internal) += 1;
  *coarse = boundary == 0 || internal < s_.refine.min_internal_nodes;
  if (*coarse || !s_.refine.long_edges) return s_.refine.edge_factor * spacing_;
  const std::vector<Vec3> deep = BelowLow(found, reg, pts, side).low;
  return s_.refine.edge_factor * std::max(spacing_, preprocess::MedianAreaSpacing(deep));
}

Status RegionFitter::FitRegion(const segmentation::SegmentationResult& found, size_t k, Side side,
                               std::vector<Candidate>* out) {
  const segmentation::Region& reg = found.regions[k];
  const mesh::Submesh sub = mesh::ExtractSubmesh(mesh_, reg.faces);
  std::vector<Vec3> pts(reg.points.size());
  for (size_t i = 0; i < pts.size(); ++i) pts[i] = registered_[reg.points[i]];
  std::vector<Vec3> sub_normals(sub.parent_vertex.size());
  for (size_t v = 0; v < sub_normals.size(); ++v) sub_normals[v] = normals_[sub.parent_vertex[v]];
  bool coarse = false;
  const double h = RefineEdge(found, reg, sub, pts, side, &coarse);
  const bool refine = (coarse || (s_.refine.enabled && s_.refine.long_edges)) && h > 0 &&
                      mesh::MaxEdgeLength(sub.mesh) > 2 * h;
  if (!refine) {
    DELTAVOL_ASSIGN_OR_RETURN(Fitted f, Fit(sub, sub_normals, pts, side));
    return Record(std::move(f), reg.damaged_points, pts, side, out);
  }
  // With long edges, the unrefined fit confirms the damage before the refinement (on at most
  // kConfirmPoints of the segment's points, strided: a long CAD strip holds a million, and the
  // fit's cost follows them); it is fitted again on all of them only if it is reported, which
  // happens when a refined shell fails the output check.
  std::optional<Fitted> unrefined;
  bool confirmed_on_all = true;
  if (!coarse) {
    std::vector<Vec3> few;
    const size_t stride = (pts.size() + kConfirmPoints - 1) / kConfirmPoints;
    for (size_t i = 0; stride > 1 && i < pts.size(); i += stride) few.push_back(pts[i]);
    confirmed_on_all = few.empty();
    DELTAVOL_ASSIGN_OR_RETURN(Fitted f, Fit(sub, sub_normals, confirmed_on_all ? pts : few, side));
    if (f.dv.max_depth_mm < seg_.high_threshold_mm) {  // noise at this level: stays ignored
      return Record(std::move(f), reg.damaged_points, pts, side, out);
    }
    unrefined = std::move(f);
  }
  return FitRefined(found, reg, sub, sub_normals, pts, h, std::move(unrefined), confirmed_on_all,
                    side, out);
}

// The candidates of a segment refined around its damage (Refine), one per refined region; its
// unrefined fit instead if one of their shells fails the output check (`unrefined`: the fit that
// confirmed the damage, on all of `pts` when `confirmed_on_all`; none for a coarse segment).
Status RegionFitter::FitRefined(const segmentation::SegmentationResult& found,
                                const segmentation::Region& reg, const mesh::Submesh& sub,
                                std::span<const Vec3> sub_normals, std::span<const Vec3> pts,
                                double h, std::optional<Fitted> unrefined, bool confirmed_on_all,
                                Side side, std::vector<Candidate>* out) {
  DELTAVOL_ASSIGN_OR_RETURN(Refinement fine, Refine(found, reg, sub, pts, h, side));
  struct FineRegion {
    Fitted fitted;
    uint64_t damaged;
    std::vector<Vec3> points;
  };
  std::vector<FineRegion> fits;
  bool all_valid = true;
  for (const auto& freg : fine.seg.regions) {
    const mesh::Submesh fsub = mesh::ExtractSubmesh(fine.index->mesh(), freg.faces);
    std::vector<Vec3> fn(fsub.parent_vertex.size()), fpts(freg.points.size());
    for (size_t v = 0; v < fn.size(); ++v) fn[v] = fine.normals[fsub.parent_vertex[v]];
    for (size_t i = 0; i < fpts.size(); ++i) fpts[i] = fine.points[freg.points[i]];
    DELTAVOL_ASSIGN_OR_RETURN(Fitted f, Fit(fsub, fn, fpts, side));
    if (unrefined && f.dv.max_depth_mm >= seg_.high_threshold_mm) {
      CheckShell(s_, &f, r_);
      all_valid = all_valid && f.dv.valid();
    }
    fits.push_back({std::move(f), freg.damaged_points, std::move(fpts)});
  }
  if (unrefined && !all_valid) {
    r_->warnings.push_back(
        "a segment refined for its long CAD triangles gave a shell that fails "
        "the output check: its unrefined fit is reported instead");
    if (!confirmed_on_all) {
      DELTAVOL_ASSIGN_OR_RETURN(unrefined, Fit(sub, sub_normals, pts, side));
    }
    return Record(std::move(*unrefined), reg.damaged_points, pts, side, out);
  }
  ++r_->refined_regions;
  AddIgnored(fine.seg.ignored, "too few damaged points", r_);
  for (FineRegion& fr : fits) {
    DELTAVOL_RETURN_IF_ERROR(Record(std::move(fr.fitted), fr.damaged, fr.points, side, out));
  }
  return OkStatus();
}

// Only around the damage: the segmentation at the refined level keeps the point clusters of
// DamageClusters (same distances: the refined faces lie on the coarse ones), so its regions take
// the faces that receive their points' projections (within the clusters' depth of them), a ring
// around those and the faces inside: all within depth + 4 e of the clusters' boxes. The
// refinement is kept to those grown boxes, and the points whose projection it keeps
// (PointsOnCrop) are segmented again; the others project outside, onto faces no region there
// takes.
StatusOr<RegionFitter::Refinement> RegionFitter::Refine(
    const segmentation::SegmentationResult& found, const segmentation::Region& reg,
    const mesh::Submesh& sub, std::span<const Vec3> pts, double h, Side side) {
  SubstageTimer timer(r_, "offset.refine");
  const LowPoints lp = BelowLow(found, reg, pts, side);
  DELTAVOL_ASSIGN_OR_RETURN(
      const std::vector<DamageCluster> clusters,
      DamageClusters(lp.low, lp.depth, found.high_threshold_mm,
                     s_.damage.cluster_spacings * spacing_,
                     std::max<uint64_t>(1, s_.damage.min_region_points), true));
  auto crop = [&](double e) { return GrownBoxes(clusters, 1, 4 * e); };
  DELTAVOL_ASSIGN_OR_RETURN(TriangleMesh fine,
                            RefineToHoldPoints(sub.mesh, h, s_.refine.max_triangles, crop));
  const bool cropped = !clusters.empty();  // (the points' projections then come with them)
  Refinement out;
  DELTAVOL_ASSIGN_OR_RETURN(out.index, spatial::ClosestPointIndex::Build(std::move(fine)));
  DELTAVOL_ASSIGN_OR_RETURN(const OnCrop on, PointsOnCrop(pts, clusters, *out.index, sub.mesh));
  out.points.resize(on.kept.size());
  for (size_t j = 0; j < on.kept.size(); ++j) out.points[j] = pts[on.kept[j]];
  DELTAVOL_ASSIGN_OR_RETURN(
      out.seg, segmentation::Segment(*out.index, out.points, SameThresholds(s_.damage, seg_),
                                     cancel_, side, cropped ? &on.hits : nullptr, spacing_));
  out.normals = RefinedNormals(out.index->mesh(), out.index->topology());
  return out;
}

// Offset directions on a refined segment: the reference mesh's corner normals (smooth fans)
// interpolated at each new node. The refined faces' own vertex normals would turn abruptly at
// every mild CAD edge (the strips of a tessellated cylinder), and thin refined faces along such
// an edge fold when offset along them.
std::vector<Vec3> RegionFitter::RefinedNormals(const TriangleMesh& fine,
                                               const mesh::MeshTopology& topo) {
  if (corner_normals_.empty()) {
    corner_normals_ = mesh::CornerNormals(mesh_, index_.topology(), s_.offset.sharp_edge_deg);
  }
  const std::vector<spatial::ClosestPoint> at = index_.QueryBatch(fine.vertices);
  std::vector<Vec3> normals = mesh::VertexNormals(fine, topo);
  for (size_t v = 0; v < fine.vertices.size(); ++v) {
    if (!at[v].found()) continue;  // (cannot happen: every node lies on the mesh)
    Vec3 n = Vec3::Zero();
    for (int c = 0; c < 3; ++c) n += at[v].bary[c] * corner_normals_[at[v].face][c];
    if (n.squaredNorm() > 0) normals[v] = n.normalized();
  }
  return normals;
}

// Auto (and scan) mode: a region whose scan shows steep walls (segmentation/wall_share.h) goes
// to the scan construction without an offset fit, one candidate per damage cluster; it is fitted
// only if that fails (LateFit).
Status RegionFitter::ScanFirst(const segmentation::SegmentationResult& found, size_t k,
                               std::vector<Candidate>* out) {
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
    low.push_back(registered_[i]);
    signed_depth.push_back(h.signed_distance);
    if (h.signed_distance < -found.high_threshold_mm) c.deep.push_back(registered_[i]);
  }
  c.steep_points = segmentation::SteepPointShare(projections, depths, kWallCells * spacing_,
                                                 s_.construction.wall_deg, found.noise_sigma_mm);
  // Fitted after all: the region's candidates carry its share too.
  auto fit_instead = [&]() -> Status {
    const size_t before = out->size();
    DELTAVOL_RETURN_IF_ERROR(FitRegion(found, k, Side::kMissing, out));
    for (size_t i = before; i < out->size(); ++i) (*out)[i].steep_points = c.steep_points;
    return OkStatus();
  };
  if (s_.construction.mode == PipelineSettings::Construction::Mode::kScan) {
    c.reason = "setting";
  } else if (c.steep_points > s_.construction.max_steep_point_share) {
    char why[128];
    std::snprintf(why, sizeof why,
                  "scan walls steeper than %g degrees (%.0f %% of its damaged points)",
                  s_.construction.wall_deg, 100 * c.steep_points);
    c.reason = why;
  } else {
    return fit_instead();
  }
  // One candidate per damage cluster (DamageBox's), as the refined regions of a fit would be:
  // two pockets on one long CAD face get a grid each.
  DELTAVOL_ASSIGN_OR_RETURN(
      const std::vector<DamageCluster> clusters,
      DamageClusters(low, signed_depth, found.high_threshold_mm,
                     s_.damage.cluster_spacings * spacing_,
                     std::max<uint64_t>(1, s_.damage.min_region_points), false));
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
    out->push_back(std::move(one));
  }
  return OkStatus();
}

StatusOr<std::vector<Candidate>> RegionFitter::LateFit(const Candidate& c) {
  std::vector<Candidate> fitted;
  DELTAVOL_RETURN_IF_ERROR(FitRegion(seg_, c.region, Side::kMissing, &fitted));
  for (Candidate& f : fitted) f.steep_points = c.steep_points;
  return fitted;
}

}  // namespace deltavol::pipeline
