// SparseGrid (spatial/sparse_grid.h): cell blocks, k-th nearest distances and their quantiles
// against brute force, and the radius outlier removal built on it.
#include "spatial/sparse_grid.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>

#include "preprocess/outlier_removal.h"
#include "support/shapes.h"

namespace deltavol::spatial {
namespace {

// A noisy sheet, a volume-filling blob, coincident copies and a few far outliers: dense, sparse,
// degenerate and a huge extent in one set.
std::vector<Vec3> MixedCloud(uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  std::normal_distribution<double> noise(0, 0.02);
  std::vector<Vec3> p;
  for (int i = 0; i < 2500; ++i) p.emplace_back(20 * u(rng), 10 * u(rng), noise(rng));
  for (int i = 0; i < 400; ++i) p.emplace_back(25 + 3 * u(rng), 3 * u(rng), 3 * u(rng));
  for (int i = 0; i < 30; ++i) p.push_back(p[i * 7]);
  for (int i = 0; i < 5; ++i) p.emplace_back(-500 + 1000 * u(rng), 2000 * u(rng), -300 * u(rng));
  return p;
}

// Squared distance from p[i] to its k-th nearest other point.
double BruteKth(const std::vector<Vec3>& p, size_t i, size_t k) {
  std::vector<double> d;
  for (size_t j = 0; j < p.size(); ++j) {
    if (j != i) d.push_back((p[i] - p[j]).squaredNorm());
  }
  std::nth_element(d.begin(), d.begin() + (k - 1), d.end());
  return d[k - 1];
}

TEST(SparseGrid, BlocksHoldExactlyTheCellsAroundInKeyOrder) {
  const auto p = MixedCloud(1);
  auto grid = SparseGrid::Build(p, 0.7);
  ASSERT_TRUE(grid.ok());
  ASSERT_EQ(grid->size(), p.size());
  // Every point once, in its own cell, input order within a cell.
  std::vector<int> seen(p.size(), 0);
  for (size_t c = 0; c < grid->cells(); ++c) {
    int64_t xyz[3], own[3];
    grid->CellCoords(c, xyz);
    for (size_t s = grid->CellBegin(c); s < grid->CellEnd(c); ++s) {
      ++seen[grid->index(s)];
      EXPECT_EQ(grid->point(s), p[grid->index(s)]);
      grid->CoordsOf(grid->point(s), own);
      EXPECT_TRUE(own[0] == xyz[0] && own[1] == xyz[1] && own[2] == xyz[2]);
      if (s > grid->CellBegin(c)) {
        EXPECT_LT(grid->index(s - 1), grid->index(s));
      }
    }
  }
  EXPECT_EQ(std::count(seen.begin(), seen.end(), 1), static_cast<long>(p.size()));
  // Blocks of reach 1 and 2 around every 13th cell (and walkers over the same cells, ascending
  // with gaps) visit exactly the points whose cells lie within reach, in key order.
  for (int reach : {1, 2}) {
    SparseGrid::ColumnWalker walker(*grid, reach);
    for (size_t c = 0; c < grid->cells(); c += 13) {
      int64_t xyz[3];
      grid->CellCoords(c, xyz);
      std::vector<size_t> block;
      grid->ForEachInBlock(xyz, reach, [&](size_t s) { block.push_back(s); });
      std::vector<std::pair<uint64_t, size_t>> brute;  // (cell rank, slot)
      for (size_t d = 0; d < grid->cells(); ++d) {
        int64_t o[3];
        grid->CellCoords(d, o);
        if (std::abs(o[0] - xyz[0]) > reach || std::abs(o[1] - xyz[1]) > reach ||
            std::abs(o[2] - xyz[2]) > reach) {
          continue;
        }
        for (size_t s = grid->CellBegin(d); s < grid->CellEnd(d); ++s) brute.emplace_back(d, s);
      }
      std::sort(brute.begin(), brute.end());
      ASSERT_EQ(block.size(), brute.size()) << "cell " << c;
      for (size_t i = 0; i < block.size(); ++i) EXPECT_EQ(block[i], brute[i].second);
      std::pair<uint32_t, uint32_t> columns[25];
      const int n = walker.Columns(c, columns);
      std::vector<size_t> walked;
      for (int k = 0; k < n; ++k) {
        for (size_t s = columns[k].first; s < columns[k].second; ++s) walked.push_back(s);
      }
      EXPECT_EQ(walked, block) << "cell " << c << " reach " << reach;
    }
  }
}

TEST(SparseGrid, KthNearestIsExactWithinOneCellAndInfiniteBeyond) {
  const auto p = MixedCloud(2);
  auto grid = SparseGrid::Build(p, 0.4);
  ASSERT_TRUE(grid.ok());
  size_t finite = 0, beyond = 0;
  for (size_t i = 0; i < p.size(); i += 3) {
    for (size_t k : {1, 6}) {
      const double brute = BruteKth(p, i, k);
      const double got = grid->KthNearestSquared(p[i], k + 1);  // + the point itself
      if (brute < 0.4 * 0.4) {
        EXPECT_EQ(got, brute) << "point " << i << " k " << k;
        ++finite;
      } else {
        EXPECT_EQ(got, std::numeric_limits<double>::infinity()) << "point " << i << " k " << k;
        ++beyond;
      }
    }
  }
  EXPECT_GT(finite, 500u);
  EXPECT_GT(beyond, 50u);  // the blob's and the outliers' neighbours lie farther
  EXPECT_FALSE(SparseGrid::Build(p, 0).ok());
  auto bad = p;
  bad[10].y() = std::nan("");
  EXPECT_EQ(SparseGrid::Build(bad, 1).status().code(), StatusCode::kInvalidArgument);
}

// Quantiles of the k-th nearest distance over the strided samples against brute force, on a
// sheet (the first cell suffices) and on a volume-filling blob (the cell must double), with one
// and with four threads.
TEST(SparseGrid, NeighbourDistanceQuantilesMatchBruteForce) {
  std::mt19937 rng(4);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<Vec3> blob;
  for (int i = 0; i < 3000; ++i) blob.emplace_back(10 * u(rng), 10 * u(rng), 10 * u(rng));
  for (const auto& p : {MixedCloud(3), blob}) {
    for (size_t samples : {size_t(500), size_t(100000)}) {
      const size_t stride = std::max<size_t>(1, p.size() / samples);
      for (size_t k : {1, 6}) {
        std::vector<double> brute;
        for (size_t i = 0; i < p.size(); i += stride) brute.push_back(BruteKth(p, i, k));
        std::sort(brute.begin(), brute.end());
        for (double q : {0.0, 0.1, 0.5, 0.98, 1.0}) {
          const size_t at = std::min(brute.size() - 1, static_cast<size_t>(q * brute.size()));
          double one = -1, many = -1;
          testing::WithThreads(1,
                               [&] { one = NeighbourSquaredDistanceQuantile(p, k, q, samples); });
          testing::WithThreads(4,
                               [&] { many = NeighbourSquaredDistanceQuantile(p, k, q, samples); });
          EXPECT_EQ(one, brute[at]) << "k " << k << " q " << q << " samples " << samples;
          EXPECT_EQ(many, one);
        }
      }
    }
  }
  EXPECT_EQ(NeighbourSquaredDistanceQuantile(blob, 1, 1.5, 100), 0.0);
  EXPECT_EQ(NeighbourSquaredDistanceQuantile(std::vector<Vec3>(5, Vec3::Ones()), 1, 0.5, 100), 0.0);
  EXPECT_EQ(NeighbourSquaredDistanceQuantile(std::vector<Vec3>(2, Vec3::Ones()), 2, 0.5, 100), 0.0);
}

// The automatic radius (4 x the median spacing, from the shared grid) and the counts against
// brute force, where the shared grid's cell is and is not within [radius, 2 radius].
TEST(SparseGrid, AutomaticOutlierRadiusMatchesBruteForce) {
  std::mt19937 rng(6);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<Vec3> sheet;  // spacing guess ~ the true spacing: the grid is shared
  for (int i = 0; i < 4000; ++i) sheet.emplace_back(30 * u(rng), 30 * u(rng), 0.01 * u(rng));
  for (int i = 0; i < 40; ++i) sheet.emplace_back(30 * u(rng), 30 * u(rng), 1 + 5 * u(rng));
  const auto mixed = MixedCloud(7);  // the blob and outliers move the guess off
  for (const auto& p : {sheet, mixed}) {
    std::vector<double> nn;
    const size_t stride = std::max<size_t>(1, p.size() / 20000);
    for (size_t i = 0; i < p.size(); i += stride) nn.push_back(BruteKth(p, i, 1));
    std::nth_element(nn.begin(), nn.begin() + nn.size() / 2, nn.end());
    preprocess::RadiusOutlierSettings s;
    s.keep_scan_lines = false;
    preprocess::RadiusOutlierResult one, many;
    testing::WithThreads(1, [&] { one = *preprocess::RemoveRadiusOutliers(p, s); });
    testing::WithThreads(4, [&] { many = *preprocess::RemoveRadiusOutliers(p, s); });
    EXPECT_EQ(one.median_spacing_mm, std::sqrt(nn[nn.size() / 2]));
    EXPECT_EQ(one.radius_mm, 4 * one.median_spacing_mm);
    EXPECT_EQ(one.keep, many.keep);
    const double r2 = one.radius_mm * one.radius_mm;
    uint64_t removed = 0;
    for (size_t i = 0; i < p.size(); ++i) {
      int neighbours = 0;
      for (size_t j = 0; j < p.size(); ++j)
        neighbours += j != i && (p[i] - p[j]).squaredNorm() < r2;
      ASSERT_EQ(one.keep[i], neighbours >= s.min_neighbors) << "point " << i;
      removed += neighbours < s.min_neighbors;
    }
    EXPECT_EQ(one.removed, removed);
    EXPECT_GT(removed, 4u);
  }
  auto bad = sheet;
  bad[100].x() = std::nan("");
  auto r = preprocess::RemoveRadiusOutliers(bad, {});
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(r.status().message().find("not finite"), std::string::npos);
}

}  // namespace
}  // namespace deltavol::spatial
