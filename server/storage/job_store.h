// Durable job records. An interface, so that a shared SQL backend can sit beside the embedded
// SQLite one. Records are deltavol.v1.Job messages; the store indexes state, priority, order,
// request id, cache key and labels.
#pragma once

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

class JobStore {
 public:
  virtual ~JobStore() = default;

  // Stores a new job (request.request_id may be empty). If a job with the same non-empty
  // request_id exists, stores nothing and returns that job instead. If the job is QUEUED and
  // `max_queued` jobs already are (checked in the same transaction), stores nothing, sets
  // *queue_full and returns RESOURCE_EXHAUSTED (a full disk is RESOURCE_EXHAUSTED too, without
  // *queue_full: only a full queue is worth retrying soon).
  virtual StatusOr<v1::Job> Insert(const v1::Job& job, int64_t max_queued, bool* queue_full) = 0;
  // NOT_FOUND for an unknown id.
  virtual StatusOr<v1::Job> Get(const std::string& id) = 0;
  // Replaces a job's record if its stored state and attempt equal the expected ones (fencing:
  // a stale worker cannot overwrite a newer attempt). FAILED_PRECONDITION otherwise.
  virtual Status Update(const v1::Job& job, v1::JobState expected_state, int expected_attempt) = 0;
  // The next queued job (highest priority, then oldest), marked RUNNING with attempt + 1 and
  // start_time now, or nullopt.
  virtual StatusOr<std::optional<v1::Job>> ClaimNext() = 0;
  virtual StatusOr<int64_t> CountInState(v1::JobState state) = 0;
  // The newest SUCCEEDED job with this cache key, if any.
  virtual StatusOr<std::optional<v1::Job>> FindSucceeded(const std::string& cache_key) = 0;
  virtual StatusOr<ListPage> List(const ListQuery& query) = 0;
  // All jobs in a state (startup recovery).
  virtual StatusOr<std::vector<v1::Job>> AllInState(v1::JobState state) = 0;
};

}  // namespace deltavol::server
