#include "spatial/deviation.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

namespace deltavol {
namespace {

TEST(Deviation, StatisticsOfAKnownSample) {
  // -50 .. 50 in steps of 1 (101 values), plus a non-finite value that must be skipped.
  std::vector<double> d;
  for (int i = -50; i <= 50; ++i) d.push_back(i);
  d.push_back(std::numeric_limits<double>::infinity());
  const auto s = spatial::ComputeDeviation(d, 10);
  EXPECT_EQ(s.count, 101u);
  EXPECT_DOUBLE_EQ(s.mean, 0);
  EXPECT_DOUBLE_EQ(s.min, -50);
  EXPECT_DOUBLE_EQ(s.max, 50);
  EXPECT_DOUBLE_EQ(s.signed_percentiles[3], 0);    // median
  EXPECT_DOUBLE_EQ(s.signed_percentiles[0], -49);  // p1 of 101 values
  EXPECT_DOUBLE_EQ(s.abs_percentiles[0], 25);      // median of |d|
  EXPECT_NEAR(s.rms, std::sqrt(2.0 * 50 * 51 * 101 / 6 / 101), 1e-12);
  uint64_t total = s.below + s.above;
  for (uint64_t c : s.histogram) total += c;
  EXPECT_EQ(total, 101u);
  EXPECT_EQ(s.histogram.size(), 10u);
}

TEST(Deviation, EmptyInput) {
  const auto s = spatial::ComputeDeviation(std::vector<double>{});
  EXPECT_EQ(s.count, 0u);
  EXPECT_EQ(s.histogram.size(), 20u);
}

}  // namespace
}  // namespace deltavol
