#include "service/mesh_cache.h"

#include <chrono>

namespace deltavol::server {

StatusOr<MeshCache::Mesh> MeshCache::GetOrBuild(const std::string& key, const Builder& build,
                                                bool* hit, const CancelToken* cancel) {
  *hit = false;
  if (budget_ == 0) {
    std::lock_guard<std::mutex> lock(mu_);
    ++stats_.misses;
  } else {
    std::unique_lock<std::mutex> lock(mu_);
    while (building_.count(key)) {
      if (cancel && cancel->cancelled()) return CancelledError("job cancelled");
      built_.wait_for(lock, std::chrono::milliseconds(50));
    }
    if (auto it = entries_.find(key); it != entries_.end()) {
      lru_.splice(lru_.begin(), lru_, it->second.lru);
      ++stats_.hits;
      *hit = true;
      return it->second.mesh;
    }
    ++stats_.misses;
    building_.insert(key);
  }
  StatusOr<Mesh> mesh = InternalError("mesh preparation did not run");
  try {
    mesh = build();
  } catch (...) {
    std::lock_guard<std::mutex> lock(mu_);
    building_.erase(key);
    built_.notify_all();
    throw;
  }
  if (budget_ == 0) return mesh;
  std::lock_guard<std::mutex> lock(mu_);
  building_.erase(key);
  if (mesh.ok()) Insert(key, *mesh);
  built_.notify_all();
  return mesh;
}

void MeshCache::Insert(const std::string& key, Mesh mesh) {
  const uint64_t bytes = mesh->memory_bytes();
  if (bytes > budget_) return;
  while (!lru_.empty() && stats_.bytes + bytes > budget_) {
    auto it = entries_.find(lru_.back());
    stats_.bytes -= it->second.bytes;
    entries_.erase(it);
    lru_.pop_back();
    ++stats_.evictions;
  }
  lru_.push_front(key);
  entries_[key] = Entry{std::move(mesh), bytes, lru_.begin()};
  stats_.bytes += bytes;
  stats_.entries = entries_.size();
}

MeshCache::Stats MeshCache::stats() const {
  std::lock_guard<std::mutex> lock(mu_);
  Stats s = stats_;
  s.entries = entries_.size();
  return s;
}

}  // namespace deltavol::server
