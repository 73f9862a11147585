// Steep walls from the scan alone (segmentation/wall_share.h), against shapes whose walls are
// known: a height field with gentle slopes has none, a cone's walls count only above the angle,
// a vertical-walled pocket's wall points all count and its floor only along the rim.
#include "segmentation/wall_share.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

namespace deltavol {
namespace {

using segmentation::SteepPointShare;

struct Damaged {
  std::vector<Vec3> projections;  // on the CAD plane z = 0
  std::vector<double> depths;
};

// A pocket of radius r0 in the plane z = 0 on a 0.1 mm grid: floor at `depth`, walls of slope
// `wall_deg` (90: vertical, sampled in angle and depth every 0.1 mm) from the rim down.
Damaged Pocket(double r0, double depth, double wall_deg, size_t* wall_points = nullptr,
               size_t* rim_floor = nullptr, double rim_band = 0) {
  Damaged d;
  const double run = wall_deg < 90 ? depth / std::tan(wall_deg * M_PI / 180) : 0;
  size_t walls = 0, rim = 0;
  for (double x = -r0; x <= r0; x += 0.1) {
    for (double y = -r0; y <= r0; y += 0.1) {
      const double r = std::hypot(x, y);
      if (r >= r0) continue;
      const double z = r <= r0 - run ? depth : (r0 - r) * std::tan(wall_deg * M_PI / 180);
      if (z < 0.05) continue;  // above the damage threshold
      d.projections.emplace_back(x, y, 0);
      d.depths.push_back(z);
      if (r > r0 - rim_band) ++rim;
    }
  }
  if (wall_deg >= 90) {
    const int around = static_cast<int>(2 * M_PI * r0 / 0.1);
    for (int k = 0; k < around; ++k) {
      const double phi = 2 * M_PI * k / around;
      for (double z = 0.1; z < depth; z += 0.1) {
        d.projections.emplace_back(r0 * std::cos(phi), r0 * std::sin(phi), 0);
        d.depths.push_back(z);
        ++walls;
      }
    }
  }
  if (wall_points) *wall_points = walls;
  if (rim_floor) *rim_floor = rim;
  return d;
}

TEST(SteepPointShare, GentleHeightFieldHasNoWalls) {
  // A spherical cap dent 1 mm deep, 5 mm in radius: 23 degrees at its rim.
  Damaged d;
  const double rho = (25.0 + 1.0) / 2;
  for (double x = -5; x <= 5; x += 0.1) {
    for (double y = -5; y <= 5; y += 0.1) {
      const double r2 = x * x + y * y;
      if (r2 >= 25) continue;
      d.projections.emplace_back(x, y, 0);
      d.depths.push_back(std::sqrt(rho * rho - r2) - (rho - 1));
    }
  }
  EXPECT_EQ(SteepPointShare(d.projections, d.depths, 0.3, 75, 0.02), 0.0);
}

TEST(SteepPointShare, ConeWallsCountOnlyAboveTheAngle) {
  // Walls of 60 degrees span at most sqrt(2) x 0.3 x tan 60 = 0.73 mm over a cell (the limit
  // at 75 degrees is sqrt(3) x 0.3 x tan 75 = 1.94 mm): none. At 88 degrees they do.
  const Damaged sixty = Pocket(5, 4, 60);
  EXPECT_EQ(SteepPointShare(sixty.projections, sixty.depths, 0.3, 75, 0.02), 0.0);
  const Damaged steep = Pocket(5, 4, 88);
  EXPECT_GT(SteepPointShare(steep.projections, steep.depths, 0.3, 75, 0.02), 0.0);
  // The same walls are not steep for a limit of 89 degrees (sqrt(3) x 0.3 x tan 89 = 29.8 mm,
  // more than the pocket's depth).
  EXPECT_EQ(SteepPointShare(steep.projections, steep.depths, 0.3, 89, 0.02), 0.0);
}

TEST(SteepPointShare, VerticalPocketCountsItsWallAndTheFloorAlongTheRim) {
  const double cell = 0.3;
  size_t walls = 0, rim = 0;
  // The floor points that can share a cell with the rim lie within a cell's diagonal of it.
  const Damaged d = Pocket(5, 4, 90, &walls, &rim, std::sqrt(3.0) * cell);
  const double share = SteepPointShare(d.projections, d.depths, cell, 75, 0.02);
  const double all = static_cast<double>(d.depths.size());
  EXPECT_GE(share, walls / all);
  EXPECT_LE(share, (walls + rim) / all);
  EXPECT_GT(walls / all, 0.5);  // 314 x 39 wall points, 7.8k on the floor
}

TEST(SteepPointShare, IndependentOfOrderAndSkipsBadInput) {
  Damaged d = Pocket(5, 4, 90);
  const double share = SteepPointShare(d.projections, d.depths, 0.3, 75, 0.02);
  std::vector<size_t> order(d.depths.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::shuffle(order.begin(), order.end(), std::mt19937(3));
  Damaged shuffled;
  for (size_t i : order) {
    shuffled.projections.push_back(d.projections[i]);
    shuffled.depths.push_back(d.depths[i]);
  }
  EXPECT_EQ(SteepPointShare(shuffled.projections, shuffled.depths, 0.3, 75, 0.02), share);
  // NaN points are left out (the share is of the others).
  shuffled.projections.emplace_back(std::nan(""), 0, 0);
  shuffled.depths.push_back(4);
  shuffled.projections.emplace_back(0, 0, 0);
  shuffled.depths.push_back(std::numeric_limits<double>::quiet_NaN());
  EXPECT_EQ(SteepPointShare(shuffled.projections, shuffled.depths, 0.3, 75, 0.02), share);
  EXPECT_EQ(SteepPointShare({}, {}, 0.3, 75, 0.02), 0.0);
  EXPECT_EQ(SteepPointShare(d.projections, d.depths, 0, 75, 0.02), 0.0);
  EXPECT_EQ(SteepPointShare(d.projections, d.depths, -1, 75, 0.02), 0.0);
}

}  // namespace
}  // namespace deltavol
