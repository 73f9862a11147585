// The BVH cache of prepared reference meshes: hits, LRU eviction within the budget, disabled
// with budget 0, errors never cached.
#include "service/mesh_cache.h"

#include <gtest/gtest.h>

#include <condition_variable>
#include <mutex>
#include <thread>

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

// A job waiting for another job's build of the same mesh stops when it is cancelled (it waited
// for the whole build before); the build goes on for the job that started it.
TEST(MeshCache, AWaiterStopsWhenCancelled) {
  const std::string a = io::EncodeStlBinary(testing::IcoSphere(Vec3(0, 0, 0), 5, 3));
  MeshCache cache(1 << 30);
  std::mutex mu;
  std::condition_variable cv;
  bool started = false, release = false;
  std::thread builder([&] {
    bool hit = false;
    auto m = cache.GetOrBuild(
        "a",
        [&]() -> StatusOr<MeshCache::Mesh> {
          {
            std::unique_lock<std::mutex> lock(mu);
            started = true;
            cv.notify_all();
            cv.wait(lock, [&] { return release; });
          }
          return pipeline::PrepareMesh(a, "a.stl", io::MeshFormat::kAuto, {}, {});
        },
        &hit);
    EXPECT_TRUE(m.ok());
  });
  {
    std::unique_lock<std::mutex> lock(mu);
    cv.wait(lock, [&] { return started; });
  }
  CancelToken cancel;
  cancel.Cancel();
  int calls = 0;
  bool hit = false;
  auto waited = cache.GetOrBuild("a", Builder(a, &calls), &hit, &cancel);
  EXPECT_EQ(waited.status().code(), StatusCode::kCancelled);
  EXPECT_EQ(calls, 0);
  {
    std::lock_guard<std::mutex> lock(mu);
    release = true;
  }
  cv.notify_all();
  builder.join();
  EXPECT_TRUE(cache.GetOrBuild("a", Builder(a, &calls), &hit).ok());
  EXPECT_TRUE(hit);
}

}  // namespace
}  // namespace deltavol::server
