// Rigid registration of the scan to the mesh: ICP with the SVD point-to-point step of the paper
// (Sec. 4.1, Eq. 1: minimise 1/N sum |x_i - R p_i - t|^2 over correspondences).
//
// Frames: the result's T_mesh_scan maps scan points into the mesh (CAD) frame:
//   p_mesh = T_mesh_scan * p_scan  (4x4 homogeneous, rotation + translation, mm).
// The interface is open for the robust, any-pose registration of a later stage: it
// takes an initial transform and reports an error estimate.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <span>

#include "common/cancel.h"
#include "common/geometry.h"
#include "common/status.h"
#include "spatial/closest_point_index.h"

namespace deltavol::registration {

using Transform = Eigen::Matrix4d;

struct IcpSettings {
  // Correspondence target. kMeshSamples: the paper's P_sampling, `samples` points sampled on the
  // mesh (nearest neighbour in a k-d tree). kMeshSurface: the closest point on the mesh itself
  // through the BVH (no sampling error; default).
  enum class Target { kMeshSurface, kMeshSamples };
  Target target = Target::kMeshSurface;
  size_t samples = 100000;
  // Scan points used per iteration (evenly strided subset); 0 = all.
  size_t max_points = 20000;
  int max_iterations = 200;
  // Stop when the RMS changes by less than this fraction between iterations, or when an
  // iteration moves the scan by less than 1e-5 mm (translation) and 1e-7 rad (rotation).
  double relative_tolerance = 1e-6;
  // Fraction of correspondences kept each iteration, the closest ones (trimmed ICP): the damaged
  // area and remaining outliers disagree with the CAD model and must not pull the fit.
  double trim_fraction = 0.9;
};

struct RegistrationResult {
  Transform T_mesh_scan = Transform::Identity();
  double rms_mm = 0;  // RMS distance of the kept correspondences, last iteration
  int iterations = 0;
  bool converged = false;
  double inlier_fraction = 0;  // fraction of used points within 3 x rms of the target
  uint64_t points_used = 0;
};

// `scan` is in the scan frame. `initial` is a first guess of T_mesh_scan.
// INVALID_ARGUMENT for bad settings or fewer than 3 points; CANCELLED via `cancel`.
StatusOr<RegistrationResult> RegisterIcp(std::span<const Vec3> scan,
                                         const spatial::ClosestPointIndex& mesh,
                                         const IcpSettings& settings,
                                         const Transform& initial = Transform::Identity(),
                                         const CancelToken* cancel = nullptr);

// Applies T to points (parallel).
// OK if T is a proper rigid transform (orthonormal rotation with det +1, translation, last row
// 0 0 0 1, all finite); INVALID_ARGUMENT otherwise.
Status ValidateRigid(const Transform& T);

std::vector<Vec3> TransformPoints(const Transform& T, std::span<const Vec3> points);

// Best rigid transform (no scaling) taking src[i] to dst[i], least squares (Umeyama/Kabsch SVD).
Transform RigidFit(std::span<const Vec3> src, std::span<const Vec3> dst);

}  // namespace deltavol::registration
