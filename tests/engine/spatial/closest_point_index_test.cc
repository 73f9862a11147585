#include "spatial/closest_point_index.h"

#include <gtest/gtest.h>

#include <chrono>
#include <random>
#include <thread>

#include "support/shapes.h"

namespace deltavol {
namespace {

using spatial::ClosestPoint;
using spatial::ClosestPointIndex;

// Reference: every triangle, lowest face id on ties (the index's documented tie-break).
ClosestPoint BruteForce(const TriangleMesh& m, const Vec3& q, double max_distance) {
  ClosestPoint best;
  double best_d2 = max_distance * max_distance;
  for (size_t f = 0; f < m.faces.size(); ++f) {
    const Tri& t = m.faces[f];
    const auto r =
        spatial::ClosestPointOnTriangle(q, m.vertices[t[0]], m.vertices[t[1]], m.vertices[t[2]]);
    if (r.squared_distance < best_d2) {  // strict: the lowest face id wins ties
      best_d2 = r.squared_distance;
      best.face = static_cast<int32_t>(f);
      best.point = r.point;
      best.signed_distance = std::sqrt(r.squared_distance);
    }
  }
  return best;
}

std::unique_ptr<ClosestPointIndex> Index(const TriangleMesh& m, bool compact = true) {
  spatial::IndexSettings s;
  s.compact = compact;
  auto r = ClosestPointIndex::Build(m, s);
  EXPECT_TRUE(r.ok()) << r.status().ToString();
  return std::move(r).value();
}

// Queries near the surface (scan-like), far away, and exactly on vertices and edge midpoints.
std::vector<Vec3> Queries(const TriangleMesh& m, int n, std::mt19937& rng) {
  const Aabb box = ComputeAabb(m.vertices);
  std::uniform_real_distribution<double> u(0, 1);
  std::normal_distribution<double> noise(0, 0.02 * box.diagonal());
  std::vector<Vec3> q;
  for (int i = 0; i < n; ++i) {
    const Tri& t = m.faces[rng() % m.faces.size()];
    double a = u(rng), b = u(rng);
    if (a + b > 1) a = 1 - a, b = 1 - b;
    const Vec3 p = m.vertices[t[0]] + a * (m.vertices[t[1]] - m.vertices[t[0]]) +
                   b * (m.vertices[t[2]] - m.vertices[t[0]]);
    q.push_back(p + Vec3(noise(rng), noise(rng), noise(rng)));
  }
  for (int i = 0; i < 20; ++i) {
    q.push_back(box.min + 3 * box.diagonal() * Vec3(u(rng) - 0.5, u(rng) - 0.5, u(rng) - 0.5));
  }
  for (size_t i = 0; i < 20 && i < m.faces.size(); ++i) {
    const Tri& t = m.faces[(i * 7919) % m.faces.size()];
    q.push_back(m.vertices[t[0]]);
    q.push_back(0.5 * (m.vertices[t[1]] + m.vertices[t[2]]));
  }
  return q;
}

void ExpectMatchesBruteForce(const TriangleMesh& m, const std::vector<Vec3>& q,
                             const std::vector<ClosestPoint>& got, double max_distance) {
  ASSERT_EQ(got.size(), q.size());
  for (size_t i = 0; i < q.size(); ++i) {
    const ClosestPoint ref = BruteForce(m, q[i], max_distance);
    ASSERT_EQ(got[i].found(), ref.found()) << "query " << i;
    if (!ref.found()) continue;
    EXPECT_EQ(got[i].distance(), ref.distance()) << "query " << i;
    EXPECT_EQ(got[i].face, ref.face) << "query " << i;
    EXPECT_EQ(got[i].point, ref.point) << "query " << i;
  }
}

TEST(ClosestPointIndex, MatchesBruteForceOnRandomTriangles) {
  std::mt19937 rng(1);
  const TriangleMesh m = testing::RandomTriangles(2000, 100, rng);
  const auto q = Queries(m, 3000, rng);
  auto index = Index(m);
  ExpectMatchesBruteForce(m, q, index->QueryBatch(q), std::numeric_limits<double>::infinity());
}

TEST(ClosestPointIndex, MatchesBruteForceOnClosedMeshesBothLayouts) {
  std::mt19937 rng(2);
  for (bool compact : {true, false}) {
    const TriangleMesh m = testing::Torus(30, 7, 60, 24);
    const auto q = Queries(m, 2000, rng);
    auto index = Index(m, compact);
    ExpectMatchesBruteForce(m, q, index->QueryBatch(q), std::numeric_limits<double>::infinity());
    // Single-point queries agree with the batch.
    const auto batch = index->QueryBatch(q);
    for (size_t i = 0; i < q.size(); i += 37) {
      const ClosestPoint one = index->Query(q[i]);
      EXPECT_EQ(one.face, batch[i].face);
      EXPECT_EQ(one.distance(), batch[i].distance());
    }
  }
}

TEST(ClosestPointIndex, SliversAndDegenerateTriangles) {
  TriangleMesh m = testing::Box(Vec3(0, 0, 0), Vec3(10, 10, 10));
  const int base = static_cast<int>(m.vertices.size());
  m.vertices.push_back(Vec3(20, 0, 0));
  m.vertices.push_back(Vec3(30, 0, 0));
  m.vertices.push_back(Vec3(25, 1e-10, 0));  // sliver
  m.vertices.push_back(Vec3(40, 40, 40));    // collapsed triangle below
  m.faces.emplace_back(base, base + 1, base + 2);
  m.faces.emplace_back(base + 3, base + 3, base + 3);
  m.faces.emplace_back(base, base + 1, base + 1);  // collinear
  std::mt19937 rng(5);
  auto q = Queries(m, 500, rng);
  q.push_back(Vec3(25, 3, 0));
  q.push_back(Vec3(41, 40, 40));
  auto index = Index(m);
  ExpectMatchesBruteForce(m, q, index->QueryBatch(q), std::numeric_limits<double>::infinity());
}

TEST(ClosestPointIndex, MaxDistanceCutOff) {
  const TriangleMesh s = testing::IcoSphere(Vec3(0, 0, 0), 10, 3);
  auto index = Index(s);
  spatial::QuerySettings qs;
  qs.max_distance = 1.0;
  const std::vector<Vec3> q = {Vec3(0, 0, 10.5), Vec3(0, 0, 12), Vec3(0, 0, 0), Vec3(9.6, 0, 0)};
  const auto r = index->QueryBatch(q, qs);
  EXPECT_TRUE(r[0].found());
  EXPECT_FALSE(r[1].found());
  EXPECT_FALSE(r[2].found());
  EXPECT_TRUE(r[3].found());
  ExpectMatchesBruteForce(s, q, r, 1.0);
  EXPECT_FALSE(index->Query(Vec3(0, 0, 12), 1.0).found());
}

TEST(ClosestPointIndex, SignedDistanceInsideOutsideOfASphere) {
  // Analytic truth: a point at radius rho is inside iff rho < R (up to the tessellation error).
  const double R = 10;
  const TriangleMesh s = testing::IcoSphere(Vec3(1, 2, 3), R, 4);
  auto index = Index(s);
  std::mt19937 rng(9);
  std::uniform_real_distribution<double> u(-1, 1);
  std::vector<Vec3> q;
  std::vector<double> rho;
  while (q.size() < 5000) {
    const Vec3 d(u(rng), u(rng), u(rng));
    if (d.norm() < 1e-3) continue;
    const double r = R * (0.3 + 1.4 * std::abs(u(rng)));
    q.push_back(Vec3(1, 2, 3) + r * d.normalized());
    rho.push_back(r);
  }
  const auto res = index->QueryBatch(q);
  int checked = 0;
  for (size_t i = 0; i < q.size(); ++i) {
    if (std::abs(rho[i] - R) < 0.05) continue;  // within the chord error of the tessellation
    EXPECT_EQ(res[i].signed_distance < 0, rho[i] < R) << "rho " << rho[i];
    EXPECT_EQ(std::abs(res[i].signed_distance), res[i].distance());
    ++checked;
  }
  EXPECT_GT(checked, 4500);
}

TEST(ClosestPointIndex, SignNearBoxEdgesAndCorners) {
  // Points whose closest feature is an edge or a vertex of a cube: the pseudo-normal sign must
  // still say outside, where a face normal alone would be ambiguous.
  auto index = Index(testing::Box(Vec3(0, 0, 0), Vec3(1, 1, 1)));
  const std::vector<Vec3> outside = {Vec3(1.1, 1.1, 0.5), Vec3(-0.1, 0.5, -0.1),
                                     Vec3(1.1, 1.2, 1.3), Vec3(-0.01, -0.02, -0.03)};
  const std::vector<Vec3> inside = {Vec3(0.95, 0.95, 0.5), Vec3(0.02, 0.5, 0.01),
                                    Vec3(0.99, 0.98, 0.97), Vec3(0.5, 0.5, 0.5)};
  for (const Vec3& p : outside) EXPECT_GT(index->Query(p).signed_distance, 0) << p.transpose();
  for (const Vec3& p : inside) EXPECT_LT(index->Query(p).signed_distance, 0) << p.transpose();
}

TEST(ClosestPointIndex, IdenticalResultsForOneAndManyThreadsAndAnyBatching) {
  std::mt19937 rng(4);
  const TriangleMesh m = testing::Torus(50, 12, 150, 50);
  const auto q = Queries(m, 20000, rng);
  auto index = Index(m);
  std::vector<ClosestPoint> one, many, unsorted, small_blocks;
  testing::WithThreads(1, [&] { one = index->QueryBatch(q); });
  testing::WithThreads(4, [&] { many = index->QueryBatch(q); });
  spatial::QuerySettings naive;
  naive.sort_queries = false;
  naive.seed_radius = false;
  unsorted = index->QueryBatch(q, naive);
  spatial::QuerySettings blocks;
  blocks.block_size = 7;
  small_blocks = index->QueryBatch(q, blocks);
  spatial::QuerySettings bvh_only;
  bvh_only.local_search = false;
  std::vector<ClosestPoint> traversal = index->QueryBatch(q, bvh_only);
  for (size_t i = 0; i < q.size(); ++i) {
    for (const auto* other : {&many, &unsorted, &small_blocks, &traversal}) {
      ASSERT_EQ(one[i].face, (*other)[i].face) << i;
      ASSERT_EQ(one[i].point, (*other)[i].point) << i;
      ASSERT_EQ(one[i].signed_distance, (*other)[i].signed_distance) << i;
      ASSERT_EQ(one[i].feature, (*other)[i].feature) << i;
    }
  }
}

// Scan-like queries: on the surface plus noise far below the edge length, in random order, so
// that nearly every query is answered by the neighbourhood certificate (IndexSettings::
// neighbourhoods), not by the BVH.
std::vector<Vec3> ScanLike(const TriangleMesh& m, int n, double noise_mm, std::mt19937& rng) {
  std::uniform_real_distribution<double> u(0, 1);
  std::normal_distribution<double> noise(0, noise_mm);
  std::vector<Vec3> q;
  for (int i = 0; i < n; ++i) {
    const Tri& t = m.faces[rng() % m.faces.size()];
    double a = u(rng), b = u(rng);
    if (a + b > 1) a = 1 - a, b = 1 - b;
    const Vec3& A = m.vertices[t[0]];
    const Vec3 n_hat = (m.vertices[t[1]] - A).cross(m.vertices[t[2]] - A).normalized();
    q.push_back(A + a * (m.vertices[t[1]] - A) + b * (m.vertices[t[2]] - A) + noise(rng) * n_hat);
  }
  return q;
}

// A grid of w x h unit squares (two triangles each) in the plane z = z0, scaled by `cell`.
TriangleMesh Sheet(int w, int h, double cell, double z0) {
  TriangleMesh m;
  for (int j = 0; j <= h; ++j) {
    for (int i = 0; i <= w; ++i) m.vertices.push_back(Vec3(i * cell, j * cell, z0));
  }
  for (int j = 0; j < h; ++j) {
    for (int i = 0; i < w; ++i) {
      const int a = j * (w + 1) + i, b = a + 1, c = a + w + 1, d = c + 1;
      m.faces.emplace_back(a, b, d);
      m.faces.emplace_back(a, d, c);
    }
  }
  return m;
}

TEST(ClosestPointIndex, NeighbourhoodSearchMatchesBruteForceOnScanLikeQueries) {
  std::mt19937 rng(11);
  const TriangleMesh m = testing::Torus(40, 10, 120, 40);  // 9600 triangles, ~2 mm edges
  const auto q = ScanLike(m, 3000, 0.02, rng);
  for (const int threads : {1, 4}) {
    auto index = Index(m, /*compact=*/false);
    std::vector<ClosestPoint> got;
    testing::WithThreads(threads, [&] { got = index->QueryBatch(q); });
    ExpectMatchesBruteForce(m, q, got, std::numeric_limits<double>::infinity());
  }
}

TEST(ClosestPointIndex, NeighbourhoodsSeeACloseSecondSheet) {
  // Two parallel sheets 0.01 mm apart (a thin wall): each face's neighbourhood must hold the
  // faces of the other sheet, or queries between them would get the wrong sheet.
  const TriangleMesh m = testing::Merge(Sheet(30, 30, 1.0, 0.0), Sheet(30, 30, 1.0, 0.01));
  std::mt19937 rng(12);
  std::uniform_real_distribution<double> u(0.5, 29.5), z(-0.01, 0.02);
  std::vector<Vec3> q;
  for (int i = 0; i < 4000; ++i) q.push_back(Vec3(u(rng), u(rng), z(rng)));
  auto index = Index(m, /*compact=*/false);
  ExpectMatchesBruteForce(m, q, index->QueryBatch(q), std::numeric_limits<double>::infinity());
}

TEST(ClosestPointIndex, NeighbourhoodsOnAFanOfSlivers) {
  // 720 slivers around one vertex (a CAD disc): every list is full, the balls shrink to fit.
  TriangleMesh m;
  m.vertices.push_back(Vec3(0, 0, 0));
  const int n = 720;
  for (int i = 0; i < n; ++i) {
    const double a = 2 * M_PI * i / n;
    m.vertices.push_back(Vec3(20 * std::cos(a), 20 * std::sin(a), 0));
  }
  for (int i = 0; i < n; ++i) m.faces.emplace_back(0, 1 + i, 1 + (i + 1) % n);
  std::mt19937 rng(13);
  auto q = ScanLike(m, 3000, 0.01, rng);
  std::normal_distribution<double> g(0, 0.5);
  for (int i = 0; i < 1000; ++i) q.push_back(Vec3(g(rng), g(rng), 0.1 * g(rng)));
  auto index = Index(m, /*compact=*/false);
  ExpectMatchesBruteForce(m, q, index->QueryBatch(q), std::numeric_limits<double>::infinity());
}

TEST(ClosestPointIndex, NeighbourhoodSearchHonoursTheCutOff) {
  const TriangleMesh s = testing::IcoSphere(Vec3(0, 0, 0), 10, 4);
  std::mt19937 rng(14);
  const auto q = ScanLike(s, 3000, 0.3, rng);  // a third of them beyond the cut-off
  auto index = Index(s, /*compact=*/false);
  spatial::QuerySettings qs;
  qs.max_distance = 0.2;
  const auto r = index->QueryBatch(q, qs);
  ExpectMatchesBruteForce(s, q, r, 0.2);
  int found = 0;
  for (const auto& h : r) found += h.found();
  EXPECT_GT(found, 1000);
  EXPECT_LT(found, 2900);
}

TEST(ClosestPointIndex, NeighbourhoodSearchEqualsTheBvhSearch) {
  std::mt19937 rng(15);
  const TriangleMesh m = testing::Torus(50, 12, 300, 100);  // 60k triangles
  auto q = ScanLike(m, 100000, 0.02, rng);
  const auto far = Queries(m, 2000, rng);
  q.insert(q.end(), far.begin(), far.end());
  std::unique_ptr<ClosestPointIndex> with, with_one_thread;
  testing::WithThreads(4, [&] { with = Index(m, /*compact=*/false); });
  testing::WithThreads(1, [&] { with_one_thread = Index(m, /*compact=*/false); });
  spatial::IndexSettings no_hoods;
  no_hoods.neighbourhoods = false;
  auto without = std::move(ClosestPointIndex::Build(m, no_hoods)).value();
  EXPECT_EQ(with->neighbourhoods_built(), 0u);  // built on demand
  EXPECT_GT(with->stats().index_bytes, without->stats().index_bytes);
  std::vector<ClosestPoint> local1, local4, built_by_one, bvh;
  testing::WithThreads(1, [&] { local1 = with->QueryBatch(q); });
  testing::WithThreads(4, [&] { local4 = with->QueryBatch(q); });
  built_by_one = with_one_thread->QueryBatch(q);
  bvh = without->QueryBatch(q);
  EXPECT_GT(with->neighbourhoods_built(), m.faces.size() / 2);
  EXPECT_EQ(without->neighbourhoods_built(), 0u);
  for (size_t i = 0; i < q.size(); ++i) {
    for (const auto* other : {&local4, &built_by_one, &bvh}) {
      ASSERT_EQ(local1[i].face, (*other)[i].face) << i;
      ASSERT_EQ(local1[i].point, (*other)[i].point) << i;
      ASSERT_EQ(local1[i].signed_distance, (*other)[i].signed_distance) << i;
    }
  }
}

TEST(ClosestPointIndex, SparseQueriesBuildFewNeighbourhoods) {
  // 300 queries on a 60k-triangle mesh: only the lists the queries use are built (a sparse scan
  // of a fine CAD mesh must not pay for every face), the second time a face is asked for (one
  // pass of queries that each land on a face of their own builds none), and the answers stay
  // exact either way.
  std::mt19937 rng(16);
  const TriangleMesh m = testing::Torus(50, 12, 300, 100);
  const auto q = ScanLike(m, 300, 0.02, rng);
  auto index = Index(m, /*compact=*/false);
  std::vector<ClosestPoint> first, second;
  testing::WithThreads(4, [&] { first = index->QueryBatch(q); });
  const size_t after_first = index->neighbourhoods_built();
  EXPECT_LT(after_first, q.size() / 10);
  testing::WithThreads(4, [&] { second = index->QueryBatch(q); });
  EXPECT_GT(index->neighbourhoods_built(), after_first);
  EXPECT_LT(index->neighbourhoods_built(), 5 * q.size());
  ExpectMatchesBruteForce(m, q, first, std::numeric_limits<double>::infinity());
  ExpectMatchesBruteForce(m, q, second, std::numeric_limits<double>::infinity());
}

TEST(ClosestPointIndex, RejectsBadMeshesAndIgnoresNanQueries) {
  EXPECT_EQ(ClosestPointIndex::Build(TriangleMesh()).status().code(), StatusCode::kInvalidArgument);
  TriangleMesh bad = testing::Box(Vec3(0, 0, 0), Vec3(1, 1, 1));
  bad.faces.emplace_back(0, 1, 99);
  EXPECT_EQ(ClosestPointIndex::Build(bad).status().code(), StatusCode::kInvalidArgument);
  TriangleMesh nan = testing::Box(Vec3(0, 0, 0), Vec3(1, 1, 1));
  nan.vertices[3].x() = std::nan("");
  EXPECT_EQ(ClosestPointIndex::Build(nan).status().code(), StatusCode::kInvalidArgument);
  auto index = Index(testing::Box(Vec3(0, 0, 0), Vec3(1, 1, 1)));
  const std::vector<Vec3> q = {Vec3(std::nan(""), 0, 0), Vec3(2, 0.5, 0.5)};
  const auto r = index->QueryBatch(q);
  EXPECT_FALSE(r[0].found());
  EXPECT_DOUBLE_EQ(r[1].distance(), 1.0);
  EXPECT_GT(index->stats().bvh_bytes, 0u);
}

TEST(MortonOrder, IsAPermutationAndLocal) {
  std::mt19937 rng(8);
  std::uniform_real_distribution<double> u(0, 100);
  std::vector<Vec3> p(10000);
  for (Vec3& v : p) v = Vec3(u(rng), u(rng), u(rng));
  const auto order = spatial::MortonOrder(p);
  std::vector<uint32_t> sorted = order;
  std::sort(sorted.begin(), sorted.end());
  for (uint32_t i = 0; i < sorted.size(); ++i) ASSERT_EQ(sorted[i], i);
  double along = 0, random = 0;
  for (size_t i = 1; i < p.size(); ++i) {
    along += (p[order[i]] - p[order[i - 1]]).norm();
    random += (p[i] - p[i - 1]).norm();
  }
  EXPECT_LT(along, 0.2 * random);
}

TEST(MortonOrder, StableAcrossManyChunks) {
  // 100k points on 10 positions (more keys than one counting chunk): equal codes keep input
  // order, and the order does not depend on the thread count.
  std::vector<Vec3> p(100000);
  for (size_t i = 0; i < p.size(); ++i) p[i] = Vec3(double((i * 7) % 10), 0.5 * double(i % 3), 0);
  std::vector<uint32_t> one, many;
  testing::WithThreads(1, [&] { one = spatial::MortonOrder(p); });
  testing::WithThreads(4, [&] { many = spatial::MortonOrder(p); });
  EXPECT_EQ(one, many);
  for (size_t k = 1; k < one.size(); ++k) {
    if (p[one[k]] == p[one[k - 1]]) {
      ASSERT_LT(one[k - 1], one[k]) << k;
    }
  }
  std::vector<uint32_t> sorted = one;
  std::sort(sorted.begin(), sorted.end());
  for (uint32_t i = 0; i < sorted.size(); ++i) ASSERT_EQ(sorted[i], i);
}

// The build of a large mesh's index stops when its cancel token fires: before it starts, and
// fired from another thread while it runs (the job's cancel, drain or time limit while a mesh
// loads). Either way CANCELLED, never an index.
TEST(ClosestPointIndex, ABuildStopsWhenItsTokenFires) {
  const TriangleMesh m = testing::Torus(50, 12, 1000, 500);  // 1M triangles
  CancelToken fired;
  fired.Cancel();
  spatial::IndexSettings s;
  s.cancel = &fired;
  auto r = ClosestPointIndex::Build(m, s);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kCancelled);
  for (int delay_ms : {1, 30, 150}) {
    CancelToken later;
    s.cancel = &later;
    std::thread t([&] {
      std::this_thread::sleep_for(std::chrono::milliseconds(delay_ms));
      later.Cancel();
    });
    auto built = ClosestPointIndex::Build(m, s);
    t.join();
    // Only a build that finished before the token fired may return an index.
    if (built.ok()) {
      EXPECT_GE((*built)->stats().build_seconds, delay_ms / 1000.0) << delay_ms;
    } else {
      EXPECT_EQ(built.status().code(), StatusCode::kCancelled) << built.status().ToString();
    }
  }
  CancelToken idle;
  s.cancel = &idle;
  EXPECT_TRUE(ClosestPointIndex::Build(m, s).ok());
}

}  // namespace
}  // namespace deltavol
