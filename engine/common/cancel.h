// Cancellation and progress reporting for long-running engine work.
#pragma once

#include <atomic>
#include <functional>
#include <string_view>

namespace deltavol {

// Set from any thread; stages check it between blocks of work and return CANCELLED.
class CancelToken {
 public:
  void Cancel() { cancelled_.store(true, std::memory_order_relaxed); }
  bool cancelled() const { return cancelled_.load(std::memory_order_relaxed); }

 private:
  std::atomic<bool> cancelled_{false};
};

// stage: short name ("registration"); fraction: overall progress in [0, 1].
using ProgressFn = std::function<void(std::string_view stage, double fraction)>;

}  // namespace deltavol
