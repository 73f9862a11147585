// The BVH cache of prepared reference meshes: hits, LRU eviction within the budget, disabled
// with budget 0, errors never cached.
#include "service/mesh_cache.h"

#include <gtest/gtest.h>

#include "io/writers.h"
#include "spatial/closest_point_index.h"
#include "support/shapes.h"

namespace deltavol::server {
namespace {

MeshCache::Builder Builder(const std::string& stl, int* calls) {
  return [stl, calls]() -> StatusOr<MeshCache::Mesh> {
    ++*calls;
    return pipeline::PrepareMesh(stl, "part.stl", io::MeshFormat::kAuto, {}, {});
  };
}

TEST(MeshCache, HitsEvictsLeastRecentlyUsedAndNeverCachesErrors) {
  const std::string a = io::EncodeStlBinary(testing::IcoSphere(Vec3(20, 0, 0), 5, 3));
  const std::string b = io::EncodeStlBinary(testing::IcoSphere(Vec3(0, 0, 0), 5, 3));
  int calls = 0;
  bool hit = false;
  auto probe = pipeline::PrepareMesh(b, "b.stl", io::MeshFormat::kAuto, {}, {});
  ASSERT_TRUE(probe.ok());
  const uint64_t big = (*probe)->memory_bytes();
  ASSERT_GT(big, 0u);

  MeshCache cache(big + big / 2);  // room for one of the two spheres, not for both
  auto m1 = cache.GetOrBuild("a", Builder(a, &calls), &hit);
  ASSERT_TRUE(m1.ok());
  EXPECT_FALSE(hit);
  auto m2 = cache.GetOrBuild("a", Builder(a, &calls), &hit);
  EXPECT_TRUE(hit);
  EXPECT_EQ(m1->get(), m2->get());
  EXPECT_EQ(calls, 1);
  ASSERT_TRUE(cache.GetOrBuild("b", Builder(b, &calls), &hit).ok());  // evicts "a"
  EXPECT_FALSE(hit);
  EXPECT_EQ(cache.stats().evictions, 1u);
  EXPECT_LE(cache.stats().bytes, big + big / 2);
  ASSERT_TRUE(cache.GetOrBuild("a", Builder(a, &calls), &hit).ok());
  EXPECT_FALSE(hit);
  EXPECT_EQ(calls, 3);

  int failing = 0;
  auto bad = [&]() -> StatusOr<MeshCache::Mesh> {
    ++failing;
    return InvalidArgumentError("not a mesh");
  };
  EXPECT_FALSE(cache.GetOrBuild("bad", bad, &hit).ok());
  EXPECT_FALSE(cache.GetOrBuild("bad", bad, &hit).ok());
  EXPECT_EQ(failing, 2);

  MeshCache off(0);  // disabled: every job builds its own
  ASSERT_TRUE(off.GetOrBuild("a", Builder(a, &calls), &hit).ok());
  ASSERT_TRUE(off.GetOrBuild("a", Builder(a, &calls), &hit).ok());
  EXPECT_FALSE(hit);
  EXPECT_EQ(off.stats().misses, 2u);
}

}  // namespace
}  // namespace deltavol::server
