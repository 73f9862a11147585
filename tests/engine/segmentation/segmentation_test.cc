// Damaged points and their regions (segmentation/segmentation.h): the point clusters of the
// hysteresis drop isolated noise dips and keep a dent and a lone point too deep for noise.
#include "segmentation/segmentation.h"

#include <gtest/gtest.h>

#include <algorithm>

#include "mesh/refine.h"
#include "support/shapes.h"

namespace deltavol {
namespace {

TEST(Segmentation, PointClustersDropNoiseDipsButKeepDamage) {
  auto fine = mesh::RefineLongEdges(testing::Box(Vec3(0, 0, 0), Vec3(40, 40, 5)), 1.0);
  ASSERT_TRUE(fine.ok());
  auto index = std::move(spatial::ClosestPointIndex::Build(*fine)).value();
  // The top face on a 0.1 mm grid: a 1.4 mm square dent 0.5 mm deep (225 points), 30 single
  // points 0.15 mm deep, 4 mm apart (noise dips: past the high threshold of 0.1 mm, not past
  // twice it), and one lone point 0.5 mm deep.
  std::vector<Vec3> pts;
  int dips = 0;
  for (int j = 0; j <= 300; ++j) {
    for (int i = 0; i <= 300; ++i) {
      const double x = 5 + 0.1 * i, y = 5 + 0.1 * j;
      double z = 5;
      if (i >= 100 && i < 115 && j >= 100 && j < 115) z -= 0.5;
      const bool dip = i % 40 == 20 && j % 40 == 20 && dips < 30 && (i > 150 || j > 150);
      if (dip) z -= 0.15, ++dips;
      if (i == 280 && j == 30) z -= 0.5;
      pts.emplace_back(x, y, z);
    }
  }
  ASSERT_EQ(dips, 30);
  segmentation::DamageSettings s;
  s.threshold_mm = 0.1;  // high 0.1 mm, low 0.05 mm
  auto plain = segmentation::Segment(*index, pts, s, nullptr, segmentation::Side::kMissing, nullptr,
                                     /*spacing_mm=*/0);
  auto clustered = segmentation::Segment(*index, pts, s, nullptr, segmentation::Side::kMissing,
                                         nullptr, /*spacing_mm=*/0.1);
  ASSERT_TRUE(plain.ok() && clustered.ok());
  // Without the clusters every dip is a damaged point (regions of one, reported as ignored).
  EXPECT_EQ(plain->damaged_points, 225u + 30u + 1u);
  EXPECT_EQ(plain->noise_points, 0u);
  EXPECT_GE(plain->ignored.size(), 30u);
  // With them: the dips are noise, the dent is the one region, the lone deep point stays damage
  // (a region of one point, ignored as too small).
  EXPECT_EQ(clustered->noise_points, 30u);
  EXPECT_EQ(clustered->damaged_points, 226u);
  ASSERT_EQ(clustered->regions.size(), 1u);
  EXPECT_EQ(clustered->regions[0].damaged_points, 225u);
  ASSERT_EQ(clustered->ignored.size(), 1u);
  EXPECT_EQ(clustered->ignored[0].damaged_points, 1u);
  // A bad setting is an error.
  s.cluster_spacings = -1;
  EXPECT_EQ(
      segmentation::Segment(*index, pts, s, nullptr, segmentation::Side::kMissing, nullptr, 0.1)
          .status()
          .code(),
      StatusCode::kInvalidArgument);
}

// Two square dents 20 mm apart and a square bump on the top face of a box, on a 0.1 mm grid with
// no noise: with a fixed threshold the damaged points are exactly the dents' (counted here),
// the dents are two regions, the bump is the excess side's one region; the same on 1 thread and
// on many. A zero floor of the automatic thresholds is refused (as Submit refuses it).
TEST(Segmentation, TwoDentsAreTwoRegionsAndABumpIsExcessOnAnyThreadCount) {
  auto fine = mesh::RefineLongEdges(testing::Box(Vec3(0, 0, 0), Vec3(40, 40, 5)), 1.0);
  ASSERT_TRUE(fine.ok());
  auto index = std::move(spatial::ClosestPointIndex::Build(*fine)).value();
  std::vector<Vec3> pts;
  uint64_t dent_points[2] = {0, 0}, bump_points = 0;
  for (int j = 0; j <= 300; ++j) {
    for (int i = 0; i <= 300; ++i) {
      double z = 5;
      const bool in_y = j >= 140 && j < 160;
      if (in_y && i >= 20 && i < 40) z -= 0.4, ++dent_points[0];    // x in [7, 9)
      if (in_y && i >= 220 && i < 240) z -= 0.3, ++dent_points[1];  // x in [27, 29)
      if (j >= 20 && j < 35 && i >= 120 && i < 135) z += 0.3, ++bump_points;
      pts.emplace_back(5 + 0.1 * i, 5 + 0.1 * j, z);
    }
  }
  segmentation::DamageSettings s;
  s.threshold_mm = 0.1;
  std::vector<segmentation::SegmentationResult> runs;
  for (int threads : {1, 4}) {
    testing::WithThreads(threads, [&] {
      auto r = segmentation::Segment(*index, pts, s, nullptr, segmentation::Side::kMissing, nullptr,
                                     0.1);
      ASSERT_TRUE(r.ok()) << r.status().ToString();
      runs.push_back(std::move(*r));
    });
  }
  ASSERT_EQ(runs.size(), 2u);
  const auto& r = runs[0];
  EXPECT_EQ(r.damaged_points, dent_points[0] + dent_points[1]);
  EXPECT_EQ(r.excess_points, bump_points);
  ASSERT_EQ(r.regions.size(), 2u);
  uint64_t got[2] = {r.regions[0].damaged_points, r.regions[1].damaged_points};
  std::sort(got, got + 2);
  uint64_t want[2] = {dent_points[0], dent_points[1]};
  std::sort(want, want + 2);
  EXPECT_EQ(got[0], want[0]);
  EXPECT_EQ(got[1], want[1]);
  for (size_t k = 0; k < 2; ++k) {
    EXPECT_EQ(runs[1].regions[k].faces, r.regions[k].faces);
    EXPECT_EQ(runs[1].regions[k].points, r.regions[k].points);
  }
  auto bump =
      segmentation::Segment(*index, pts, s, nullptr, segmentation::Side::kExcess, nullptr, 0.1);
  ASSERT_TRUE(bump.ok());
  ASSERT_EQ(bump->regions.size(), 1u);
  EXPECT_EQ(bump->regions[0].damaged_points, bump_points);
  s.threshold_mm = 0;
  s.min_threshold_mm = 0;
  EXPECT_EQ(
      segmentation::Segment(*index, pts, s, nullptr, segmentation::Side::kMissing, nullptr, 0.1)
          .status()
          .code(),
      StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace deltavol
