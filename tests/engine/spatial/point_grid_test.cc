// PointGrid (spatial/point_grid.h): radius queries and the k nearest against brute force.
#include "spatial/point_grid.h"

#include <gtest/gtest.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <random>

#include "spatial/crop.h"
#include "support/shapes.h"

namespace deltavol::spatial {
namespace {

// (squared distance, index) of every point within r of q, nearest first.
std::vector<std::pair<double, uint32_t>> Brute(const std::vector<Vec3>& pts, const Vec3& q,
                                               double r) {
  std::vector<std::pair<double, uint32_t>> out;
  for (size_t i = 0; i < pts.size(); ++i) {
    const double d2 = (pts[i] - q).squaredNorm();
    if (d2 <= r * r) out.emplace_back(d2, static_cast<uint32_t>(i));
  }
  std::sort(out.begin(), out.end());
  return out;
}

// Points on a sheet (dense) plus a sparse cloud around it, queries inside, beside and far
// outside the grid, k from 1 to more than the radius holds.
TEST(PointGrid, NearestMatchesBruteForce) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<Vec3> pts;
  for (int i = 0; i < 4000; ++i) pts.emplace_back(10 * u(rng), 10 * u(rng), 0.05 * u(rng));
  for (int i = 0; i < 300; ++i) pts.emplace_back(10 * u(rng), 10 * u(rng), 6 * u(rng) - 3);
  auto grid = PointGrid::Build(pts, 0.4);
  ASSERT_TRUE(grid.ok());
  std::vector<Vec3> queries;
  for (int i = 0; i < 200; ++i)
    queries.emplace_back(12 * u(rng) - 1, 12 * u(rng) - 1, 8 * u(rng) - 4);
  queries.emplace_back(40, 40, 40);  // far outside: nothing within reach
  queries.emplace_back(5, 5, 0.02);
  int found_some = 0;
  for (const Vec3& q : queries) {
    for (size_t k : {1u, 16u, 48u, 500u}) {
      for (double reach : {0.3, 1.5, 6.0}) {
        const auto truth = Brute(pts, q, reach);
        std::vector<int32_t> ids(k);
        std::vector<double> d2(k);
        const size_t n = grid->Nearest(q, k, reach, ids.data(), d2.data());
        ASSERT_EQ(n, std::min(k, truth.size())) << q.transpose() << " k " << k << " r " << reach;
        for (size_t j = 0; j < n; ++j) {
          EXPECT_EQ(static_cast<uint32_t>(ids[j]), truth[j].second);
          EXPECT_EQ(d2[j], truth[j].first);
        }
        found_some += n > 0;
      }
    }
  }
  EXPECT_GT(found_some, 1000);
  // The same from several threads at once (thread-local scratch).
  std::vector<size_t> counts(queries.size());
  testing::WithThreads(4, [&] {
    tbb::parallel_for(size_t{0}, queries.size(), [&](size_t i) {
      std::vector<int32_t> ids(16);
      std::vector<double> d2(16);
      counts[i] = grid->Nearest(queries[i], 16, 1.5, ids.data(), d2.data());
    });
  });
  for (size_t i = 0; i < queries.size(); ++i) {
    EXPECT_EQ(counts[i], std::min<size_t>(16, Brute(pts, queries[i], 1.5).size()));
  }
}

// Within the radius when it holds enough points (as a set), else the k nearest.
TEST(PointGrid, WithinOrNearestMatchesBruteForce) {
  std::mt19937 rng(8);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<Vec3> pts;
  for (int i = 0; i < 3000; ++i) pts.emplace_back(8 * u(rng), 8 * u(rng), 0.1 * u(rng));
  auto grid = PointGrid::Build(pts, 0.35);
  ASSERT_TRUE(grid.ok());
  int within_cases = 0, nearest_cases = 0;
  std::vector<std::pair<double, uint32_t>> got;
  for (int t = 0; t < 400; ++t) {
    const Vec3 q(9 * u(rng) - 0.5, 9 * u(rng) - 0.5, 1.6 * u(rng) - 0.8);
    for (double radius : {0.35, 0.6}) {
      const auto in = Brute(pts, q, radius);
      const bool within = grid->WithinOrNearest(q, radius, 12, 24, 8 * radius, &got);
      ASSERT_EQ(within, in.size() >= 12);
      if (within) {
        ++within_cases;
        std::sort(got.begin(), got.end());
        EXPECT_EQ(got, in);
      } else {
        ++nearest_cases;
        auto near = Brute(pts, q, 8 * radius);
        near.resize(std::min<size_t>(24, near.size()));
        EXPECT_EQ(got, near);
      }
    }
  }
  EXPECT_GT(within_cases, 100);
  EXPECT_GT(nearest_cases, 100);
}

// The points inside a box, inclusive, in their order, for 1 and 4 threads (blocks of 16384).
// Sparse points over a large box (noise dips over a 2 m part, 0.6 mm apart clusters): the grid
// grows its cells to stay within 2 per point, and radius queries stay exact.
TEST(PointGrid, BuildForRadiusBoundsTheCellsAndStaysExact) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(0, 2000);
  std::vector<Vec3> pts;
  for (int i = 0; i < 2000; ++i) {
    const Vec3 c(u(rng), u(rng), u(rng));
    pts.push_back(c);
    pts.push_back(c + Vec3(0.3, 0.2, 0));  // a close pair
  }
  EXPECT_FALSE(PointGrid::Build(pts, 0.6).ok());  // 3e10 cells
  auto g = PointGrid::BuildForRadius(pts, 0.6);
  ASSERT_TRUE(g.ok()) << g.status().ToString();
  for (size_t i = 0; i < pts.size(); i += 7) {
    std::vector<std::pair<double, uint32_t>> got;
    g->ForEachWithin(pts[i], 0.6, [&](uint32_t j, double d2) { got.emplace_back(d2, j); });
    std::sort(got.begin(), got.end());
    EXPECT_EQ(got, Brute(pts, pts[i], 0.6)) << i;
  }
  EXPECT_FALSE(PointGrid::BuildForRadius(pts, 0).ok());
}

// Clusters at a link distance against a brute-force union of every close pair.
TEST(PointClusters, MatchBruteForceComponents) {
  std::mt19937 rng(8);
  std::uniform_real_distribution<double> u(0, 10);
  std::vector<Vec3> pts;
  for (int i = 0; i < 600; ++i) pts.emplace_back(u(rng), u(rng), 0.2 * u(rng));
  const double link = 0.5;
  std::vector<uint32_t> parent(pts.size());
  for (size_t i = 0; i < pts.size(); ++i) parent[i] = static_cast<uint32_t>(i);
  auto find = [&](uint32_t i) {
    while (parent[i] != i) i = parent[i] = parent[parent[i]];
    return i;
  };
  for (size_t i = 0; i < pts.size(); ++i) {
    for (size_t j = i + 1; j < pts.size(); ++j) {
      if ((pts[i] - pts[j]).norm() <= link)
        parent[find(static_cast<uint32_t>(i))] = find(static_cast<uint32_t>(j));
    }
  }
  auto c = PointClusters(pts, link);
  ASSERT_TRUE(c.ok());
  uint32_t first_new = 0;
  for (size_t i = 0; i < pts.size(); ++i) {
    for (size_t j = 0; j < i; ++j) {
      EXPECT_EQ((*c)[i] == (*c)[j],
                find(static_cast<uint32_t>(i)) == find(static_cast<uint32_t>(j)));
    }
    if ((*c)[i] == first_new) ++first_new;  // ids numbered by first point
    EXPECT_LT((*c)[i], first_new);
  }
}

TEST(PointsInBox, KeepsTheOrderAndTheBoundsWithAnyThreadCount) {
  std::mt19937 rng(4);
  std::uniform_real_distribution<double> u(-1, 1);
  std::vector<Vec3> pts;
  for (int i = 0; i < 50000; ++i) pts.emplace_back(u(rng), u(rng), u(rng));
  pts.emplace_back(0.5, 0.5, 0.5);  // on the box's corner: kept
  const Vec3 lo(-0.5, -0.2, -1), hi(0.5, 0.5, 0.5);
  std::vector<Vec3> truth;
  for (const Vec3& p : pts) {
    if ((p.array() >= lo.array()).all() && (p.array() <= hi.array()).all()) truth.push_back(p);
  }
  for (int threads : {1, 4}) {
    testing::WithThreads(threads, [&] { EXPECT_EQ(PointsInBox(pts, lo, hi), truth); });
  }
  EXPECT_EQ(truth.back(), Vec3(0.5, 0.5, 0.5));
}

}  // namespace
}  // namespace deltavol::spatial
