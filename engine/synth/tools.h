// Damage tools of `deltavol synth`: convex solids removed from the part (a ball dent or chip, a
// machined pocket, a notch), with exact ray intervals for the simulated scan and the volume of
// their intersection with the reference mesh for the ground truth. CAD frame, mm.
#pragma once

#include <memory>
#include <vector>

#include "common/geometry.h"
#include "spatial/ray_caster.h"

namespace deltavol::synth {

class Tool {
 public:
  virtual ~Tool() = default;
  // The part of the ray o + t d (|d| = 1, 0 <= t <= t_max) inside the tool: [t0, t1]; false when
  // the ray misses it. The tool is convex, so the part is one interval.
  virtual bool Interval(const Vec3& o, const Vec3& d, double t_max, double* t0,
                        double* t1) const = 0;
  // Unit normal of the tool's surface at p (on it), pointing out of the tool.
  virtual Vec3 Normal(const Vec3& p) const = 0;
  // A box holding the tool's part inside `clip`.
  virtual Aabb Bounds(const Aabb& clip) const = 0;
};

class BallTool : public Tool {
 public:
  BallTool(const Vec3& centre, double radius) : c_(centre), r_(radius) {}
  bool Interval(const Vec3& o, const Vec3& d, double t_max, double* t0, double* t1) const override;
  Vec3 Normal(const Vec3& p) const override { return (p - c_).normalized(); }
  Aabb Bounds(const Aabb& clip) const override;

 private:
  Vec3 c_;
  double r_;
};

// A machined pocket: in the frame (u, v, w) at the surface point o (w the outward normal), the
// rounded rectangle |x| <= a, |y| <= b with corner radius r, from the floor at w = -depth upwards
// without end (the tool leaves the part through its surface). Walls drafted outwards by
// `draft_deg` (the cross-section grows by (w + depth) tan(draft)); a ball-end floor fillet of
// radius rf (the pocket is the set within rf of a smaller pocket). a = b = r: a round pocket.
// A notch through a wall is a pocket with b far larger than the wall.
struct PocketShape {
  Vec3 o, u, v, w;
  double a = 11, b = 8, r = 3, depth = 5, draft_deg = 0, rf = 0;
};

class PocketTool : public Tool {
 public:
  // `limit`: where the tool can matter (the part's box); the open top is cut there.
  PocketTool(const PocketShape& s, const Aabb& limit);
  bool Interval(const Vec3& o, const Vec3& d, double t_max, double* t0, double* t1) const override;
  Vec3 Normal(const Vec3& p) const override;
  Aabb Bounds(const Aabb& clip) const override;
  // Signed distance-like field: < 0 inside the tool, 0 on its surface.
  double Phi(const Vec3& p) const;

 private:
  PocketShape s_;
  double tan_, cos_;
  Aabb box_;  // the tool within `limit`
};

// Volume (mm^3) of tool ∩ solid(mesh) by columns along `axis` (n x n midpoint rule over the
// tool's shadow), each column's solid intervals from ray crossings cast from outside the mesh's
// box. An axis oblique to every wall keeps the column lengths continuous (a wall parallel to the
// columns would make the midpoint rule first order).
double ToolVolumeInMesh(const spatial::RayCaster& rc, const Tool& tool, const Vec3& axis, int n);

// A point of the damaged surface (the tool's surface inside the part) standing for `area_mm2`.
struct SurfaceSample {
  Vec3 p;
  double area_mm2;
};

// A solid inside a tool, integrated by columns: its volume, its connected pieces, and samples of
// the tool's surface inside the part (one where a column enters or leaves the solid through
// the tool, standing for the column's cross-section over the cosine between the column and the
// surface, the cosine at least 0.05).
struct ColumnSolid {
  double volume_mm3 = 0;
  std::vector<double> pieces_mm3;  // one per connected piece, largest first; sums to volume_mm3
  std::vector<SurfaceSample> surface;
};

// One column's stretch inside a solid: column j of its row, t0 < t1 along the columns (one
// origin plane for all columns).
struct ColumnRun {
  int j;
  double t0, t1;
};

// A column integration's results, row by row (rows run in parallel, each writes its own).
struct ColumnRows {
  explicit ColumnRows(int n) : length(n, 0), runs(n), surface(n) {}
  // The volume (the rows' lengths summed in row order, times cell_area, mm^2), the pieces and
  // the surface samples.
  ColumnSolid Assemble(double cell_area) &&;

  std::vector<double> length;                       // per row: its columns' lengths in the solid
  std::vector<std::vector<ColumnRun>> runs;         // per row: its runs (ColumnPieces)
  std::vector<std::vector<SurfaceSample>> surface;  // per row: its surface samples
};

// As ToolVolumeInMesh, with the pieces of tool ∩ solid(mesh) (a tool that cuts through a thin
// part removes several).
ColumnSolid ToolSolidInMesh(const spatial::RayCaster& rc, const Tool& tool, const Vec3& axis,
                            int n);

// Connected pieces of a solid sampled on a grid of parallel columns: rows[i] holds row i's runs
// ordered by column, then by t0. Two runs are connected when their columns are 4-neighbours and
// their t ranges overlap. Each piece's volume is its runs' length times cell_area (mm^2); largest
// first. Pieces that touch only between columns (closer than a column's width) count as one.
std::vector<double> ColumnPieces(const std::vector<std::vector<ColumnRun>>& rows, double cell_area);

}  // namespace deltavol::synth
