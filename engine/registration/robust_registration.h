// Registration from any pose, robust to the damage:
//   1. coarse global alignment (unless an initial pose is given): principal axes of the scan and
//      of the mesh surface, all 24 proper axis permutations/sign flips as hypotheses, each refined
//      briefly and scored by its inlier fraction; the best one wins (deterministic);
//   2. fine alignment: point-to-plane ICP directly against the mesh (closest points through the
//      BVH, the closest face's plane), Gauss-Newton on the 6 pose parameters with Tukey
//      weights whose scale (a robust sigma from the residuals' MAD) shrinks as it converges, so
//      the damaged area and remaining outliers do not pull the fit. The 6x6 normal equations are
//      accumulated with tbb::parallel_deterministic_reduce. A strided subset of the scan is used
//      until convergence, then all points for the last iterations;
//   2b. a part of revolution whose turn about its axis is the one free direction: turns over the
//      full circle every `turn_step_deg`, scored by the points within the Tukey cut-off, settled
//      again from the best (coarse facets fix the turn, but too weakly for Gauss-Newton);
//   2c. a near-spherical part whose three turns about one centre are free (a ball, a coarse
//      polyhedral sphere): rotations about the centre on a grid of kRotationStepDeg (10), scored
//      the same way coarse to fine, the best kRotationRefined settled, and the best of those
//      kept if its Tukey cost is clearly (kRotationGain) below the current pose's (facets fix
//      the pose; a smooth sphere stays where it is); with turn_step_deg > 0;
//   3. a check: if the fine fit did not settle within its iterations, if the best pose
//      hypothesis had fewer than `min_inlier_fraction` of its points near the mesh, or if fewer
//      than that fraction lie within the inlier distance of the mesh at the end, the scan does
//      not show this part: FAILED_PRECONDITION, never a delta volume.
// Frames: T_mesh_scan maps scan points into the mesh frame (mm).
#pragma once

#include <span>
#include <string>
#include <utility>
#include <vector>

#include "common/cancel.h"
#include "common/status.h"
#include "registration/icp.h"
#include "spatial/closest_point_index.h"

namespace deltavol::registration {

struct RobustSettings {
  bool global = true;           // coarse alignment from any pose when no initial pose is given
  double voxel_mm = 0;          // > 0: register voxel centroids (the last iterations: final_points)
  size_t coarse_points = 2000;  // points per hypothesis (scored on all; its first
  int coarse_iterations = 15;   // coarse_iterations - 2 on an eighth of them)
  size_t max_points = 20000;    // subset for the fine iterations before the last ones
  int max_iterations = 60;
  int final_iterations = 1;  // with every point, or final_points of them (>= 1)
  // The last iterations' points: a strided subset of a larger scan (its pose error, reported
  // as translation / rotation stddev, stays far below the noise); 0 = every point.
  size_t final_points = 200000;
  double tolerance_mm = 1e-4;     // stop when an iteration moves points (RMS, along normals) less
  double tukey_c = 4.685;         // Tukey constant, in robust sigmas
  double min_sigma_mm = 0.005;    // floor of the robust scale
  double inlier_distance_mm = 0;  // 0 = max(3 x robust sigma, 0.05 mm)
  double min_inlier_fraction = 0.6;
  double turn_step_deg = 0.5;  // step of the free-turn search (2b), 0 = off; [0, 30]
  size_t turn_points = 1000;   // the points most sensitive to the turn that score it
};

struct RobustResult {
  RegistrationResult fit;  // T_mesh_scan, rms of inliers, iterations, converged, inliers
  double sigma_mm = 0;     // robust residual scale at the end (noise estimate)
  int hypothesis = -1;     // the winning coarse hypothesis, -1 if none was needed
  double hypothesis_score = 0;
  double runner_up_score = 0;  // second best distinct hypothesis (symmetry indicator)
  // Sensitivity of the fit: the pose covariance sigma^2 H^-1 of the final Gauss-Newton system,
  // as standard deviations of the translation (mm) and rotation (degrees) along their worst
  // directions, over the pose directions the surface constrains; `free_dofs` counts those it
  // constrains less than 1/500 as well as its best one (rotation scaled by the part's radius):
  // 1 for a cylinder's rotation about its axis, 3 for a sphere's rotations.
  double translation_stddev_mm = 0;
  double rotation_stddev_deg = 0;
  int free_dofs = 0;
  bool turn_searched = false;      // step 2b ran (one free direction, a turn)
  double turn_deg = 0;             // the turn it applied about the free axis, (-180, 180]
  bool rotation_searched = false;  // step 2c ran (three free turns about one centre)
  double rotation_deg = 0;  // the angle of the rotation it applied (0: none was clearly better)
  // Seconds per part, in order: global (the hypotheses), fine (the subset), turn_search (2b,
  // with the fit settled again), rotation_search (2c), final (every point, the inlier check and
  // the sensitivity).
  std::vector<std::pair<std::string, double>> timings_s;
};

// `has_initial`: use `initial` and skip the global search.
StatusOr<RobustResult> RegisterRobust(std::span<const Vec3> scan,
                                      const spatial::ClosestPointIndex& mesh,
                                      const RobustSettings& settings, bool has_initial,
                                      const Transform& initial = Transform::Identity(),
                                      const CancelToken* cancel = nullptr);

}  // namespace deltavol::registration
