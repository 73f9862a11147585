// Change notifications for jobs, for Watch streams. A listener is a callback that a job changed;
// it reads the job itself (the notification carries no data, so a slow reader just skips
// intermediate states). Callbacks run on the notifying thread, outside the hub's lock; they must
// not block.
#pragma once

#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

namespace deltavol::server {

class JobEvents {
 public:
  // The listener stays registered while the returned handle lives.
  using Handle = std::shared_ptr<std::function<void()>>;
  Handle Subscribe(const std::string& job_id, std::function<void()> on_change);
  void Notify(const std::string& job_id);
  // Every listener: with a shared store, jobs also change on other replicas, which this hub
  // does not hear of; the scheduler calls this every heartbeat so that watchers re-read them.
  void NotifyAll();
  // Server shutdown: every listener is called once more and closed() turns true.
  void CloseAll();
  bool closed() const;

 private:
  mutable std::mutex mu_;
  bool closed_ = false;
  std::multimap<std::string, std::weak_ptr<std::function<void()>>> listeners_;
};

}  // namespace deltavol::server
