// Oriented normals of scan points (preprocess/point_normals.h) against analytic normals: a sphere
// (every normal radial, outward), a pocket with vertical walls in a flat face (the walls' normals
// at right angles to the only CAD normal there, so they must take their side from the floor and
// the rim through the graph), a sparse strip (the k-nearest fallback), bad input.
#include "preprocess/point_normals.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

#include "support/shapes.h"

namespace deltavol::preprocess {
namespace {

struct Cloud {
  std::vector<Vec3> points, truth, cad_normals;  // truth: the outward unit normal
  std::vector<float> cad_distance;
};

// Points on a sphere of radius R at about spacing s (golden spiral), noise sigma along the
// normal; the CAD is the sphere itself.
Cloud Sphere(double R, double s, double sigma, uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0, sigma);
  Cloud c;
  const int n = static_cast<int>(4 * M_PI * R * R / (s * s));
  for (int i = 0; i < n; ++i) {
    const double z = 1 - (i + 0.5) * 2.0 / n, a = i * M_PI * (3 - std::sqrt(5.0));
    const Vec3 d(std::sqrt(1 - z * z) * std::cos(a), std::sqrt(1 - z * z) * std::sin(a), z);
    const double e = noise(rng);
    c.points.push_back((R + e) * d);
    c.truth.push_back(d);
    c.cad_normals.push_back(d);
    c.cad_distance.push_back(static_cast<float>(e));
  }
  return c;
}

// The face z = 0 of a part below it, with a square pocket [-a, a]^2 of the given depth: points
// on the face around it, on the floor and on the four walls; every CAD normal is +z (the face).
Cloud Pocket(double a, double depth, double s, double sigma, uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0, sigma);
  std::uniform_real_distribution<double> jitter(-0.3 * s, 0.3 * s);
  Cloud c;
  auto add = [&](Vec3 p, const Vec3& n) {
    p += noise(rng) * n;
    c.points.push_back(p);
    c.truth.push_back(n);
    c.cad_normals.push_back(Vec3(0, 0, 1));
    c.cad_distance.push_back(static_cast<float>(std::min(p.z(), 0.0)));
  };
  for (double x = -a - 4; x <= a + 4; x += s) {
    for (double y = -a - 4; y <= a + 4; y += s) {
      const double px = x + jitter(rng), py = y + jitter(rng);
      const bool in = std::abs(px) < a && std::abs(py) < a;
      add(Vec3(px, py, in ? -depth : 0), Vec3(0, 0, 1));
    }
  }
  for (double t = -a; t < a; t += s) {
    for (double z = -depth + 0.5 * s; z < 0; z += s) {
      const double u = std::clamp(t + jitter(rng), -a, a);
      const double w = std::clamp(z + jitter(rng), -depth, 0.0);
      add(Vec3(a, u, w), Vec3(-1, 0, 0));  // each wall faces into the pocket
      add(Vec3(-a, u, w), Vec3(1, 0, 0));
      add(Vec3(u, a, w), Vec3(0, -1, 0));
      add(Vec3(u, -a, w), Vec3(0, 1, 0));
    }
  }
  return c;
}

// Distance from p to the pocket's twelve edges (its creases: rim, floor, vertical corners).
double CreaseDistance(const Vec3& p, double a, double depth) {
  double best = 1e9;
  auto segment = [&](const Vec3& u, const Vec3& v) {
    const double t = std::clamp((p - u).dot(v - u) / (v - u).squaredNorm(), 0.0, 1.0);
    best = std::min(best, (p - (u + t * (v - u))).norm());
  };
  const double cs[4][2] = {{a, a}, {-a, a}, {-a, -a}, {a, -a}};
  for (int k = 0; k < 4; ++k) {
    const int l = (k + 1) % 4;
    for (double z : {0.0, -depth})
      segment(Vec3(cs[k][0], cs[k][1], z), Vec3(cs[l][0], cs[l][1], z));
    segment(Vec3(cs[k][0], cs[k][1], 0), Vec3(cs[k][0], cs[k][1], -depth));
  }
  return best;
}

StatusOr<OrientedNormals> Estimate(const Cloud& c, double radius, double sigma) {
  NormalSettings s;
  s.radius_mm = radius;
  s.robust_scale_mm = std::max(3 * sigma, 0.1 * radius);
  return EstimateOrientedNormals(c.points, c.cad_normals, c.cad_distance, s);
}

// The share of valid points whose normal is within max_deg of the truth, and of valid points.
void Check(const Cloud& c, const OrientedNormals& n, double max_deg, double* good, double* valid) {
  const double cos_max = std::cos(max_deg * M_PI / 180);
  size_t ok = 0, v = 0;
  for (size_t i = 0; i < c.points.size(); ++i) {
    if (!n.valid[i]) continue;
    ++v;
    ok += n.normals[i].dot(c.truth[i]) >= cos_max;
  }
  *good = v ? static_cast<double>(ok) / v : 0;
  *valid = static_cast<double>(v) / c.points.size();
}

TEST(OrientedNormals, SphereNormalsAreRadialAndOutward) {
  const Cloud c = Sphere(5, 0.15, 0.02, 1);
  auto n = Estimate(c, 0.375, 0.02);
  ASSERT_TRUE(n.ok()) << n.status().message();
  double good = 0, valid = 0;
  Check(c, *n, 10, &good, &valid);
  EXPECT_EQ(valid, 1.0);
  EXPECT_EQ(good, 1.0);  // none flipped, none off by more than 10 degrees
  double mean = 0;
  for (size_t i = 0; i < c.points.size(); ++i)
    mean += std::acos(std::min(1.0, n->normals[i].dot(c.truth[i])));
  mean *= 180 / M_PI / c.points.size();
  // Noise 0.02 mm over a 0.375 mm disc of ~40 points: a fraction of a degree, plus the
  // sphere's curvature (radius/R ~ 4 degrees at the rim of the disc, symmetric: cancels).
  EXPECT_LT(mean, 2.0);
}

TEST(OrientedNormals, PocketWallsTakeTheirSideFromTheFloorAndRim) {
  for (double depth : {2.0, 5.0}) {
    const Cloud c = Pocket(6, depth, 0.15, 0.02, 2);
    auto n = Estimate(c, 0.375, 0.02);
    ASSERT_TRUE(n.ok());
    // Within a radius of a crease a normal may be a bevel between the two sheets (or dropped as
    // not flat), and on the patch's border it is one-sided; elsewhere every point has its
    // sheet's normal within 10 degrees. None has
    // the wrong side (a flipped normal would turn the fitted surface inside out).
    size_t far = 0, far_good = 0, flipped = 0, valid = 0;
    for (size_t i = 0; i < c.points.size(); ++i) {
      if (!n->valid[i]) continue;
      ++valid;
      flipped += n->normals[i].dot(c.truth[i]) < 0;
      const Vec3& p = c.points[i];
      const bool border = std::max(std::abs(p.x()), std::abs(p.y())) > 6 + 4 - 0.375;
      if (CreaseDistance(p, 6, depth) < 0.375 || border) continue;  // the patch's border too
      ++far;
      far_good += n->normals[i].dot(c.truth[i]) > std::cos(10 * M_PI / 180);
    }
    EXPECT_GT(valid, 0.9 * c.points.size()) << "depth " << depth;
    EXPECT_EQ(far_good, far) << "depth " << depth;
    EXPECT_EQ(flipped, 0u) << "depth " << depth;
    EXPECT_EQ(n->unreached, 0u);
  }
}

// A pocket beside a bore, its wall drafted so that it meets the bore's wall at a knife edge: the
// bore's wall F is x = 0 (air at x < 0, on the CAD surface), the pocket's wall B is
// x = -z tan 8 (air at larger x), its floor z = -4 and its far wall x = 6, the part's top face
// z = 0 beyond it. B's closest CAD face is F, parallel to it and intact, so B is the far side of
// a thin wall and faces away from F; across the knife edge the propagation from F alone carried
// F's side onto B and the floor (a pocket beside a bore came out inside out).
TEST(OrientedNormals, AThinWallsFarSideFacesAwayFromItsFace) {
  std::mt19937 rng(6);
  std::normal_distribution<double> noise(0, 0.02);
  std::uniform_real_distribution<double> jitter(-0.045, 0.045);
  const double s = 0.15, t = std::tan(8 * M_PI / 180);
  Cloud c;
  auto add = [&](Vec3 p, const Vec3& n, const Vec3& cad_n, double cad_d) {
    p += noise(rng) * n +
         Vec3(jitter(rng), jitter(rng), jitter(rng)).cwiseProduct(Vec3::Ones() - n.cwiseAbs());
    c.points.push_back(p);
    c.truth.push_back(n);
    c.cad_normals.push_back(cad_n);
    c.cad_distance.push_back(static_cast<float>(cad_d));
  };
  const Vec3 bore(-1, 0, 0), up(0, 0, 1);
  const Vec3 wall = Vec3(1, 0, t).normalized();
  for (double y = -3; y <= 3; y += s) {
    for (double z = -6; z <= 0; z += s) add(Vec3(0, y, z), bore, bore, 0);                  // F
    for (double z = -4 + s / 2; z < 0; z += s) add(Vec3(-z * t, y, z), wall, bore, z * t);  // B
    for (double x = 4 * t + s / 2; x < 6; x += s) {                                         // floor
      add(Vec3(x, y, -4), up, x < 4 ? bore : up, -std::min(x, 4.0));
    }
    for (double z = -4 + s / 2; z < 0; z += s) add(Vec3(6, y, z), -bore, up, z);  // far wall
    for (double x = 6; x < 10; x += s) add(Vec3(x, y, 0), up, up, 0);             // top face
  }
  auto n = Estimate(c, 0.375, 0.02);
  ASSERT_TRUE(n.ok());
  // B deeper than a neighbourhood (0.375 mm: z < -2.67), B between that and the shallow bound
  // (0.1 mm: z < -0.71; nearer the edge B's points are on the face as far as the CAD can tell),
  // and the floor.
  size_t deep_b = 0, deep_b_right = 0, mid_b = 0, mid_b_right = 0, floor = 0, floor_right = 0;
  for (size_t i = 0; i < c.points.size(); ++i) {
    if (!n->valid[i] || std::abs(c.points[i].y()) > 2.5) continue;  // not the patch's border
    const bool right = n->normals[i].dot(c.truth[i]) > 0;
    const double z = c.points[i].z();
    if (c.truth[i].dot(wall) > 0.999 && z < -0.375 / t) ++deep_b, deep_b_right += right;
    if (c.truth[i].dot(wall) > 0.999 && z > -0.375 / t && z < -0.1 / t)
      ++mid_b, mid_b_right += right;
    if (c.truth[i].z() > 0.999 && z < -3.9 && c.points[i].x() > 1) ++floor, floor_right += right;
  }
  EXPECT_GT(deep_b, 200u);
  EXPECT_EQ(deep_b_right, deep_b);
  EXPECT_GT(mid_b, 300u);
  EXPECT_GT(mid_b_right, 0.95 * mid_b) << mid_b_right << " of " << mid_b;
  EXPECT_GT(floor, 500u);
  EXPECT_EQ(floor_right, floor);
}

TEST(OrientedNormals, ThreadCountDoesNotChangeTheNormals) {
  const Cloud c = Pocket(5, 3, 0.15, 0.02, 3);
  StatusOr<OrientedNormals> one = InternalError("not run"), four = InternalError("not run");
  testing::WithThreads(1, [&] { one = Estimate(c, 0.375, 0.02); });
  testing::WithThreads(4, [&] { four = Estimate(c, 0.375, 0.02); });
  ASSERT_TRUE(one.ok() && four.ok());
  EXPECT_EQ(one->normals, four->normals);
  EXPECT_EQ(one->valid, four->valid);
  EXPECT_EQ(one->support_mm, four->support_mm);
}

// A strip sampled more sparsely than the radius expects (a wall at a grazing angle): the knn
// nearest points stand in, and the normals are still right.
TEST(OrientedNormals, SparsePointsUseTheirNearestNeighbours) {
  Cloud c;
  for (double x = 0; x < 10; x += 0.5) {
    for (double y = 0; y < 3; y += 0.5) {
      c.points.push_back(Vec3(x, y, 0.01 * std::sin(7 * x + 3 * y)));
      c.truth.push_back(Vec3(0, 0, 1));
      c.cad_normals.push_back(Vec3(0, 0, 1));
      c.cad_distance.push_back(0);
    }
  }
  auto n = Estimate(c, 0.375, 0.01);  // ~1-2 points within the radius
  ASSERT_TRUE(n.ok());
  double good = 0, valid = 0;
  Check(c, *n, 5, &good, &valid);
  EXPECT_EQ(valid, 1.0);
  EXPECT_EQ(good, 1.0);
  for (float r : n->support_mm) EXPECT_GT(r, 0.375f);
}

TEST(OrientedNormals, BadInputIsRefused) {
  const Cloud c = Sphere(2, 0.2, 0, 4);
  std::vector<Vec3> short_normals(c.cad_normals.begin(), c.cad_normals.end() - 1);
  auto mismatch = EstimateOrientedNormals(c.points, short_normals, c.cad_distance, {});
  EXPECT_EQ(mismatch.status().code(), StatusCode::kInvalidArgument);
  NormalSettings zero;
  zero.radius_mm = 0;
  auto bad_radius = EstimateOrientedNormals(c.points, c.cad_normals, c.cad_distance, zero);
  EXPECT_EQ(bad_radius.status().code(), StatusCode::kInvalidArgument);
  // Points spread over 10 m with a 1 micron radius: the grid limit, not a multi-GB allocation.
  std::vector<Vec3> far = {Vec3(0, 0, 0), Vec3(1e4, 1e4, 1e4)};
  std::vector<Vec3> fn(2, Vec3(0, 0, 1));
  std::vector<float> fd(2, 0);
  NormalSettings tiny;
  tiny.radius_mm = 1e-3;
  auto huge = EstimateOrientedNormals(far, fn, fd, tiny);
  EXPECT_EQ(huge.status().code(), StatusCode::kResourceExhausted);
}

// A patch facing the wrong way inside a sheet takes the sheet's side; the far side of a thin
// wall below it (facing the other way by right) and a wall across a crease keep theirs.
TEST(OrientationVote, APatchTakesItsSheetsSideNotAcrossAWall) {
  OrientedNormals n;
  std::vector<Vec3> pts;
  auto add = [&](const Vec3& p, const Vec3& normal) {
    pts.push_back(p);
    n.normals.push_back(normal);
    n.valid.push_back(1);
  };
  for (int i = 0; i <= 40; ++i) {
    for (int j = 0; j <= 40; ++j) {
      const double x = 0.1 * i, y = 0.1 * j;
      const bool patch = (Vec3(x, y, 0) - Vec3(2, 2, 0)).norm() < 0.25;
      add(Vec3(x, y, 0), patch ? Vec3(0, 0, -1) : Vec3(0, 0, 1));     // the top, a patch flipped
      add(Vec3(x, y, -0.2), Vec3(0, 0, -1));                          // a 0.2 mm plate's bottom
      if (j <= 10) add(Vec3(4.0, y, -0.3 - 0.1 * i), Vec3(1, 0, 0));  // a wall down its edge
    }
  }
  const size_t count = pts.size();
  const std::vector<uint8_t> all(count, 1);
  auto flipped = VoteOrientation(pts, all, 0.4, 0.9, 0.12, &n);
  ASSERT_TRUE(flipped.ok()) << flipped.status().ToString();
  size_t patch = 0;
  for (size_t k = 0; k < count; ++k) {
    const Vec3& p = pts[k];
    if (p.z() == 0) {
      ASSERT_GT(n.normals[k].z(), 0) << p.transpose();  // the whole top faces up
      patch += (p - Vec3(2, 2, 0)).norm() < 0.25;
    } else if (p.z() == -0.2 && p.x() < 4) {
      ASSERT_LT(n.normals[k].z(), 0) << p.transpose();  // the bottom still faces down
    } else if (p.x() == 4.0 && p.z() < -0.25) {
      ASSERT_GT(n.normals[k].x(), 0) << p.transpose();
    }
  }
  EXPECT_EQ(*flipped, patch);
  OrientedNormals wrong;
  EXPECT_FALSE(VoteOrientation(pts, all, 0.4, 0.9, 0.12, &wrong).ok());
  // Points outside the mask keep their side, however their neighbours face.
  n.normals[0] = -n.normals[0];
  std::vector<uint8_t> none(count, 0);
  ASSERT_EQ(*VoteOrientation(pts, none, 0.4, 0.9, 0.12, &n), 0u);
  EXPECT_LT(n.normals[0].z(), 0);
}

}  // namespace
}  // namespace deltavol::preprocess
