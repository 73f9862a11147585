#include "registration/icp.h"

#include <tbb/parallel_for.h>

#include <Eigen/Geometry>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <memory>
#include <numeric>

#include "preprocess/mesh_sampling.h"
#include "spatial/point_kdtree.h"

namespace deltavol::registration {

Status ValidateRigid(const Transform& T) {
  const Eigen::Matrix3d R = T.topLeftCorner<3, 3>();
  if (!T.allFinite() || (R * R.transpose() - Eigen::Matrix3d::Identity()).norm() > 1e-6 ||
      R.determinant() < 0 || (T.row(3) - Eigen::RowVector4d(0, 0, 0, 1)).norm() > 1e-12) {
    return InvalidArgumentError("not a rigid transform (rotation + translation)");
  }
  return OkStatus();
}

std::vector<Vec3> TransformPoints(const Transform& T, std::span<const Vec3> points) {
  std::vector<Vec3> out(points.size());
  const Eigen::Matrix3d R = T.topLeftCorner<3, 3>();
  const Vec3 t = T.topRightCorner<3, 1>();
  tbb::parallel_for(size_t(0), points.size(), [&](size_t i) { out[i] = R * points[i] + t; });
  return out;
}

Transform RigidFit(std::span<const Vec3> src, std::span<const Vec3> dst) {
  Transform T = Transform::Identity();
  const size_t n = src.size();
  if (n < 3 || dst.size() != n) return T;
  Vec3 cs = Vec3::Zero(), cd = Vec3::Zero();
  for (size_t i = 0; i < n; ++i) {
    cs += src[i];
    cd += dst[i];
  }
  cs /= static_cast<double>(n);
  cd /= static_cast<double>(n);
  Eigen::Matrix3d H = Eigen::Matrix3d::Zero();
  for (size_t i = 0; i < n; ++i) H += (src[i] - cs) * (dst[i] - cd).transpose();
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(H, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d D = Eigen::Matrix3d::Identity();
  if ((svd.matrixV() * svd.matrixU().transpose()).determinant() < 0) D(2, 2) = -1;  // no reflection
  const Eigen::Matrix3d R = svd.matrixV() * D * svd.matrixU().transpose();
  T.topLeftCorner<3, 3>() = R;
  T.topRightCorner<3, 1>() = cd - R * cs;
  return T;
}

namespace {

// Each moved point's closest target (on the mesh, or among the mesh samples) and squared
// distance.
void Correspondences(const spatial::ClosestPointIndex& mesh, const spatial::PointKdTree* samples,
                     const std::vector<Vec3>& sample_points, const std::vector<Vec3>& moved,
                     std::vector<Vec3>* target, std::vector<double>* d2) {
  if (samples) {
    tbb::parallel_for(size_t(0), moved.size(), [&](size_t i) {
      const int32_t j = samples->Nearest(moved[i], &(*d2)[i]);
      (*target)[i] = sample_points[j];
    });
  } else {
    const auto hits = mesh.QueryBatch(moved);
    tbb::parallel_for(size_t(0), moved.size(), [&](size_t i) {
      (*target)[i] = hits[i].point;
      (*d2)[i] = hits[i].distance() * hits[i].distance();
    });
  }
}

// The closest trim_fraction of the pairs (at least 3; ties by index: deterministic), in index
// order, and their RMS distance.
struct Trimmed {
  std::vector<Vec3> a, b;
  double rms = 0;
};

Trimmed Trim(const std::vector<Vec3>& moved, const std::vector<Vec3>& target,
             const std::vector<double>& d2, double trim_fraction, std::vector<uint32_t>* order) {
  std::iota(order->begin(), order->end(), 0u);
  const size_t keep = std::max<size_t>(3, static_cast<size_t>(trim_fraction * moved.size()));
  std::nth_element(order->begin(), order->begin() + (keep - 1), order->end(),
                   [&](uint32_t a, uint32_t b) { return d2[a] != d2[b] ? d2[a] < d2[b] : a < b; });
  std::sort(order->begin(), order->begin() + keep);
  Trimmed t;
  t.a.resize(keep);
  t.b.resize(keep);
  double sum = 0;
  for (size_t k = 0; k < keep; ++k) {
    t.a[k] = moved[(*order)[k]];
    t.b[k] = target[(*order)[k]];
    sum += d2[(*order)[k]];
  }
  t.rms = std::sqrt(sum / static_cast<double>(keep));
  return t;
}

}  // namespace

StatusOr<RegistrationResult> RegisterIcp(std::span<const Vec3> scan,
                                         const spatial::ClosestPointIndex& mesh,
                                         const IcpSettings& s, const Transform& initial,
                                         const CancelToken* cancel) {
  if (s.max_iterations < 1) return InvalidArgumentError("registration max_iterations must be >= 1");
  if (!(s.trim_fraction > 0 && s.trim_fraction <= 1)) {
    return InvalidArgumentError("registration trim_fraction must be in (0, 1]");
  }
  if (scan.size() < 3) return InvalidArgumentError("registration needs at least 3 scan points");
  RegistrationResult r;
  r.T_mesh_scan = initial;

  // Evenly strided subset of the scan.
  const size_t stride =
      s.max_points == 0 ? 1 : std::max<size_t>(1, (scan.size() + s.max_points - 1) / s.max_points);
  std::vector<Vec3> src;
  for (size_t i = 0; i < scan.size(); i += stride) src.push_back(scan[i]);
  r.points_used = src.size();

  std::unique_ptr<spatial::PointKdTree> samples;
  std::vector<Vec3> sample_points;
  if (s.target == IcpSettings::Target::kMeshSamples) {
    sample_points = preprocess::SampleSurface(mesh.mesh(), s.samples, 1);
    if (sample_points.size() < 3) return InvalidArgumentError("mesh too small to sample");
    samples = std::make_unique<spatial::PointKdTree>(sample_points);
  }

  std::vector<Vec3> moved(src.size()), target(src.size());
  std::vector<double> d2(src.size());
  std::vector<uint32_t> order(src.size());
  double prev_rms = std::numeric_limits<double>::infinity();
  for (int it = 0; it < s.max_iterations; ++it) {
    if (cancel && cancel->cancelled()) return CancelledError("registration cancelled");
    const Eigen::Matrix3d R = r.T_mesh_scan.topLeftCorner<3, 3>();
    const Vec3 t = r.T_mesh_scan.topRightCorner<3, 1>();
    tbb::parallel_for(size_t(0), src.size(), [&](size_t i) { moved[i] = R * src[i] + t; });
    Correspondences(mesh, samples.get(), sample_points, moved, &target, &d2);
    const Trimmed pairs = Trim(moved, target, d2, s.trim_fraction, &order);
    const double rms = pairs.rms;
    r.rms_mm = rms;
    r.iterations = it + 1;
    const Transform step = RigidFit(pairs.a, pairs.b);
    r.T_mesh_scan = step * r.T_mesh_scan;
    const double angle = Eigen::AngleAxisd(Eigen::Matrix3d(step.topLeftCorner<3, 3>())).angle();
    const bool tiny_step = step.topRightCorner<3, 1>().norm() < 1e-5 && angle < 1e-7;
    if (tiny_step || std::abs(prev_rms - rms) <= s.relative_tolerance * std::max(rms, 1e-12)) {
      r.converged = true;
      break;
    }
    prev_rms = rms;
  }
  // Inlier fraction with the final transform.
  const auto final_points = TransformPoints(r.T_mesh_scan, src);
  const auto hits = mesh.QueryBatch(final_points);
  size_t inliers = 0;
  const double cut = 3 * std::max(r.rms_mm, 1e-6);
  for (const auto& h : hits) inliers += h.found() && h.distance() <= cut;
  r.inlier_fraction = static_cast<double>(inliers) / static_cast<double>(hits.size());
  return r;
}

}  // namespace deltavol::registration
