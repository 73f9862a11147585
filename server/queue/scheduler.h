// The job scheduler: a durable priority queue (the JobStore is the queue: highest priority first,
// FIFO within a priority) feeding a fixed number of worker threads. gRPC handlers only call the
// non-blocking methods here; geometry runs on the workers.
//
// Guarantees: a job accepted by Enqueue is stored before it returns; a job RUNNING when the
// daemon died is queued again (or failed, after max_attempts such attempts: a poison input never
// crash-loops the daemon): by Start for an unshared store, and once its lease expires for a
// shared one (several replicas: docs/scale-out.md); cancellation and per-job timeouts reach a
// running job through its CancelToken (a cancel sent to another replica through the store, seen
// at the next lease renewal); failed attempts with transient codes (INTERNAL, UNKNOWN, ABORTED,
// RESOURCE_EXHAUSTED, UNAVAILABLE) are retried up to max_attempts, then the job fails with the
// last error kept. A worker whose lease was lost stops its job and commits nothing (fencing).
#pragma once

#include <chrono>
#include <condition_variable>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "common/cancel.h"
#include "common/log.h"
#include "common/status.h"
#include "queue/job_events.h"
#include "storage/job_store.h"

namespace spdlog {
class logger;
}

namespace deltavol::server {

// The longest job time limit (s), requested or default (--job-timeout): about 3 years; a
// deadline much past it would overflow the steady clock's nanoseconds.
inline constexpr int64_t kMaxTimeoutSeconds = 100'000'000;

struct SchedulerOptions {
  int workers = 1;                      // jobs running at once
  int64_t max_queued = 1000;            // Enqueue fails RESOURCE_EXHAUSTED beyond this
  int max_attempts = 3;                 // attempts per job (crashes and transient errors)
  int64_t default_timeout_s = 3600;     // per job, unless the request sets one
  std::chrono::milliseconds poll{500};  // workers re-check the store this often when idle
  // Shared stores only: a claim's lease, renewed every `heartbeat` (which also bounds how late
  // a cancel sent through another replica is seen); expired leases are rescued every
  // `heartbeat` too. `owner` names this process in the store.
  std::chrono::milliseconds lease{30000};
  std::chrono::milliseconds heartbeat{500};
  std::string owner = "deltavold";
};

// Runs one attempt of a job: fills out->result and out->mesh_cache_hit. A non-OK status fails
// the attempt; CANCELLED when `cancel` fired.
using Executor = std::function<Status(const v1::Job& job, const CancelToken& cancel,
                                      const ProgressFn& progress, v1::Job* out)>;

class Scheduler {
 public:
  Scheduler(JobStore* store, JobEvents* events, Executor executor, SchedulerOptions options);
  ~Scheduler();
  Scheduler(const Scheduler&) = delete;
  Scheduler& operator=(const Scheduler&) = delete;

  // Recovers jobs left RUNNING by a previous process, then starts the workers.
  Status Start();

  // Stores `job` (QUEUED, or already SUCCEEDED for a result-cache hit). Returns the stored job:
  // the existing one for a repeated request_id. UNAVAILABLE while draining; RESOURCE_EXHAUSTED
  // with *queue_full set when the queue is full.
  StatusOr<v1::Job> Enqueue(const v1::Job& job, bool* queue_full);
  // The stored job with the live stage and progress of a running one.
  StatusOr<v1::Job> Get(const std::string& id);
  // QUEUED -> CANCELLED at once; RUNNING: the token fires, the worker ends it CANCELLED.
  // Finished jobs are returned unchanged.
  StatusOr<v1::Job> Cancel(const std::string& id);
  StatusOr<ListPage> List(const ListQuery& query);
  // The newest SUCCEEDED job with this result-cache key.
  StatusOr<std::optional<v1::Job>> FindCached(const std::string& cache_key) {
    return store_->FindSucceeded(cache_key);
  }

  // Stops claiming jobs (Enqueue turns UNAVAILABLE), waits for running jobs until `deadline`,
  // then cancels the rest and queues them again (not counted as an attempt); joins the threads.
  void Drain(std::chrono::steady_clock::time_point deadline);
  bool draining() const;
  int running() const;

 private:
  enum class Reason { kNone, kUser, kTimeout, kDrain, kLost };
  struct Running {
    std::shared_ptr<CancelToken> token;
    int64_t fence = 0;
    Reason reason = Reason::kNone;
    std::chrono::steady_clock::time_point deadline;
    int64_t timeout_s = 0;
    std::string stage;
    double progress = 0;
    LogFields log;  // the job's id and trace (common/log.h)
  };

  void WorkerLoop();
  void WatchdogLoop();
  void ListenLoop();
  void Heartbeat();  // renews leases, sees remote cancels, rescues expired leases
  void RunOne(v1::Job job, int64_t fence, std::shared_ptr<CancelToken> token);
  // The attempt's final record in *out (state, error, finish time) for its status and why it
  // stopped; returns the outcome for the log (*info: at info level, else warn).
  std::string Settle(const Status& st, Reason reason, int attempt, int64_t timeout_s,
                     double seconds, v1::Job* out, bool* info) const;
  // Stores the attempt's record under its fence (retrying while a shared store is unreachable
  // and the lease lasts) and removes the job from running_; the store's status.
  Status Commit(const v1::Job& out, Reason reason, int attempt, int64_t fence);
  void Overlay(v1::Job* job) const;  // needs mu_

  JobStore* store_;
  JobEvents* events_;
  Executor executor_;
  SchedulerOptions options_;
  std::shared_ptr<spdlog::logger> log_;

  mutable std::mutex mu_;
  std::condition_variable work_cv_;  // new work or draining
  std::condition_variable idle_cv_;  // a running job finished
  bool draining_ = false;
  bool started_ = false;
  std::map<std::string, Running> running_;
  std::vector<std::thread> workers_;
  std::thread watchdog_;
  std::thread listener_;  // shared stores: LISTEN for work announced by other replicas
};

}  // namespace deltavol::server
