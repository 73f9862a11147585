// The embedded job store: one SQLite database (WAL, synchronous=FULL: a job acknowledged by
// Submit survives a power loss). One connection behind a mutex; SQLite on a local disk only, one
// process (deltavold holds the data dir's lock). Leases use the system clock.
#pragma once

#include <memory>
#include <mutex>
#include <string>

#include "storage/job_store.h"

struct sqlite3;

namespace deltavol::server {

class SqliteJobStore : public JobStore {
 public:
  // Opens or creates `path` and its schema. INVALID_ARGUMENT if it cannot be opened.
  static StatusOr<std::unique_ptr<SqliteJobStore>> Open(const std::string& path);
  ~SqliteJobStore() override;

  bool shared() const override { return false; }
  StatusOr<v1::Job> Insert(const v1::Job& job, int64_t max_queued, bool* queue_full) override;
  StatusOr<v1::Job> Get(const std::string& id) override;
  Status Update(const v1::Job& job, v1::JobState expected_state, int expected_attempt,
                int64_t fence = 0) override;
  StatusOr<std::optional<Claim>> ClaimNext(const Lease& lease) override;
  Status Renew(const std::string& id, int64_t fence, const Lease& lease, const std::string& stage,
               double progress, bool* cancel_requested) override;
  StatusOr<v1::Job> RequestCancel(const std::string& id) override;
  StatusOr<std::vector<v1::Job>> RescueExpired(int max_attempts) override;
  bool WaitForWork(std::chrono::milliseconds) override { return false; }
  StatusOr<int64_t> CountInState(v1::JobState state) override;
  StatusOr<std::vector<Count>> CountByStateAndPriority() override;
  StatusOr<std::optional<v1::Job>> FindSucceeded(const std::string& cache_key) override;
  StatusOr<ListPage> List(const ListQuery& query) override;
  StatusOr<std::vector<v1::Job>> AllInState(v1::JobState state) override;

 private:
  explicit SqliteJobStore(sqlite3* db) : db_(db) {}
  Status Migrate(const std::string& path);             // to kSchemaVersion, in one transaction
  StatusOr<v1::Job> GetLocked(const std::string& id);  // needs mu_
  std::mutex mu_;
  sqlite3* db_;
};

}  // namespace deltavol::server
