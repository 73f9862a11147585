// Durable job records. An interface with two implementations: the embedded SQLite store (one
// process) and a PostgreSQL store that several deltavold replicas share (docs/scale-out.md).
// Records are deltavol.v1.Job messages; the store indexes state, priority, order, request id,
// cache key and labels, and keeps each running job's lease.
//
// Leases and fencing: ClaimNext gives the claimer a lease (owner, expiry) and a fencing token
// that no other claim of any job ever gets again. The claimer renews the lease while it works
// (Renew) and commits its result with Update(..., fence): a worker whose lease ran out (it was
// paused, partitioned or killed) and whose job was rescued (RescueExpired) and perhaps claimed
// again can neither renew nor commit: its token is no longer the job's.
#pragma once

#include <chrono>
#include <optional>
#include <string>
#include <vector>

#include "common/status.h"
#include "deltavol/v1/jobs.pb.h"

namespace deltavol::server {

struct ListQuery {
  std::vector<v1::JobState> states;                         // any of; empty = all
  std::vector<std::pair<std::string, std::string>> labels;  // all of
  int limit = 50;
  int64_t before_seq = 0;  // 0 = from the newest; else only jobs older than this position
};

struct ListPage {
  std::vector<v1::Job> jobs;
  int64_t next_before_seq = 0;  // 0 = no more
};

struct Lease {
  std::string owner;                          // the claiming process (host, pid, start time)
  std::chrono::milliseconds duration{30000};  // from the store's clock at claim / renewal
};

struct Claim {
  v1::Job job;        // RUNNING, attempt + 1, start_time now
  int64_t fence = 0;  // > 0, unique over all claims of this store
};

class JobStore {
 public:
  virtual ~JobStore() = default;

  // Other processes may use this store at the same time (a shared database): RUNNING jobs found
  // at start may belong to a live replica, so only expired leases are rescued.
  virtual bool shared() const = 0;

  // Stores a new job (request.request_id may be empty). If a job with the same non-empty
  // request_id exists, stores nothing and returns that job instead. If the job is QUEUED and
  // `max_queued` jobs already are (checked in the same transaction), stores nothing, sets
  // *queue_full and returns RESOURCE_EXHAUSTED (a full disk is RESOURCE_EXHAUSTED too, without
  // *queue_full: only a full queue is worth retrying soon).
  virtual StatusOr<v1::Job> Insert(const v1::Job& job, int64_t max_queued, bool* queue_full) = 0;
  // NOT_FOUND for an unknown id.
  virtual StatusOr<v1::Job> Get(const std::string& id) = 0;
  // Replaces a job's record if its stored state and attempt equal the expected ones and, when
  // `fence` > 0, the job is still held by that claim. FAILED_PRECONDITION otherwise. A job that
  // leaves RUNNING loses its lease and its cancel request.
  virtual Status Update(const v1::Job& job, v1::JobState expected_state, int expected_attempt,
                        int64_t fence = 0) = 0;
  // The next queued job (highest priority, then oldest), marked RUNNING with attempt + 1 and
  // start_time now, leased to `lease.owner`; nullopt when none is queued. Concurrent claimers
  // (threads or replicas) never get the same job.
  virtual StatusOr<std::optional<Claim>> ClaimNext(const Lease& lease) = 0;
  // Extends the lease of the claim `fence` of job `id` by lease.duration from now, and stores
  // the job's live stage and progress (Get and List show them while it runs, on every replica).
  // FAILED_PRECONDITION when the claim is no longer the job's (rescued, finished). Sets
  // *cancel_requested when a client asked, through any replica, to cancel the job.
  virtual Status Renew(const std::string& id, int64_t fence, const Lease& lease,
                       const std::string& stage, double progress, bool* cancel_requested) = 0;
  // A RUNNING job: marks it for cancellation (its worker sees it at its next renewal) and returns
  // it. Any other state: returns the job unchanged. NOT_FOUND for an unknown id.
  virtual StatusOr<v1::Job> RequestCancel(const std::string& id) = 0;
  // RUNNING jobs whose lease expired: QUEUED again, or FAILED once they used max_attempts
  // attempts (a poison input never crash-loops the replicas). Returns the jobs as stored.
  virtual StatusOr<std::vector<v1::Job>> RescueExpired(int max_attempts) = 0;
  // Waits up to `timeout` for another process to announce new work (PostgreSQL LISTEN/NOTIFY);
  // true if it did. Stores without such announcements return false at once.
  virtual bool WaitForWork(std::chrono::milliseconds timeout) = 0;

  virtual StatusOr<int64_t> CountInState(v1::JobState state) = 0;
  // (state, priority, jobs) for every pair present (metrics: queue depth).
  struct Count {
    v1::JobState state;
    int priority;
    int64_t jobs;
  };
  virtual StatusOr<std::vector<Count>> CountByStateAndPriority() = 0;
  // The newest SUCCEEDED job with this cache key, if any.
  virtual StatusOr<std::optional<v1::Job>> FindSucceeded(const std::string& cache_key) = 0;
  virtual StatusOr<ListPage> List(const ListQuery& query) = 0;
  // All jobs in a state (startup recovery of an unshared store).
  virtual StatusOr<std::vector<v1::Job>> AllInState(v1::JobState state) = 0;
};

// Shared by the stores: a claimed job (RUNNING, attempt + 1, start_time now, stage "starting"),
// and a job whose worker stopped (QUEUED again, or FAILED with INTERNAL once `attempt` reached
// max_attempts).
void MarkClaimed(v1::Job* job);
void MarkRescued(v1::Job* job, int max_attempts);

}  // namespace deltavol::server
