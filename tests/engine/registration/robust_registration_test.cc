#include "registration/robust_registration.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <limits>
#include <random>

#include "mesh/weld.h"
#include "pipeline/pipeline.h"
#include "preprocess/mesh_sampling.h"
#include "support/poses.h"
#include "support/shapes.h"
#include "synth/synth.h"

namespace deltavol {
namespace {

using registration::Transform;

TriangleMesh LPart() {
  return testing::Merge(testing::Box(Vec3(0, 0, 0), Vec3(40, 20, 8)),
                        testing::Box(Vec3(0, 0, 8), Vec3(8, 20, 30)));
}

Transform RandomPose(std::mt19937& rng, double angle_deg, double translation) {
  std::normal_distribution<double> g(0, 1);
  Transform T = Transform::Identity();
  T.topLeftCorner<3, 3>() =
      Eigen::AngleAxisd(angle_deg * M_PI / 180, Vec3(g(rng), g(rng), g(rng)).normalized())
          .toRotationMatrix();
  T.topRightCorner<3, 1>() = translation * Vec3(g(rng), g(rng), g(rng)).normalized();
  return T;
}

TEST(RobustRegistration, AnyPoseOfAnAsymmetricPartWithNoiseAndOutliers) {
  const TriangleMesh part = LPart();
  auto index = std::move(spatial::ClosestPointIndex::Build(part)).value();
  std::mt19937 rng(5);
  std::normal_distribution<double> noise(0, 0.02);
  std::uniform_real_distribution<double> u(-10, 50);
  std::vector<Vec3> cad = preprocess::SampleSurface(part, 30000, 2);
  for (Vec3& p : cad) p += Vec3(noise(rng), noise(rng), noise(rng));
  for (int i = 0; i < 900; ++i) cad.emplace_back(u(rng), u(rng), u(rng));  // 3 % outliers
  for (double angle : {30.0, 120.0, 179.0}) {
    const Transform scan_from_cad = RandomPose(rng, angle, 1000);
    const auto scan = registration::TransformPoints(scan_from_cad, cad);
    auto r = registration::RegisterRobust(scan, *index, {}, /*has_initial=*/false);
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    EXPECT_LT(testing::MeanDisplacement(r->fit.T_mesh_scan, scan_from_cad.inverse(), scan), 0.01)
        << "angle " << angle;
    EXPECT_NEAR(r->sigma_mm, 0.02, 0.01);  // the noise estimate
    EXPECT_GT(r->fit.inlier_fraction, 0.9);
  }
}

TEST(RobustRegistration, AScanOfAnotherPartIsRefused) {
  auto index = std::move(spatial::ClosestPointIndex::Build(LPart())).value();
  const auto other = preprocess::SampleSurface(testing::IcoSphere(Vec3(5, 5, 5), 15, 3), 5000, 1);
  auto r = registration::RegisterRobust(other, *index, {}, false);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_THAT(r.status().message(), ::testing::HasSubstr("does not match this part"));
}

// A scan of another part that the final inlier check alone let through: the fit's own sigma
// grows with the mismatch, and so does the inlier distance (a flange's mesh with a block's scan:
// sigma 0.58 mm, 67 % "inliers", a delta of 0 and an excess of 10 000 mm^3; here a hub's mesh
// with a ring's scan: sigma 0.44 mm, 61 %). An unsettled fine fit, or a best pose hypothesis with
// too few points near the mesh, refuses it. (A block's scan inside a disc of the same thickness
// is still accepted: its faces lie on the disc's, as a partial scan of a deeply damaged disc
// would.)
TEST(RobustRegistration, AMismatchTheFitsOwnSigmaHidesIsRefused) {
  const TriangleMesh hub =
      testing::Merge(testing::Cylinder(30, 8, 96, 4), testing::Cylinder(10, 25, 48, 8));
  const TriangleMesh ring = testing::Torus(15, 4, 48, 16);
  const TriangleMesh ball = testing::IcoSphere(Vec3(0, 0, 0), 15, 3);
  const std::vector<std::pair<const TriangleMesh*, const TriangleMesh*>> pairs = {
      {&hub, &ring}, {&ring, &hub}, {&hub, &ball}, {&ball, &ring}};
  for (size_t k = 0; k < pairs.size(); ++k) {
    auto index = std::move(spatial::ClosestPointIndex::Build(*pairs[k].first)).value();
    const auto other = preprocess::SampleSurface(*pairs[k].second, 20000, 3);
    auto r = registration::RegisterRobust(other, *index, {}, false);
    ASSERT_FALSE(r.ok()) << "pair " << k << ": inliers " << r->fit.inlier_fraction << " sigma "
                         << r->sigma_mm;
    EXPECT_EQ(r.status().code(), StatusCode::kFailedPrecondition) << "pair " << k;
    EXPECT_THAT(r.status().message(), ::testing::HasSubstr("does not match this part"));
  }
}

TEST(RobustRegistration, SameResultWithOneAndManyThreads) {
  auto index = std::move(spatial::ClosestPointIndex::Build(LPart())).value();
  std::mt19937 rng(1);
  const auto scan = registration::TransformPoints(RandomPose(rng, 90, 100),
                                                  preprocess::SampleSurface(LPart(), 8000, 3));
  registration::RobustResult a, b;
  testing::WithThreads(1, [&] { a = *registration::RegisterRobust(scan, *index, {}, false); });
  testing::WithThreads(4, [&] { b = *registration::RegisterRobust(scan, *index, {}, false); });
  EXPECT_EQ(a.fit.T_mesh_scan, b.fit.T_mesh_scan);
  EXPECT_EQ(a.hypothesis, b.hypothesis);
}

// The last pass on a strided subset (final_points) lands where the pass over every point does,
// far closer than the noise, and says how many points it used.
TEST(RobustRegistration, TheLastPassOnASubsetAgreesWithEveryPoint) {
  auto index = std::move(spatial::ClosestPointIndex::Build(LPart())).value();
  std::mt19937 rng(9);
  std::normal_distribution<double> noise(0, 0.02);
  std::vector<Vec3> cad = preprocess::SampleSurface(LPart(), 100000, 4);
  for (Vec3& p : cad) p += Vec3(noise(rng), noise(rng), noise(rng));
  const Transform scan_from_cad = RandomPose(rng, 60, 50);
  const auto scan = registration::TransformPoints(scan_from_cad, cad);
  registration::RobustSettings every, subset;
  every.final_points = 0;
  subset.final_points = 10000;
  auto a = registration::RegisterRobust(scan, *index, every, false);
  auto b = registration::RegisterRobust(scan, *index, subset, false);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(a->fit.points_used, scan.size());
  EXPECT_EQ(b->fit.points_used, 10000u);
  EXPECT_LT(testing::MeanDisplacement(a->fit.T_mesh_scan, b->fit.T_mesh_scan, scan),
            1e-3);  // noise / 20
  EXPECT_LT(testing::MeanDisplacement(b->fit.T_mesh_scan, scan_from_cad.inverse(), scan), 2e-3);
  // The subset's reported pose error is the larger (fewer points) and still far below the noise.
  EXPECT_GT(b->translation_stddev_mm, a->translation_stddev_mm);
  EXPECT_LT(b->translation_stddev_mm, 2e-3);  // noise / 10
  EXPECT_NEAR(b->fit.inlier_fraction, a->fit.inlier_fraction, 0.01);
}

// Dented parts from a random pose of 90-180 degrees and up to 1 m: the delta volume, and its
// place in the scan frame, are right whichever of the part's equivalent poses registration picks.
class AnyPose : public ::testing::TestWithParam<synth::Part> {};

TEST_P(AnyPose, DeltaVolumeWithinOnePercent) {
  synth::SynthSettings s;
  s.part = GetParam();
  s.size_mm = 36;
  s.max_edge_mm = 0.5;
  s.spacing_mm = 0.22;
  s.max_angle_deg = 180;
  s.max_translation_mm = 1000;
  s.seed = 21;
  auto c = synth::Generate(s);
  ASSERT_TRUE(c.ok());
  pipeline::PipelineSettings settings;
  settings.output_frame = pipeline::PipelineSettings::OutputFrame::kScan;
  auto r = pipeline::Run(mesh::WeldMesh(c->ref)->mesh, c->scan, settings);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_EQ(r->regions.size(), 1u);
  EXPECT_NEAR(r->total_volume_mm3, c->dents[0].volume_vs_ref_mm3,
              0.01 * c->dents[0].volume_vs_ref_mm3);
  EXPECT_LT(r->registration.rms_mm, 0.03);
  // In the scan frame the region is where the dent really is, whichever equivalent pose was
  // chosen: the true dent centre mapped with the true pose.
  const auto& d = c->dents[0];
  const Vec3 cad = d.center - d.normal * (d.radius - d.depth);
  const Eigen::Matrix4d scan_from_cad = c->T_mesh_scan.inverse();
  const Vec3 truth =
      scan_from_cad.topLeftCorner<3, 3>() * cad + scan_from_cad.topRightCorner<3, 1>();
  EXPECT_LT((r->regions[0].volume.centroid - truth).norm(), 1.0);
  // The pose itself, up to the part's symmetry, within 0.01 mm (mean point displacement).
  const Transform& T = r->registration.T_mesh_scan;
  if (GetParam() == synth::Part::kSphere) {
    // Any rotation about the centre (the CAD origin) is equivalent: the centre must map home.
    const Vec3 centre_scan = scan_from_cad.topRightCorner<3, 1>();
    EXPECT_LT((T.topLeftCorner<3, 3>() * centre_scan + T.topRightCorner<3, 1>()).norm(), 0.01);
  } else {
    // A box with three different sides: identity and the three half turns about its axes.
    const Vec3 centre = 0.5 * Vec3(s.size_mm, 0.8 * s.size_mm, 0.6 * s.size_mm);
    double best = std::numeric_limits<double>::infinity();
    for (int k = -1; k < 3; ++k) {
      Transform S = Transform::Identity();
      if (k >= 0) {
        S.topLeftCorner<3, 3>() = Eigen::AngleAxisd(M_PI, Vec3::Unit(k)).toRotationMatrix();
        S.topRightCorner<3, 1>() = centre - S.topLeftCorner<3, 3>() * centre;
      }
      best = std::min(best, testing::MeanDisplacement(T, S * c->T_mesh_scan, c->scan.points));
    }
    EXPECT_LT(best, 0.01);
  }
}

TEST(RobustRegistration, SensitivityCountsTheDirectionsASymmetricPartLeavesFree) {
  const struct {
    TriangleMesh mesh;
    int free;
  } cases[] = {{LPart(), 0},
               {testing::Cylinder(15, 40, 128, 8), 1},
               {testing::IcoSphere(Vec3(0, 0, 0), 15, 4), 3}};
  std::mt19937 rng(2);
  std::normal_distribution<double> noise(0, 0.02);
  for (const auto& c : cases) {
    auto index = std::move(spatial::ClosestPointIndex::Build(c.mesh)).value();
    auto pts = preprocess::SampleSurface(c.mesh, 20000, 4);
    for (Vec3& p : pts) p += Vec3(noise(rng), noise(rng), noise(rng));
    auto r = registration::RegisterRobust(pts, *index, {}, /*has_initial=*/true);
    ASSERT_TRUE(r.ok());
    EXPECT_EQ(r->free_dofs, c.free);
    EXPECT_GT(r->translation_stddev_mm, 0);
    EXPECT_LT(r->translation_stddev_mm, 0.01);  // 20k points at 0.02 mm noise
  }
}

// A part of revolution whose flange is coarsely and irregularly faceted (as CAD exports turn
// out): only the flange's facets fix the rotation about the axis, their mismatch is a few noise
// sigmas, and a robust fit that starts a few degrees off treats the flange as damage and stops
// there. The pose must come out right, from a given pose and from the global search.
TEST(RobustRegistration, FacetsOfAFlangeFixTheTurnAboutTheAxis) {
  TriangleMesh flange = testing::Cylinder(18, 3, 36, 1);
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> jitter(-0.3, 0.3);
  for (int s = 0; s < 36; ++s) {
    const double a = 2 * M_PI * (s + jitter(rng)) / 36;
    for (int ring = 0; ring < 2; ++ring) {
      Vec3& v = flange.vertices[ring * 36 + s];
      v = Vec3(18 * std::cos(a), 18 * std::sin(a), v.z());
    }
  }
  for (Vec3& v : flange.vertices) v.z() += 30;
  const TriangleMesh part = testing::Merge(testing::Cylinder(10, 30, 256, 8), flange);
  auto index = std::move(spatial::ClosestPointIndex::Build(part)).value();
  std::normal_distribution<double> noise(0, 0.02);
  std::vector<Vec3> cad = preprocess::SampleSurface(part, 40000, 6);
  for (Vec3& p : cad) p += Vec3(noise(rng), noise(rng), noise(rng));
  for (double turn_deg : {4.0, 10.0, -17.0}) {
    Transform scan_from_cad = Transform::Identity();
    scan_from_cad.topLeftCorner<3, 3>() =
        Eigen::AngleAxisd(turn_deg * M_PI / 180, Vec3(0, 0, 1)).toRotationMatrix();
    scan_from_cad.topRightCorner<3, 1>() = Vec3(0.3, -0.2, 0.1);
    const auto scan = registration::TransformPoints(scan_from_cad, cad);
    for (bool given : {true, false}) {
      auto r = registration::RegisterRobust(scan, *index, {}, given);
      ASSERT_TRUE(r.ok()) << r.status().ToString();
      EXPECT_TRUE(r->turn_searched);
      // The flange's rim moves by 18 mm x the turn error: within 0.03 mm is 0.1 degrees (the
      // wrong facet is 10 degrees off).
      EXPECT_LT(testing::MeanDisplacement(r->fit.T_mesh_scan * scan_from_cad, Transform::Identity(),
                                          flange.vertices),
                0.03)
          << "turn " << turn_deg << (given ? " from the given pose" : " from the global search");
      if (turn_deg < 0) {  // the turns are scored in parallel: the same pose with 1 thread
        registration::RobustResult one;
        testing::WithThreads(1,
                             [&] { one = *registration::RegisterRobust(scan, *index, {}, given); });
        EXPECT_EQ(one.fit.T_mesh_scan, r->fit.T_mesh_scan);
        EXPECT_EQ(one.turn_deg, r->turn_deg);
      }
    }
  }
}

// A coarse polyhedral sphere (a 320-face icosphere, its facets up to 0.8 mm inside the sphere at
// 20 mm): its three turns are free to Gauss-Newton, but only poses that put facets on facets fit
// to the noise. A fit that starts tens of degrees off settles where facets cross (sigma 3 x the
// noise); the rotation search (2c) finds a fitting pose, from a given pose and from the global
// search, with 1 thread as with many.
TEST(RobustRegistration, FacetsOfACoarseSphereFixItsRotation) {
  const TriangleMesh part = testing::IcoSphere(Vec3(1, 2, 3), 20, 2);
  ASSERT_EQ(part.faces.size(), 320u);
  auto index = std::move(spatial::ClosestPointIndex::Build(part)).value();
  std::mt19937 rng(17);
  std::normal_distribution<double> noise(0, 0.02);
  std::vector<Vec3> cad = preprocess::SampleSurface(part, 40000, 3);
  for (Vec3& p : cad) p += Vec3(noise(rng), noise(rng), noise(rng));
  for (double angle : {37.0, 110.0}) {
    Transform scan_from_cad = RandomPose(rng, angle, 5);
    const auto scan = registration::TransformPoints(scan_from_cad, cad);
    for (bool given : {true, false}) {
      // Given: the true pose turned by `angle` about the centre.
      Transform off = Transform::Identity();
      off.topLeftCorner<3, 3>() =
          Eigen::AngleAxisd(angle * M_PI / 180, Vec3(0.3, -0.5, 0.8).normalized())
              .toRotationMatrix();
      off.topRightCorner<3, 1>() = Vec3(1, 2, 3) - off.topLeftCorner<3, 3>() * Vec3(1, 2, 3);
      const Transform initial =
          given ? Transform(off * scan_from_cad.inverse()) : Transform::Identity();
      registration::RobustSettings none;
      none.turn_step_deg = 0;
      auto with = registration::RegisterRobust(scan, *index, {}, given, initial);
      auto truth = registration::RegisterRobust(scan, *index, none, true, scan_from_cad.inverse());
      auto without = registration::RegisterRobust(scan, *index, none, given, initial);
      ASSERT_TRUE(with.ok() && truth.ok()) << with.status().ToString();
      EXPECT_TRUE(with->rotation_searched);
      // As tight as the fit from the true pose (facets on facets), up to the noise of the fit.
      EXPECT_LT(with->sigma_mm, 1.05 * truth->sigma_mm) << angle << (given ? " given" : " global");
      EXPECT_LT(with->fit.rms_mm, 1.05 * truth->fit.rms_mm);
      // Without the search the fit stops where facets cross, or does not settle at all.
      if (given && without.ok()) {
        EXPECT_GT(without->sigma_mm, 2 * truth->sigma_mm) << angle << ": the case needs the search";
      }
      if (angle > 100) {
        registration::RobustResult one;
        testing::WithThreads(
            1, [&] { one = *registration::RegisterRobust(scan, *index, {}, given, initial); });
        EXPECT_EQ(one.fit.T_mesh_scan, with->fit.T_mesh_scan);
      }
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Parts, AnyPose, ::testing::Values(synth::Part::kSphere, synth::Part::kBox),
                         [](const auto& info) { return std::string(synth::PartName(info.param)); });

}  // namespace
}  // namespace deltavol
