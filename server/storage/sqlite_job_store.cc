#include "storage/sqlite_job_store.h"

#include <sqlite3.h>

#include <chrono>
#include <iterator>

namespace deltavol::server {
namespace {

// Versioned schema (PRAGMA user_version): migration k takes a database from version k to k + 1.
// Version 0 is a new file or one from before versioning (whose tables are migration 0's).
constexpr const char* kMigrations[] = {
    R"sql(
CREATE TABLE IF NOT EXISTS jobs (
  seq INTEGER PRIMARY KEY AUTOINCREMENT,  -- submission order (FIFO within a priority)
  id TEXT NOT NULL UNIQUE,
  state INTEGER NOT NULL,                 -- deltavol.v1.JobState
  priority INTEGER NOT NULL,
  attempt INTEGER NOT NULL,
  request_id TEXT UNIQUE,                 -- NULL when the client gave none
  cache_key TEXT NOT NULL,
  job BLOB NOT NULL                       -- deltavol.v1.Job, serialized
);
CREATE INDEX IF NOT EXISTS jobs_queue ON jobs (state, priority DESC, seq);
CREATE INDEX IF NOT EXISTS jobs_cache ON jobs (cache_key, state);
CREATE TABLE IF NOT EXISTS labels (
  seq INTEGER NOT NULL REFERENCES jobs (seq),
  key TEXT NOT NULL,
  value TEXT NOT NULL,
  PRIMARY KEY (seq, key)
);
CREATE INDEX IF NOT EXISTS labels_kv ON labels (key, value, seq);
)sql",
    R"sql(
ALTER TABLE jobs ADD COLUMN fence INTEGER NOT NULL DEFAULT 0;         -- the claim holding it
ALTER TABLE jobs ADD COLUMN lease_owner TEXT;
ALTER TABLE jobs ADD COLUMN lease_expires_ms INTEGER;                 -- Unix time, ms
ALTER TABLE jobs ADD COLUMN cancel_requested INTEGER NOT NULL DEFAULT 0;
ALTER TABLE jobs ADD COLUMN stage TEXT;                               -- live, while RUNNING
ALTER TABLE jobs ADD COLUMN progress REAL;
CREATE INDEX jobs_lease ON jobs (state, lease_expires_ms);
CREATE TABLE counters (name TEXT PRIMARY KEY, value INTEGER NOT NULL);
INSERT INTO counters VALUES ('fence', 0);
)sql",
};
constexpr int kSchemaVersion = static_cast<int>(std::size(kMigrations));

int64_t NowMs() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

// One prepared statement; finalized on scope exit.
class Stmt {
 public:
  Stmt(sqlite3* db, const char* sql) : db_(db) {
    rc_ = sqlite3_prepare_v2(db, sql, -1, &stmt_, nullptr);
  }
  ~Stmt() { sqlite3_finalize(stmt_); }
  Stmt(const Stmt&) = delete;
  Stmt& operator=(const Stmt&) = delete;

  Status prepared() const { return rc_ == SQLITE_OK ? OkStatus() : Error("prepare"); }
  Stmt& Bind(int i, int64_t v) {
    sqlite3_bind_int64(stmt_, i, v);
    return *this;
  }
  Stmt& BindDouble(int i, double v) {
    sqlite3_bind_double(stmt_, i, v);
    return *this;
  }
  Stmt& Bind(int i, const std::string& v) {
    sqlite3_bind_text(stmt_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT);
    return *this;
  }
  Stmt& BindBlob(int i, const std::string& v) {
    sqlite3_bind_blob(stmt_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT);
    return *this;
  }
  Stmt& BindNull(int i) {
    sqlite3_bind_null(stmt_, i);
    return *this;
  }
  // SQLITE_ROW, SQLITE_DONE or an error code.
  int Step() { return rc_ = sqlite3_step(stmt_); }
  Status Run() {
    const int rc = Step();
    return rc == SQLITE_DONE || rc == SQLITE_ROW ? OkStatus() : Error("step");
  }
  int64_t Int(int col) const { return sqlite3_column_int64(stmt_, col); }
  double Double(int col) const { return sqlite3_column_double(stmt_, col); }
  bool IsNull(int col) const { return sqlite3_column_type(stmt_, col) == SQLITE_NULL; }
  std::string Text(int col) const {
    const unsigned char* p = sqlite3_column_text(stmt_, col);
    return p ? std::string(reinterpret_cast<const char*>(p), sqlite3_column_bytes(stmt_, col)) : "";
  }
  std::string Blob(int col) const {
    const void* p = sqlite3_column_blob(stmt_, col);
    return p ? std::string(static_cast<const char*>(p), sqlite3_column_bytes(stmt_, col)) : "";
  }
  int rc() const { return rc_; }

  Status Error(const char* what) const {
    return Status(rc_ == SQLITE_FULL ? StatusCode::kResourceExhausted : StatusCode::kInternal,
                  std::string("job store (SQLite) ") + what + ": " + sqlite3_errmsg(db_));
  }

 private:
  sqlite3* db_;
  sqlite3_stmt* stmt_ = nullptr;
  int rc_ = SQLITE_OK;
};

Status Exec(sqlite3* db, const char* sql) {
  char* err = nullptr;
  if (sqlite3_exec(db, sql, nullptr, nullptr, &err) != SQLITE_OK) {
    std::string msg = err ? err : "unknown error";
    sqlite3_free(err);
    return InternalError(std::string("job store (SQLite): ") + msg + " in: " + sql);
  }
  return OkStatus();
}

StatusOr<v1::Job> Parse(const std::string& bytes) {
  v1::Job job;
  if (!job.ParseFromString(bytes))
    return Status(StatusCode::kDataLoss, "job store: corrupt job record");
  return job;
}

// BEGIN IMMEDIATE ... COMMIT, rolled back if not committed.
class Transaction {
 public:
  explicit Transaction(sqlite3* db) : db_(db) { status_ = Exec(db, "BEGIN IMMEDIATE"); }
  ~Transaction() {
    if (status_.ok() && !done_) (void)Exec(db_, "ROLLBACK");
  }
  const Status& status() const { return status_; }
  Status Commit() {
    done_ = true;
    return Exec(db_, "COMMIT");
  }

 private:
  sqlite3* db_;
  Status status_;
  bool done_ = false;
};

// The row's job with its live stage and progress (columns `job_col` + 1 and + 2, when selected)
// while it runs.
StatusOr<v1::Job> ParseLive(const Stmt& q, int job_col, bool live) {
  DELTAVOL_ASSIGN_OR_RETURN(v1::Job job, Parse(q.Blob(job_col)));
  if (live && job.state() == v1::RUNNING && !q.IsNull(job_col + 1)) {
    job.set_stage(q.Text(job_col + 1));
    job.set_progress(q.Double(job_col + 2));
  }
  return job;
}

StatusOr<std::vector<v1::Job>> Collect(Stmt& q, int job_col, std::vector<int64_t>* seqs,
                                       bool live = false) {
  std::vector<v1::Job> out;
  while (q.Step() == SQLITE_ROW) {
    DELTAVOL_ASSIGN_OR_RETURN(v1::Job job, ParseLive(q, job_col, live));
    out.push_back(std::move(job));
    if (seqs) seqs->push_back(q.Int(0));
  }
  if (q.rc() != SQLITE_DONE) return q.Error("query");
  return out;
}

}  // namespace

StatusOr<std::unique_ptr<SqliteJobStore>> SqliteJobStore::Open(const std::string& path) {
  sqlite3* db = nullptr;
  if (sqlite3_open_v2(path.c_str(), &db,
                      SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_FULLMUTEX,
                      nullptr) != SQLITE_OK) {
    const std::string msg = db ? sqlite3_errmsg(db) : "out of memory";
    sqlite3_close(db);
    return InvalidArgumentError(path + ": cannot open the job database: " + msg);
  }
  std::unique_ptr<SqliteJobStore> store(new SqliteJobStore(db));
  sqlite3_busy_timeout(db, 5000);
  DELTAVOL_RETURN_IF_ERROR(Exec(db, "PRAGMA journal_mode=WAL"));
  DELTAVOL_RETURN_IF_ERROR(Exec(db, "PRAGMA synchronous=FULL"));
  DELTAVOL_RETURN_IF_ERROR(Exec(db, "PRAGMA foreign_keys=ON"));
  DELTAVOL_RETURN_IF_ERROR(store->Migrate(path));
  return store;
}

Status SqliteJobStore::Migrate(const std::string& path) {
  Transaction tx(db_);
  DELTAVOL_RETURN_IF_ERROR(tx.status());
  Stmt v(db_, "PRAGMA user_version");
  if (v.Step() != SQLITE_ROW) return v.Error("schema version");
  const int64_t version = v.Int(0);
  if (version > kSchemaVersion) {
    return FailedPreconditionError(
        path + ": the job database has schema version " + std::to_string(version) +
        ", newer than this deltavold's " + std::to_string(kSchemaVersion) +
        ": run a newer deltavold (or restore the database it was made from)");
  }
  for (int64_t k = version; k < kSchemaVersion; ++k) {
    DELTAVOL_RETURN_IF_ERROR(Exec(db_, kMigrations[k]));
  }
  if (version < kSchemaVersion) {
    DELTAVOL_RETURN_IF_ERROR(
        Exec(db_, ("PRAGMA user_version = " + std::to_string(kSchemaVersion)).c_str()));
  }
  return tx.Commit();
}

SqliteJobStore::~SqliteJobStore() { sqlite3_close(db_); }

StatusOr<v1::Job> SqliteJobStore::Insert(const v1::Job& job, int64_t max_queued, bool* queue_full) {
  std::lock_guard<std::mutex> lock(mu_);
  *queue_full = false;
  Transaction tx(db_);
  DELTAVOL_RETURN_IF_ERROR(tx.status());
  const std::string& rid = job.request().request_id();
  if (!rid.empty()) {
    Stmt q(db_, "SELECT job FROM jobs WHERE request_id = ?");
    q.Bind(1, rid);
    if (q.Step() == SQLITE_ROW) return Parse(q.Blob(0));
  }
  if (job.state() == v1::QUEUED) {
    Stmt c(db_, "SELECT COUNT(*) FROM jobs WHERE state = ?");
    c.Bind(1, v1::QUEUED);
    if (c.Step() != SQLITE_ROW) return c.Error("count");
    if (c.Int(0) >= max_queued) {
      *queue_full = true;
      return ResourceExhaustedError("the job queue is full (" + std::to_string(c.Int(0)) +
                                    " queued, --max-queued " + std::to_string(max_queued) + ")");
    }
  }
  Stmt ins(db_,
           "INSERT INTO jobs (id, state, priority, attempt, request_id, cache_key, job) "
           "VALUES (?, ?, ?, ?, ?, ?, ?)");
  ins.Bind(1, job.id())
      .Bind(2, job.state())
      .Bind(3, job.request().priority())
      .Bind(4, job.attempt())
      .Bind(6, job.cache_key())
      .BindBlob(7, job.SerializeAsString());
  if (rid.empty())
    ins.BindNull(5);
  else
    ins.Bind(5, rid);
  DELTAVOL_RETURN_IF_ERROR(ins.Run());
  const int64_t seq = sqlite3_last_insert_rowid(db_);
  for (const auto& [k, v] : job.request().labels()) {
    Stmt l(db_, "INSERT INTO labels (seq, key, value) VALUES (?, ?, ?)");
    l.Bind(1, seq).Bind(2, k).Bind(3, v);
    DELTAVOL_RETURN_IF_ERROR(l.Run());
  }
  DELTAVOL_RETURN_IF_ERROR(tx.Commit());
  return job;
}

StatusOr<v1::Job> SqliteJobStore::Get(const std::string& id) {
  std::lock_guard<std::mutex> lock(mu_);
  return GetLocked(id);
}

StatusOr<v1::Job> SqliteJobStore::GetLocked(const std::string& id) {
  Stmt q(db_, "SELECT job, stage, progress FROM jobs WHERE id = ?");
  q.Bind(1, id);
  const int rc = q.Step();
  if (rc == SQLITE_ROW) return ParseLive(q, 0, true);
  if (rc == SQLITE_DONE) return NotFoundError("job '" + id + "' not found");
  return q.Error("get");
}

Status SqliteJobStore::Update(const v1::Job& job, v1::JobState expected_state, int expected_attempt,
                              int64_t fence) {
  std::lock_guard<std::mutex> lock(mu_);
  const int64_t running = job.state() == v1::RUNNING;
  Stmt u(db_,
         "UPDATE jobs SET state = ?, attempt = ?, job = ?, "
         "lease_owner = CASE WHEN ? THEN lease_owner END, "
         "lease_expires_ms = CASE WHEN ? THEN lease_expires_ms END, "
         "cancel_requested = CASE WHEN ? THEN cancel_requested ELSE 0 END, stage = NULL "
         "WHERE id = ? AND state = ? AND attempt = ? AND (? = 0 OR fence = ?)");
  u.Bind(1, job.state()).Bind(2, job.attempt()).BindBlob(3, job.SerializeAsString());
  u.Bind(4, running).Bind(5, running).Bind(6, running).Bind(7, job.id());
  u.Bind(8, expected_state).Bind(9, expected_attempt).Bind(10, fence).Bind(11, fence);
  DELTAVOL_RETURN_IF_ERROR(u.Run());
  if (sqlite3_changes(db_) != 1) {
    return FailedPreconditionError("job " + job.id() + " changed under this update");
  }
  return OkStatus();
}

StatusOr<std::optional<Claim>> SqliteJobStore::ClaimNext(const Lease& lease) {
  std::lock_guard<std::mutex> lock(mu_);
  Transaction tx(db_);
  DELTAVOL_RETURN_IF_ERROR(tx.status());
  Stmt q(db_, "SELECT job FROM jobs WHERE state = ? ORDER BY priority DESC, seq LIMIT 1");
  q.Bind(1, v1::QUEUED);
  const int rc = q.Step();
  if (rc == SQLITE_DONE) return std::optional<Claim>();
  if (rc != SQLITE_ROW) return q.Error("claim");
  DELTAVOL_ASSIGN_OR_RETURN(v1::Job job, Parse(q.Blob(0)));
  Stmt f(db_, "UPDATE counters SET value = value + 1 WHERE name = 'fence' RETURNING value");
  if (f.Step() != SQLITE_ROW) return f.Error("fence");
  const int64_t fence = f.Int(0);
  DELTAVOL_RETURN_IF_ERROR(f.Run());
  MarkClaimed(&job);
  Stmt u(db_,
         "UPDATE jobs SET state = ?, attempt = ?, job = ?, fence = ?, lease_owner = ?, "
         "lease_expires_ms = ?, cancel_requested = 0, stage = NULL WHERE id = ?");
  u.Bind(1, job.state()).Bind(2, job.attempt()).BindBlob(3, job.SerializeAsString());
  u.Bind(4, fence).Bind(5, lease.owner).Bind(6, NowMs() + lease.duration.count());
  u.Bind(7, job.id());
  DELTAVOL_RETURN_IF_ERROR(u.Run());
  DELTAVOL_RETURN_IF_ERROR(tx.Commit());
  return std::optional<Claim>(Claim{std::move(job), fence});
}

Status SqliteJobStore::Renew(const std::string& id, int64_t fence, const Lease& lease,
                             const std::string& stage, double progress, bool* cancel_requested) {
  std::lock_guard<std::mutex> lock(mu_);
  Stmt u(db_,
         "UPDATE jobs SET lease_expires_ms = ?, stage = ?, progress = ? "
         "WHERE id = ? AND state = ? AND fence = ? RETURNING cancel_requested");
  u.Bind(1, NowMs() + lease.duration.count()).Bind(2, stage).BindDouble(3, progress).Bind(4, id);
  u.Bind(5, v1::RUNNING).Bind(6, fence);
  const int rc = u.Step();
  if (rc == SQLITE_ROW) {
    *cancel_requested = u.Int(0) != 0;
    return u.Run();  // on to SQLITE_DONE: the statement completes
  }
  if (rc != SQLITE_DONE) return u.Error("renew");
  return FailedPreconditionError("job " + id +
                                 ": the lease was lost (the job was rescued or finished)");
}

StatusOr<v1::Job> SqliteJobStore::RequestCancel(const std::string& id) {
  std::lock_guard<std::mutex> lock(mu_);
  Stmt u(db_, "UPDATE jobs SET cancel_requested = 1 WHERE id = ? AND state = ?");
  u.Bind(1, id).Bind(2, v1::RUNNING);
  DELTAVOL_RETURN_IF_ERROR(u.Run());
  return GetLocked(id);
}

StatusOr<std::vector<v1::Job>> SqliteJobStore::RescueExpired(int max_attempts) {
  std::lock_guard<std::mutex> lock(mu_);
  Transaction tx(db_);
  DELTAVOL_RETURN_IF_ERROR(tx.status());
  Stmt q(db_, "SELECT seq, job FROM jobs WHERE state = ? AND lease_expires_ms < ? ORDER BY seq");
  q.Bind(1, v1::RUNNING).Bind(2, NowMs());
  DELTAVOL_ASSIGN_OR_RETURN(std::vector<v1::Job> jobs, Collect(q, 1, nullptr));
  for (v1::Job& job : jobs) {
    MarkRescued(&job, max_attempts);
    Stmt u(db_,
           "UPDATE jobs SET state = ?, job = ?, lease_owner = NULL, lease_expires_ms = NULL, "
           "cancel_requested = 0, stage = NULL WHERE id = ?");
    u.Bind(1, job.state()).BindBlob(2, job.SerializeAsString()).Bind(3, job.id());
    DELTAVOL_RETURN_IF_ERROR(u.Run());
  }
  DELTAVOL_RETURN_IF_ERROR(tx.Commit());
  return jobs;
}

StatusOr<int64_t> SqliteJobStore::CountInState(v1::JobState state) {
  std::lock_guard<std::mutex> lock(mu_);
  Stmt q(db_, "SELECT COUNT(*) FROM jobs WHERE state = ?");
  q.Bind(1, state);
  if (q.Step() != SQLITE_ROW) return q.Error("count");
  return q.Int(0);
}

StatusOr<std::vector<JobStore::Count>> SqliteJobStore::CountByStateAndPriority() {
  std::lock_guard<std::mutex> lock(mu_);
  Stmt q(db_,
         "SELECT state, priority, COUNT(*) FROM jobs GROUP BY state, priority "
         "ORDER BY state, priority");
  std::vector<Count> out;
  while (q.Step() == SQLITE_ROW) {
    out.push_back({static_cast<v1::JobState>(q.Int(0)), static_cast<int>(q.Int(1)), q.Int(2)});
  }
  if (q.rc() != SQLITE_DONE) return q.Error("count");
  return out;
}

StatusOr<std::optional<v1::Job>> SqliteJobStore::FindSucceeded(const std::string& cache_key) {
  std::lock_guard<std::mutex> lock(mu_);
  Stmt q(db_, "SELECT job FROM jobs WHERE cache_key = ? AND state = ? ORDER BY seq DESC LIMIT 1");
  q.Bind(1, cache_key).Bind(2, v1::SUCCEEDED);
  const int rc = q.Step();
  if (rc == SQLITE_DONE) return std::optional<v1::Job>();
  if (rc != SQLITE_ROW) return q.Error("cache lookup");
  DELTAVOL_ASSIGN_OR_RETURN(v1::Job job, Parse(q.Blob(0)));
  return std::optional<v1::Job>(std::move(job));
}

StatusOr<ListPage> SqliteJobStore::List(const ListQuery& query) {
  std::lock_guard<std::mutex> lock(mu_);
  std::string sql = "SELECT seq, job, stage, progress FROM jobs j WHERE seq < ?";
  if (!query.states.empty()) {
    sql += " AND state IN (";
    for (size_t i = 0; i < query.states.size(); ++i) sql += i ? ", ?" : "?";
    sql += ")";
  }
  for (size_t i = 0; i < query.labels.size(); ++i) {
    sql += " AND EXISTS (SELECT 1 FROM labels l WHERE l.seq = j.seq AND l.key = ? AND l.value = ?)";
  }
  sql += " ORDER BY seq DESC LIMIT ?";
  Stmt q(db_, sql.c_str());
  DELTAVOL_RETURN_IF_ERROR(q.prepared());
  int i = 1;
  q.Bind(i++, query.before_seq > 0 ? query.before_seq : INT64_MAX);
  for (v1::JobState s : query.states) q.Bind(i++, static_cast<int64_t>(s));
  for (const auto& [k, v] : query.labels) {
    q.Bind(i++, k);
    q.Bind(i++, v);
  }
  q.Bind(i, static_cast<int64_t>(query.limit) + 1);
  std::vector<int64_t> seqs;
  DELTAVOL_ASSIGN_OR_RETURN(std::vector<v1::Job> jobs, Collect(q, 1, &seqs, true));
  ListPage page;
  if (static_cast<int>(jobs.size()) > query.limit) {
    jobs.resize(query.limit);
    page.next_before_seq = seqs[query.limit - 1];
  }
  page.jobs = std::move(jobs);
  return page;
}

StatusOr<std::vector<v1::Job>> SqliteJobStore::AllInState(v1::JobState state) {
  std::lock_guard<std::mutex> lock(mu_);
  Stmt q(db_, "SELECT seq, job FROM jobs WHERE state = ? ORDER BY seq");
  q.Bind(1, state);
  return Collect(q, 1, nullptr);
}

}  // namespace deltavol::server
