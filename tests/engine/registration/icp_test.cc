#include "registration/icp.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <random>

#include "preprocess/mesh_sampling.h"
#include "support/poses.h"
#include "support/shapes.h"

namespace deltavol {
namespace {

using registration::Transform;

Transform Pose(double angle_deg, const Vec3& axis, const Vec3& t) {
  Transform T = Transform::Identity();
  T.topLeftCorner<3, 3>() =
      Eigen::AngleAxisd(angle_deg * M_PI / 180, axis.normalized()).toRotationMatrix();
  T.topRightCorner<3, 1>() = t;
  return T;
}

TEST(RigidFit, ExactOnNoiselessPairs) {
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> u(-10, 10);
  std::vector<Vec3> src(50), dst(50);
  const Transform T = Pose(37, Vec3(1, 2, 3), Vec3(4, -5, 6));
  for (size_t i = 0; i < src.size(); ++i) {
    src[i] = Vec3(u(rng), u(rng), u(rng));
    dst[i] = T.topLeftCorner<3, 3>() * src[i] + T.topRightCorner<3, 1>();
  }
  EXPECT_LT((registration::RigidFit(src, dst) - T).norm(), 1e-10);
}

class IcpTest : public ::testing::TestWithParam<registration::IcpSettings::Target> {};

TEST_P(IcpTest, RecoversASmallPoseOfAnAsymmetricPart) {
  // An L-shaped part (two boxes): no symmetry, so the pose is unique.
  const TriangleMesh part = testing::Merge(testing::Box(Vec3(0, 0, 0), Vec3(40, 20, 8)),
                                           testing::Box(Vec3(0, 0, 8), Vec3(8, 20, 30)));
  auto index = std::move(spatial::ClosestPointIndex::Build(part)).value();
  std::mt19937 rng(2);
  std::normal_distribution<double> noise(0, 0.02);
  std::vector<Vec3> cad = preprocess::SampleSurface(part, 20000, 3);
  for (Vec3& p : cad) p += Vec3(noise(rng), noise(rng), noise(rng));
  const Transform scan_from_cad = Pose(6, Vec3(0.3, 1, -0.2), Vec3(1.5, -2, 1));
  const std::vector<Vec3> scan = registration::TransformPoints(scan_from_cad, cad);
  registration::IcpSettings s;
  s.target = GetParam();
  auto r = registration::RegisterIcp(scan, *index, s);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_TRUE(r->converged);
  // The paper's sampled target adds its sampling error (about half the sample spacing, here
  // ~0.2 mm) to both the pose and the residual.
  const bool surface = GetParam() == registration::IcpSettings::Target::kMeshSurface;
  EXPECT_LT(testing::MeanDisplacement(r->T_mesh_scan, scan_from_cad.inverse(), scan),
            surface ? 0.01 : 0.05);
  EXPECT_GT(r->inlier_fraction, 0.9);
  EXPECT_LT(r->rms_mm, surface ? 0.05 : 0.15);
}

INSTANTIATE_TEST_SUITE_P(Targets, IcpTest,
                         ::testing::Values(registration::IcpSettings::Target::kMeshSurface,
                                           registration::IcpSettings::Target::kMeshSamples));

TEST(Icp, SameResultWithOneAndManyThreadsAndBadSettings) {
  const TriangleMesh part = testing::Merge(testing::Box(Vec3(0, 0, 0), Vec3(40, 20, 8)),
                                           testing::Box(Vec3(0, 0, 8), Vec3(8, 20, 30)));
  auto index = std::move(spatial::ClosestPointIndex::Build(part)).value();
  const auto scan = registration::TransformPoints(Pose(3, Vec3(1, 0, 0), Vec3(0.5, 0, 0)),
                                                  preprocess::SampleSurface(part, 5000, 4));
  registration::RegistrationResult a, b;
  testing::WithThreads(1, [&] { a = *registration::RegisterIcp(scan, *index, {}); });
  testing::WithThreads(4, [&] { b = *registration::RegisterIcp(scan, *index, {}); });
  EXPECT_EQ(a.T_mesh_scan, b.T_mesh_scan);
  EXPECT_EQ(a.iterations, b.iterations);
  registration::IcpSettings bad;
  bad.trim_fraction = 0;
  EXPECT_EQ(registration::RegisterIcp(scan, *index, bad).status().code(),
            StatusCode::kInvalidArgument);
  EXPECT_FALSE(registration::RegisterIcp(std::vector<Vec3>{Vec3(0, 0, 0)}, *index, {}).ok());
  CancelToken cancel;
  cancel.Cancel();
  EXPECT_EQ(
      registration::RegisterIcp(scan, *index, {}, Transform::Identity(), &cancel).status().code(),
      StatusCode::kCancelled);
}

}  // namespace
}  // namespace deltavol
