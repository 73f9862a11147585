// The scan construction of a region's delta volume: the part's damaged surface is
// reconstructed from the region's own scan points, so the shell follows the scan wherever it goes
// (vertical walls, notches through rims, chips around an edge), where the offset construction
// (Algorithm 1 and the least-squares fit) builds a height field over the CAD segment.
//
// On a grid of step h around the region (mesh frame, mm):
//   f_cad(x)  exact signed distance to the CAD mesh (closest-point index, angle-weighted
//             pseudo-normals; > 0 outside), evaluated exactly within a few voxels of the CAD
//             surface and bounded elsewhere (it is 1-Lipschitz, so a block whose centre is far
//             enough from the surface has one sign);
//   f_scan(x) the distance to the oriented scan points' algebraic sphere around x (APSS,
//             Guennebaud & Gross 2007: a moving least-squares fit constrained by the normals,
//             compact kernel (1 - d^2/r^2)^3; exact on planes and spheres, where the IMLS mean of
//             tangent-plane distances is off by ~d^2/2R; only points whose normal agrees with
//             the nearest point's, so two sheets of a thin wall do not mix), > 0 outside the
//             scanned part, within sqrt(3) h + the spacing of the points; farther
//             away its sign is filled from the band (flood fill; where a component of such nodes
//             touches both signs, the scan has a hole: each node takes the side the winding number
//             of the scanned part gives it, volume/winding.h, or where that is unclear (between
//             1/4 and 3/4, next to the hole) the side of the two nearest sheets around it
//             extended to their crease, volume/hole_fill.h; the region reports unseen area);
//   snap      where the scan surface lies within snap_sigmas x sigma of the CAD surface, it is the
//             CAD surface (f_scan := f_cad, blended to the scan by 2 x that), so the noise of the
//             undamaged rim adds no slivers and no one-sided bias;
//   delta     { f_cad < 0 and f_scan > 0 } = { g < 0 }, g = max(f_cad, -f_scan).
//   enclosed  material the sign fill leaves floating inside the delta (unreached from the grid's
//             faces) is delta (volume/enclosed.h): a scanned part is one solid.
// The shell is g's zero set by marching tetrahedra (Freudenthal/Kuhn split of every cube, six
// tetrahedra sharing its main diagonal: neighbouring cubes agree on every face, so the surface is
// closed, and it is embedded), one shell per connected component of delta nodes that holds seed
// points (the region's damaged points) and is no noise (ScanShellInput::min_depth_mm). Grid nodes
// on the box's faces count as outside, so every shell is closed even where the damage leaves the
// box. The points are taken in Morton order (the stages' memory access follows space).
//
// Memory: about 14 B per grid node, 4 more while nodes behind a hole are decided (max_grid_nodes
// bounds it: h grows, with a note, before the grid does). Parallel over grid blocks with TBB in
// the caller's arena; results do not depend on the thread count.
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "common/cancel.h"
#include "common/geometry.h"
#include "common/status.h"
#include "volume/delta_volume.h"

namespace deltavol::spatial {
class ClosestPointIndex;
}

namespace deltavol::volume {

struct ScanShellSettings {
  // Grid step h = voxel_factor x the spacing (ScanShellInput::spacing_mm). 2: the fitted field
  // is smooth at the kernel's scale (3 spacings) and the extraction keeps creases exactly, so
  // a finer grid changes volumes within their noise at several times the cost (docs/accuracy.md).
  double voxel_factor = 2.0;
  double min_voxel_mm = 0.08;            // the smallest grid step
  double depth_steps = 8;                // and at most 1/8 of the damage's depth (0: no such bound)
  uint64_t max_grid_nodes = 16'000'000;  // ~14 B each; past it h grows (a note says so)
  double kernel_factor = 3.0;    // sphere-fit kernel radius = max(kernel_factor x spacing, 4 sigma)
  double normal_factor = 2.5;    // PCA radius = max(normal_factor x spacing, 6 sigma)
  double snap_sigmas = 1.0;      // scan within this x sigma of the CAD surface is the CAD
  double unseen_factor = 3.0;    // scan-side shell farther than this x spacing from every
                                 // scan point is unseen (reported, warned)
  uint64_t min_points = 50;      // fewer oriented points in the box: FAILED_PRECONDITION
  uint64_t min_seed_points = 3;  // a delta component needs this many seeds to be a shell
};

// One region (or several overlapping ones) to build.
struct ScanShellInput {
  Aabb box;                     // the damage to enclose (e.g. its damaged points), mesh frame
  std::span<const Vec3> seeds;  // damaged points (mesh frame) that select the components
  double spacing_mm = 0;        // the points' spacing around the region (> 0): the pipeline passes
                                // their median area spacing (preprocess::MedianAreaSpacing)
  double noise_sigma_mm = 0;    // scan noise (>= 0)
  double min_depth_mm = 0;      // components shallower than this are dropped (noise), as are
                                // those with no opening on the CAD surface (a void) and those
                                // whose mean depth over their opening is below 3 noise sigma
};

struct ScanShell {
  DeltaVolume volume;          // area_mm2: the shell's faces on the CAD surface (the opening)
  double scan_area_mm2 = 0;    // the shell's faces on the scanned surface
  double unseen_area_mm2 = 0;  // of which no scan point lies within unseen_factor x spacing
  uint64_t seed_points = 0;
  uint64_t grid_nodes = 0;         // negative (delta) nodes of the component
  bool reaches_grid_edge = false;  // next to the grid's faces: the damage leaves the box there
                                   // and the shell is cut (the pipeline warns)
};

struct ScanShellResult {
  std::vector<ScanShell> shells;  // components holding seeds, deepest first ties by first seed
  double voxel_mm = 0;
  uint64_t grid_nodes = 0;    // of the grid the shells come from
  bool grid_rebuilt = false;  // a shell reached the faces of the box that can hold the delta
                              // (volume/grid_box.h): built again on the full grid
  uint64_t points_used = 0;   // oriented points in the box
  uint64_t points_in_box = 0;
  uint64_t unoriented_points = 0;   // no normal (too few neighbours, not flat, not reached)
  uint64_t conflicted_nodes = 0;    // sign from the nearest oriented point (scan holes)
  uint64_t dropped_components = 0;  // delta components without seeds, or noise (above)
  uint64_t enclosed_nodes = 0;      // material floating inside the delta, made delta
                                    // (volume/enclosed.h)
  std::vector<std::string> notes;
  std::vector<std::pair<std::string, double>> timings_s;  // sub-stage, seconds, in order
};

// FAILED_PRECONDITION when the box holds fewer than min_points oriented points (too few to
// reconstruct) or no seed; INVALID_ARGUMENT for a bad input (empty box, spacing <= 0);
// CANCELLED when `cancel` fires; RESOURCE_EXHAUSTED from the point grids.
StatusOr<ScanShellResult> BuildScanShells(const spatial::ClosestPointIndex& cad,
                                          std::span<const Vec3> scan_points,
                                          const ScanShellInput& input,
                                          const ScanShellSettings& settings,
                                          const CancelToken* cancel = nullptr);

}  // namespace deltavol::volume
