#include "pipeline/construction.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <optional>
#include <string>
#include <utility>

#include "common/union_find.h"
#include "pipeline/damage_clusters.h"
#include "pipeline/stage_timer.h"
#include "preprocess/outlier_removal.h"
#include "spatial/closest_point_index.h"
#include "spatial/crop.h"
#include "volume/scan_shell.h"

namespace deltavol::pipeline {
namespace {

using Mode = PipelineSettings::Construction::Mode;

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

// The median area spacing (preprocess::MedianAreaSpacing) of the scan points within 1 mm of a
// region's box: where stations overlap, the nearest neighbour lies much closer than the points'
// density says (the scan-wide median nearest-neighbour distance is a fraction of it). 0 for fewer
// than 50 points.
double LocalSpacing(std::span<const Vec3> points, const Aabb& box) {
  const std::vector<Vec3> near =
      spatial::PointsInBox(points, box.min - Vec3::Constant(1.0), box.max + Vec3::Constant(1.0));
  return near.size() < 50 ? 0.0 : preprocess::MedianAreaSpacing(near);
}

// One candidate's construction and why; the offset fit's misfit and wall share when it has one.
struct Choice {
  bool scan = false;
  bool offset_failed = false;  // auto chose the scan: the offset fit misfits or fails
  std::string reason;
  double misfit = 0;
  double steep = 0;
};

// The misfit and wall share of a fitted candidate (its shell checked first).
void Measure(const ConstructionInputs& in, Candidate* c, Choice* ch, PipelineResult* r) {
  const PipelineSettings& s = *in.settings;
  CheckShell(s, &c->fitted, r);
  ch->misfit =
      Misfit(c->fitted.dv.shell, c->deep, s.construction.misfit_sigmas * in.seg->noise_sigma_mm);
  ch->steep = SteepShare(c->fitted, s.construction.wall_deg, in.seg->high_threshold_mm);
}

StatusOr<std::vector<Choice>> Choose(const ConstructionInputs& in, std::vector<Candidate>* cands,
                                     bool excess, PipelineResult* r) {
  const PipelineSettings& s = *in.settings;
  std::vector<Choice> out(cands->size());
  for (size_t i = 0; i < cands->size(); ++i) {
    Candidate& c = (*cands)[i];
    Choice& ch = out[i];
    if (excess || s.construction.mode == Mode::kOffset) {
      ch.reason = excess ? "excess regions use the offset construction" : "setting";
      continue;
    }
    if (in.cancel && in.cancel->cancelled()) return CancelledError("job cancelled");
    if (!c.has_fit) {
      ch.scan = ch.offset_failed = true, ch.reason = c.reason;
      continue;
    }
    Measure(in, &c, &ch, r);
    if (s.construction.mode == Mode::kScan) {
      ch.scan = true, ch.reason = "setting";
    } else if (!c.fitted.dv.valid()) {
      ch.scan = ch.offset_failed = true, ch.reason = "offset shell invalid";
    } else if (ch.misfit > s.construction.max_misfit_fraction) {
      ch.scan = ch.offset_failed = true, ch.reason = "offset misfit";
    } else if (ch.steep > s.construction.max_wall_share) {
      char why[96];
      std::snprintf(why, sizeof why, "offset walls steeper than %g degrees (%.0f %% of its area)",
                    s.construction.wall_deg, 100 * ch.steep);
      ch.scan = true, ch.reason = why;
    } else {
      ch.reason = "offset fit represents the region";
    }
  }
  return out;
}

// The scan construction's spacing, per candidate: the median area each scan point around it
// covers (LocalSpacing), at least the scan-wide spacing. Only computed when a grid is built.
std::vector<double> GridSpacings(const ConstructionInputs& in, std::span<const Candidate> cands,
                                 std::span<const Choice> choices) {
  std::vector<double> out(cands.size(), in.spacing);
  if (std::none_of(choices.begin(), choices.end(), [](const Choice& c) { return c.scan; })) {
    return out;
  }
  for (size_t i = 0; i < cands.size(); ++i) {
    out[i] = std::max(in.spacing, LocalSpacing(in.registered, cands[i].box));
  }
  return out;
}

// Groups: a region whose grid would overlap a scan region's is built on the same grid (and so
// from the scan too). A group's root is its first member.
UnionFind<size_t> GridGroups(const ConstructionInputs& in, std::span<const Candidate> cands,
                             std::span<const double> spacing, std::span<Choice> choices) {
  const PipelineSettings& s = *in.settings;
  const double sigma = in.seg->noise_sigma_mm;
  auto margin = [&](double h) {  // twice a grid's margin around its damage (scan_shell.cc)
    return 2 * (2 * std::max(s.scan.kernel_factor * h, 4 * sigma) +
                4 * std::max(s.scan.voxel_factor * h, s.scan.min_voxel_mm));
  };
  const size_t n = cands.size();
  UnionFind<size_t> groups(n);
  for (bool changed = true; changed;) {
    changed = false;
    for (size_t i = 0; i < n; ++i) {
      for (size_t j = i + 1; j < n; ++j) {
        if (!(choices[i].scan || choices[j].scan) ||
            !Overlap(cands[i].box, cands[j].box, margin(std::max(spacing[i], spacing[j])))) {
          continue;
        }
        groups.Union(i, j);
        for (size_t k : {i, j}) {
          if (!choices[k].scan) {
            choices[k].scan = true, choices[k].reason = "grid shared with a scan region";
            changed = true;
          }
        }
      }
    }
  }
  return groups;
}

// The shells of one group of scan candidates (`members`), on one grid over their boxes.
StatusOr<volume::ScanShellResult> BuildGroup(const ConstructionInputs& in,
                                             std::span<const Candidate> cands,
                                             std::span<const size_t> members,
                                             std::span<const double> spacing, PipelineResult* r) {
  volume::ScanShellInput sin;
  std::vector<Vec3> seeds;
  double group_spacing = 0;
  for (size_t j : members) {
    group_spacing = std::max(group_spacing, spacing[j]);
    sin.box.Extend(cands[j].box.min);
    sin.box.Extend(cands[j].box.max);
    seeds.insert(seeds.end(), cands[j].deep.begin(), cands[j].deep.end());
  }
  if (sin.box.empty() || seeds.empty()) {
    return FailedPreconditionError("scan construction: no damaged point");
  }
  sin.seeds = seeds;
  sin.spacing_mm = group_spacing;
  sin.noise_sigma_mm = in.seg->noise_sigma_mm;
  sin.min_depth_mm = in.seg->high_threshold_mm;
  std::optional<SubstageTimer> timer(std::in_place, r, "scan_shell");
  DELTAVOL_ASSIGN_OR_RETURN(
      volume::ScanShellResult built,
      volume::BuildScanShells(*in.index, in.registered, sin, in.settings->scan, in.cancel));
  timer.reset();
  // A shell next to the grid's faces is cut there: the damage reaches past its box. (Growing
  // the box and building again fired only on pockets beside a bore whose unseen walls the hole
  // fill had carried to the edge, and made them worse: docs/accuracy.md.)
  if (std::any_of(built.shells.begin(), built.shells.end(),
                  [](const volume::ScanShell& sh) { return sh.reaches_grid_edge; })) {
    r->warnings.push_back(
        "scan construction: a shell reaches the edge of its grid (the damage, "
        "or the fill of an unseen wall, goes on past it): its volume may be "
        "cut there");
  }
  for (const auto& [part, seconds] : built.timings_s) {
    AddSubstage(r, "scan_shell." + part, seconds);
  }
  return built;
}

// The scan construction of a group found nothing or failed (`why`): each member reported from
// its offset fit (fitted now if it was sent to the scan first: once per segmentation region, in
// `late`), or ignored as noise when the offset could not represent it and the scan shows no delta
// deeper than the threshold.
Status FallBack(const ConstructionInputs& in, std::vector<Candidate>* cands,
                std::span<const Choice> choices, std::span<const size_t> members, bool built_ok,
                const std::string& why, bool excess, std::map<size_t, std::vector<Candidate>>* late,
                PipelineResult* r) {
  const PipelineSettings& s = *in.settings;
  bool warned = false;
  auto fall_back = [&](Candidate* c, const Choice& ch, bool may_be_noise) {
    // The scan shows nothing deeper than the threshold, and the offset fit barely reaches
    // below it (an outlier cluster the offset surface bent to): noise, not damage.
    if (may_be_noise && built_ok && c->fitted.dv.max_depth_mm < 2 * in.seg->high_threshold_mm) {
      r->ignored_regions.push_back(
          {c->fitted.sub.mesh.faces.size(), c->damaged, c->fitted.dv.max_depth_mm,
           "the scan shows no delta volume deeper than the threshold (" + ch.reason + ")"});
      return;
    }
    if (!warned) {
      r->warnings.push_back("a region the offset fit misfits (" + choices[members[0]].reason +
                            ") is reported from its offset fit: " + why);
      warned = true;
    }
    AddRegion(
        FromOffset(s, c, ch.reason + "; scan construction failed: " + why, ch.misfit, ch.steep, r),
        excess, CoversWholeComponent(*c), r);
  };
  for (size_t j : members) {
    Candidate& cj = (*cands)[j];
    if (cj.has_fit) {
      fall_back(&cj, choices[j], choices[j].offset_failed);
      continue;
    }
    auto cached = late->find(cj.region);
    if (cached == late->end()) {
      DELTAVOL_ASSIGN_OR_RETURN(std::vector<Candidate> fitted, in.late_fit(cj));
      cached = late->emplace(cj.region, std::move(fitted)).first;
    }
    for (Candidate& f : cached->second) {  // the fitted candidates in this one's box
      if (f.reported || !Overlap(f.box, cj.box, 0)) continue;
      f.reported = true;
      Choice fc;
      fc.reason = choices[j].reason;
      Measure(in, &f, &fc, r);
      fall_back(&f, fc, true);
    }
  }
  return OkStatus();
}

// The shells a group's scan construction built, as regions.
void AddScanShells(const ConstructionInputs& in, volume::ScanShellResult built,
                   const Candidate& first, const Choice& choice, bool excess, PipelineResult* r) {
  for (const std::string& note : built.notes) r->warnings.push_back("scan construction: " + note);
  for (volume::ScanShell& sh : built.shells) {
    RegionResult rr;
    rr.points = built.points_used;
    rr.damaged_points = sh.seed_points;
    rr.construction = "scan";
    rr.construction_reason = choice.reason;
    rr.offset_fitted = first.has_fit;
    rr.misfit_fraction = choice.misfit;
    rr.wall_share = choice.steep;
    rr.steep_point_share = first.steep_points;
    rr.scan_area_mm2 = sh.scan_area_mm2;
    rr.unseen_area_mm2 = sh.unseen_area_mm2;
    rr.voxel_mm = built.voxel_mm;
    rr.grid_nodes = built.grid_nodes;
    rr.grid_rebuilt = built.grid_rebuilt;
    rr.volume = std::move(sh.volume);
    if (in.settings->volume.check_self_intersections) {
      rr.volume.self_intersections = volume::CountSelfIntersections(rr.volume.shell);
    }
    rr.offset_converged = true;
    AddRegion(std::move(rr), excess, false, r);
  }
}

}  // namespace

Status FinishRegions(const ConstructionInputs& in, std::vector<Candidate> cands, bool excess,
                     PipelineResult* r) {
  DELTAVOL_ASSIGN_OR_RETURN(std::vector<Choice> choices, Choose(in, &cands, excess, r));
  const std::vector<double> spacing = GridSpacings(in, cands, choices);
  UnionFind<size_t> groups = GridGroups(in, cands, spacing, choices);
  std::map<size_t, std::vector<Candidate>> late;  // late fits, by segmentation region
  for (size_t i = 0; i < cands.size(); ++i) {
    if (!choices[i].scan) {
      const Choice& ch = choices[i];
      AddRegion(FromOffset(*in.settings, &cands[i], ch.reason, ch.misfit, ch.steep, r), excess,
                CoversWholeComponent(cands[i]), r);
      continue;
    }
    if (groups.Find(i) != i) continue;  // built with its group's first member
    std::vector<size_t> members;
    for (size_t j = i; j < cands.size(); ++j) {
      if (choices[j].scan && groups.Find(j) == i) members.push_back(j);
    }
    StatusOr<volume::ScanShellResult> built = BuildGroup(in, cands, members, spacing, r);
    if (!built.ok() && (built.status().code() == StatusCode::kCancelled ||
                        in.settings->construction.mode == Mode::kScan)) {
      return Status(built.status().code(), "region " + std::to_string(r->regions.size()) +
                                               " (construction scan): " + built.status().message());
    }
    if (!built.ok() || built->shells.empty()) {
      const std::string why =
          built.ok() ? "the scan construction found no delta volume" : built.status().message();
      DELTAVOL_RETURN_IF_ERROR(
          FallBack(in, &cands, choices, members, built.ok(), why, excess, &late, r));
      continue;
    }
    AddScanShells(in, std::move(*built), cands[members[0]], choices[members[0]], excess, r);
  }
  return OkStatus();
}

}  // namespace deltavol::pipeline
