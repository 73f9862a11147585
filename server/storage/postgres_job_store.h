// A job store that several deltavold replicas share: PostgreSQL through libpq (docs/scale-out.md).
//   - Claims take the next queued row with FOR UPDATE SKIP LOCKED: concurrent claimers never
//     wait for each other and never get the same job.
//   - Leases expire on the database's clock (now()), so the replicas' clocks need not agree.
//   - Fencing tokens come from one sequence (deltavol_fences): a claim's token is never reused.
//   - New work is announced with NOTIFY deltavol_work; idle workers LISTEN on their own
//     connection (WaitForWork) and poll only as a fallback.
//   - The schema is versioned (deltavol_schema); migrations run at Open under an advisory lock,
//     so replicas that start together migrate once. A schema newer than this binary's is
//     FAILED_PRECONDITION.
// Tables are prefixed deltavol_ and may share a database with others. One connection per store
// behind a mutex (plus the listener's); a lost connection is re-established on the next call,
// and a call that finds the database unreachable returns UNAVAILABLE (the scheduler retries,
// Submit's client retries with its request id, which dedupes).
#pragma once

#include <memory>
#include <mutex>
#include <string>

#include "storage/job_store.h"

struct pg_conn;

namespace deltavol::server {

class PostgresJobStore : public JobStore {
 public:
  // `url`: a libpq connection URI (postgres://user:password@host:port/db?...) or key=value
  // string. INVALID_ARGUMENT for a malformed one, UNAVAILABLE when the server cannot be reached
  // or refuses the login, FAILED_PRECONDITION for a newer schema.
  static StatusOr<std::unique_ptr<PostgresJobStore>> Open(const std::string& url);
  ~PostgresJobStore() override;

  bool shared() const override { return true; }
  StatusOr<v1::Job> Insert(const v1::Job& job, int64_t max_queued, bool* queue_full) override;
  StatusOr<v1::Job> Get(const std::string& id) override;
  Status Update(const v1::Job& job, v1::JobState expected_state, int expected_attempt,
                int64_t fence = 0) override;
  StatusOr<std::optional<Claim>> ClaimNext(const Lease& lease) override;
  Status Renew(const std::string& id, int64_t fence, const Lease& lease, const std::string& stage,
               double progress, bool* cancel_requested) override;
  StatusOr<v1::Job> RequestCancel(const std::string& id) override;
  StatusOr<std::vector<v1::Job>> RescueExpired(int max_attempts) override;
  bool WaitForWork(std::chrono::milliseconds timeout) override;
  StatusOr<int64_t> CountInState(v1::JobState state) override;
  StatusOr<std::vector<Count>> CountByStateAndPriority() override;
  StatusOr<std::optional<v1::Job>> FindSucceeded(const std::string& cache_key) override;
  StatusOr<ListPage> List(const ListQuery& query) override;
  StatusOr<std::vector<v1::Job>> AllInState(v1::JobState state) override;

  // The URL without its password (for logs).
  static std::string Redacted(const std::string& url);

 private:
  explicit PostgresJobStore(std::string url) : url_(std::move(url)) {}
  Status Connected();  // needs mu_: (re)connects conn_ if needed
  Status Migrate();
  StatusOr<v1::Job> GetLocked(const std::string& id);  // needs mu_, connected

  const std::string url_;
  std::mutex mu_;
  pg_conn* conn_ = nullptr;
  std::mutex listen_mu_;
  pg_conn* listen_ = nullptr;  // LISTEN deltavol_work
};

}  // namespace deltavol::server
