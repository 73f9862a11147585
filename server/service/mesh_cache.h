// In-memory cache of prepared reference meshes (parsed, welded, BVH built), keyed by mesh digest
// and the settings that shape the preparation, LRU within a memory budget: a queue of scans of
// one part builds its BVH once. A key being built is built once; other jobs wait for it.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <functional>
#include <list>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <string>

#include "common/cancel.h"
#include "pipeline/repair.h"

namespace deltavol::server {

class MeshCache {
 public:
  using Mesh = std::shared_ptr<const pipeline::PreparedMesh>;
  using Builder = std::function<StatusOr<Mesh>()>;

  // budget_bytes = 0 disables the cache (every job builds its own).
  explicit MeshCache(uint64_t budget_bytes) : budget_(budget_bytes) {}

  // The cached mesh (*hit = true) or a new one from `build`, cached if it fits the budget
  // (least recently used entries are evicted to make room). Errors of `build` are not cached:
  // a job waiting for another's build of the key builds it itself if that one failed or was
  // cancelled. CANCELLED once `cancel` fires while waiting for another job's build.
  StatusOr<Mesh> GetOrBuild(const std::string& key, const Builder& build, bool* hit,
                            const CancelToken* cancel = nullptr);

  struct Stats {
    uint64_t hits = 0, misses = 0, evictions = 0, entries = 0, bytes = 0;
  };
  Stats stats() const;

 private:
  struct Entry {
    Mesh mesh;
    uint64_t bytes = 0;
    std::list<std::string>::iterator lru;
  };
  void Insert(const std::string& key, Mesh mesh);  // needs mu_

  const uint64_t budget_;
  mutable std::mutex mu_;
  std::condition_variable built_;
  std::list<std::string> lru_;  // most recent first
  std::map<std::string, Entry> entries_;
  std::set<std::string> building_;
  Stats stats_;
};

}  // namespace deltavol::server
