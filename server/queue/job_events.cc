#include "queue/job_events.h"

namespace deltavol::server {

JobEvents::Handle JobEvents::Subscribe(const std::string& job_id, std::function<void()> on_change) {
  auto handle = std::make_shared<std::function<void()>>(std::move(on_change));
  std::lock_guard<std::mutex> lock(mu_);
  // Drop expired listeners of this job while here, so the map does not grow with dead watchers.
  auto [begin, end] = listeners_.equal_range(job_id);
  for (auto it = begin; it != end;)
    it = it->second.expired() ? listeners_.erase(it) : std::next(it);
  listeners_.emplace(job_id, handle);
  return handle;
}

void JobEvents::Notify(const std::string& job_id) {
  std::vector<Handle> live;
  {
    std::lock_guard<std::mutex> lock(mu_);
    auto [begin, end] = listeners_.equal_range(job_id);
    for (auto it = begin; it != end;) {
      if (auto h = it->second.lock()) {
        live.push_back(std::move(h));
        ++it;
      } else {
        it = listeners_.erase(it);
      }
    }
  }
  for (const Handle& h : live) (*h)();
}

void JobEvents::NotifyAll() {
  std::vector<Handle> live;
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (auto it = listeners_.begin(); it != listeners_.end();) {
      if (auto h = it->second.lock()) {
        live.push_back(std::move(h));
        ++it;
      } else {
        it = listeners_.erase(it);
      }
    }
  }
  for (const Handle& h : live) (*h)();
}

void JobEvents::CloseAll() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    closed_ = true;
  }
  NotifyAll();
  std::lock_guard<std::mutex> lock(mu_);
  listeners_.clear();
}

bool JobEvents::closed() const {
  std::lock_guard<std::mutex> lock(mu_);
  return closed_;
}

}  // namespace deltavol::server
