#include "storage/postgres_job_store.h"

#include <endian.h>
#include <libpq-fe.h>
#include <poll.h>

#include <cstdio>
#include <cstring>
#include <iterator>
#include <thread>

namespace deltavol::server {
namespace {

// Migration k takes the schema from version k to k + 1 (deltavol_schema holds the version).
constexpr const char* kMigrations[] = {
    R"sql(
CREATE TABLE deltavol_jobs (
  seq bigserial PRIMARY KEY,              -- submission order (FIFO within a priority)
  id text NOT NULL UNIQUE,
  state integer NOT NULL,                 -- deltavol.v1.JobState
  priority integer NOT NULL,
  attempt integer NOT NULL,
  request_id text UNIQUE,                 -- NULL when the client gave none
  cache_key text NOT NULL,
  fence bigint NOT NULL DEFAULT 0,        -- the claim holding it (deltavol_fences)
  lease_owner text,
  lease_expires timestamptz,
  cancel_requested boolean NOT NULL DEFAULT false,
  stage text,                             -- live, while RUNNING (Renew)
  progress double precision,
  job bytea NOT NULL                      -- deltavol.v1.Job, serialized
);
CREATE INDEX deltavol_jobs_queue ON deltavol_jobs (state, priority DESC, seq);
CREATE INDEX deltavol_jobs_cache ON deltavol_jobs (cache_key, state);
CREATE INDEX deltavol_jobs_lease ON deltavol_jobs (state, lease_expires);
CREATE TABLE deltavol_labels (
  seq bigint NOT NULL REFERENCES deltavol_jobs (seq),
  key text NOT NULL,
  value text NOT NULL,
  PRIMARY KEY (seq, key)
);
CREATE INDEX deltavol_labels_kv ON deltavol_labels (key, value, seq);
CREATE SEQUENCE deltavol_fences;
)sql",
};
constexpr int kSchemaVersion = static_cast<int>(std::size(kMigrations));
// pg_advisory_xact_lock keys: schema migrations, and the queue-length check of Insert.
constexpr int64_t kMigrationLock = 0x64766f6c01;
constexpr int64_t kQueueLock = 0x64766f6c02;
constexpr const char* kChannel = "deltavol_work";

struct ResultDeleter {
  void operator()(PGresult* r) const { PQclear(r); }
};
using Result = std::unique_ptr<PGresult, ResultDeleter>;

// Query parameters: text, except bytea (binary).
class Params {
 public:
  Params& Text(std::string v) {
    values_.push_back(std::move(v));
    formats_.push_back(0);
    nulls_.push_back(false);
    return *this;
  }
  Params& Int(int64_t v) { return Text(std::to_string(v)); }
  Params& Bytes(std::string v) {
    Text(std::move(v));
    formats_.back() = 1;
    return *this;
  }
  Params& Null() {
    Text("");
    nulls_.back() = true;
    return *this;
  }
  int size() const { return static_cast<int>(values_.size()); }
  // Pointers into values_: valid until the next change.
  void Arrays(std::vector<const char*>* v, std::vector<int>* len) const {
    v->clear();
    len->clear();
    for (size_t i = 0; i < values_.size(); ++i) {
      v->push_back(nulls_[i] ? nullptr : values_[i].data());
      len->push_back(static_cast<int>(values_[i].size()));
    }
  }
  const int* formats() const { return formats_.data(); }

 private:
  std::vector<std::string> values_;
  std::vector<int> formats_;
  std::vector<bool> nulls_;
};

// The most specific code for a failed command: connection loss is UNAVAILABLE (retry later), a
// full disk RESOURCE_EXHAUSTED, a serialization failure or deadlock ABORTED.
Status ErrorOf(pg_conn* conn, const PGresult* r, const char* what) {
  const char* state = r ? PQresultErrorField(r, PG_DIAG_SQLSTATE) : nullptr;
  std::string msg = r ? PQresultErrorMessage(r) : PQerrorMessage(conn);
  while (!msg.empty() && (msg.back() == '\n' || msg.back() == ' ')) msg.pop_back();
  const std::string text = std::string("job store (PostgreSQL) ") + what + ": " + msg;
  const std::string s = state ? state : "";
  if (PQstatus(conn) != CONNECTION_OK || s.rfind("08", 0) == 0 || s == "57P01" || s == "57P02" ||
      s == "57P03") {
    return Status(StatusCode::kUnavailable, text);
  }
  if (s == "53100") return Status(StatusCode::kResourceExhausted, text);
  if (s == "40001" || s == "40P01") return Status(StatusCode::kAborted, text);
  return InternalError(text);
}

// Runs one statement; binary results. OK for PGRES_COMMAND_OK and PGRES_TUPLES_OK.
StatusOr<Result> Run(pg_conn* conn, const char* sql, const Params& p, const char* what) {
  std::vector<const char*> values;
  std::vector<int> lengths;
  p.Arrays(&values, &lengths);
  Result r(
      PQexecParams(conn, sql, p.size(), nullptr, values.data(), lengths.data(), p.formats(), 1));
  const ExecStatusType st = r ? PQresultStatus(r.get()) : PGRES_FATAL_ERROR;
  if (st != PGRES_COMMAND_OK && st != PGRES_TUPLES_OK) return ErrorOf(conn, r.get(), what);
  return r;
}

StatusOr<Result> Run(pg_conn* conn, const char* sql, const char* what) {
  return Run(conn, sql, Params(), what);
}

// Several statements without parameters (a migration), in the simple query protocol.
Status RunScript(pg_conn* conn, const char* sql, const char* what) {
  Result r(PQexec(conn, sql));
  const ExecStatusType st = r ? PQresultStatus(r.get()) : PGRES_FATAL_ERROR;
  if (st != PGRES_COMMAND_OK && st != PGRES_TUPLES_OK) return ErrorOf(conn, r.get(), what);
  return OkStatus();
}

// Binary result fields: every integer column is selected as bigint.
int64_t Int(const PGresult* r, int row, int col) {
  uint64_t v = 0;
  std::memcpy(&v, PQgetvalue(r, row, col), sizeof v);
  return static_cast<int64_t>(be64toh(v));
}
bool Bool(const PGresult* r, int row, int col) { return PQgetvalue(r, row, col)[0] != 0; }
std::string Bytes(const PGresult* r, int row, int col) {
  return std::string(PQgetvalue(r, row, col), PQgetlength(r, row, col));
}

StatusOr<v1::Job> Parse(const std::string& bytes) {
  v1::Job job;
  if (!job.ParseFromString(bytes)) {
    return Status(StatusCode::kDataLoss, "job store: corrupt job record");
  }
  return job;
}

double Double(const PGresult* r, int row, int col) {
  const uint64_t v = static_cast<uint64_t>(Int(r, row, col));
  double d;
  std::memcpy(&d, &v, sizeof d);
  return d;
}

// The row's job with its live stage and progress (columns `col` + 1 and + 2, when selected)
// while it runs.
StatusOr<v1::Job> JobAt(const PGresult* r, int row, int col, bool live) {
  DELTAVOL_ASSIGN_OR_RETURN(v1::Job job, Parse(Bytes(r, row, col)));
  if (live && job.state() == v1::RUNNING && !PQgetisnull(r, row, col + 1)) {
    job.set_stage(Bytes(r, row, col + 1));
    job.set_progress(Double(r, row, col + 2));
  }
  return job;
}

StatusOr<std::vector<v1::Job>> Jobs(const PGresult* r, int col, bool live = false) {
  std::vector<v1::Job> out;
  for (int i = 0; i < PQntuples(r); ++i) {
    DELTAVOL_ASSIGN_OR_RETURN(v1::Job job, JobAt(r, i, col, live));
    out.push_back(std::move(job));
  }
  return out;
}

// BEGIN ... COMMIT on one connection, rolled back if not committed.
class Transaction {
 public:
  explicit Transaction(pg_conn* conn) : conn_(conn) {
    auto r = Run(conn, "BEGIN", "begin");
    status_ = r.status();
  }
  ~Transaction() {
    if (status_.ok() && !done_) (void)Run(conn_, "ROLLBACK", "rollback");
  }
  const Status& status() const { return status_; }
  Status Commit() {
    done_ = true;
    return Run(conn_, "COMMIT", "commit").status();
  }

 private:
  pg_conn* conn_;
  Status status_;
  bool done_ = false;
};

std::string Ms(std::chrono::milliseconds d) { return std::to_string(d.count()); }

Status Notify(pg_conn* conn) {
  return Run(conn, "SELECT pg_notify('deltavol_work', '')", "notify").status();
}

StatusOr<pg_conn*> Connect(const std::string& url) {
  // A server that cannot be reached fails within 10 s (libpq waits forever by default), unless
  // the URL sets its own connect_timeout: the URL's keywords come later and win.
  const char* keys[] = {"connect_timeout", "dbname", nullptr};
  const char* values[] = {"10", url.c_str(), nullptr};
  pg_conn* c = PQconnectdbParams(keys, values, /*expand_dbname=*/1);
  if (!c) return Status(StatusCode::kResourceExhausted, "job store (PostgreSQL): out of memory");
  if (PQstatus(c) != CONNECTION_OK) {
    std::string msg = PQerrorMessage(c);
    while (!msg.empty() && (msg.back() == '\n' || msg.back() == ' ')) msg.pop_back();
    PQfinish(c);
    return Status(
        StatusCode::kUnavailable,
        "job store (PostgreSQL) " + PostgresJobStore::Redacted(url) + ": cannot connect: " + msg);
  }
  // Quiet: notices (e.g. "relation already exists, skipping") go nowhere.
  PQsetNoticeProcessor(
      c, [](void*, const char*) {}, nullptr);
  return c;
}

}  // namespace

std::string PostgresJobStore::Redacted(const std::string& url) {
  if (url.find("password") != std::string::npos) return "(a connection string with a password)";
  // scheme://user:password@host/...: hide the password.
  const size_t scheme = url.find("://");
  if (scheme == std::string::npos) return url;
  const size_t at = url.find('@', scheme + 3);
  const size_t colon = url.find(':', scheme + 3);
  if (at == std::string::npos || colon == std::string::npos || colon > at) return url;
  return url.substr(0, colon + 1) + "***" + url.substr(at);
}

StatusOr<std::unique_ptr<PostgresJobStore>> PostgresJobStore::Open(const std::string& url) {
  char* err = nullptr;
  PQconninfoOption* opts = PQconninfoParse(url.c_str(), &err);
  if (!opts) {
    std::string msg = err ? err : "out of memory";
    PQfreemem(err);
    while (!msg.empty() && msg.back() == '\n') msg.pop_back();
    return InvalidArgumentError("--store: not a PostgreSQL connection string: " + msg);
  }
  PQconninfoFree(opts);
  std::unique_ptr<PostgresJobStore> store(new PostgresJobStore(url));
  std::lock_guard<std::mutex> lock(store->mu_);
  DELTAVOL_RETURN_IF_ERROR(store->Connected());
  DELTAVOL_RETURN_IF_ERROR(store->Migrate());
  return store;
}

PostgresJobStore::~PostgresJobStore() {
  if (conn_) PQfinish(conn_);
  if (listen_) PQfinish(listen_);
}

Status PostgresJobStore::Connected() {
  if (conn_ && PQstatus(conn_) == CONNECTION_OK) return OkStatus();
  if (conn_) {
    PQreset(conn_);
    if (PQstatus(conn_) == CONNECTION_OK) return OkStatus();
    PQfinish(conn_);
    conn_ = nullptr;
  }
  DELTAVOL_ASSIGN_OR_RETURN(conn_, Connect(url_));
  return OkStatus();
}

Status PostgresJobStore::Migrate() {
  Transaction tx(conn_);
  DELTAVOL_RETURN_IF_ERROR(tx.status());
  DELTAVOL_RETURN_IF_ERROR(
      Run(conn_, "SELECT pg_advisory_xact_lock($1)", Params().Int(kMigrationLock), "migration lock")
          .status());
  DELTAVOL_RETURN_IF_ERROR(
      Run(conn_, "CREATE TABLE IF NOT EXISTS deltavol_schema (version integer NOT NULL)", "schema")
          .status());
  DELTAVOL_ASSIGN_OR_RETURN(
      Result v, Run(conn_, "SELECT COALESCE(MAX(version), 0)::bigint FROM deltavol_schema",
                    "schema version"));
  const int64_t version = Int(v.get(), 0, 0);
  if (version > kSchemaVersion) {
    return FailedPreconditionError("job store (PostgreSQL) " + Redacted(url_) +
                                   " has schema version " + std::to_string(version) +
                                   ", newer than this deltavold's " +
                                   std::to_string(kSchemaVersion) +
                                   ": run the newer deltavold (replicas must not be older "
                                   "than the schema)");
  }
  for (int64_t k = version; k < kSchemaVersion; ++k) {
    DELTAVOL_RETURN_IF_ERROR(RunScript(conn_, kMigrations[k], "migration"));
  }
  if (version < kSchemaVersion) {
    DELTAVOL_RETURN_IF_ERROR(Run(conn_, "DELETE FROM deltavol_schema", "schema").status());
    DELTAVOL_RETURN_IF_ERROR(Run(conn_, "INSERT INTO deltavol_schema VALUES ($1)",
                                 Params().Int(kSchemaVersion), "schema")
                                 .status());
  }
  return tx.Commit();
}

StatusOr<v1::Job> PostgresJobStore::Insert(const v1::Job& job, int64_t max_queued,
                                           bool* queue_full) {
  std::lock_guard<std::mutex> lock(mu_);
  *queue_full = false;
  DELTAVOL_RETURN_IF_ERROR(Connected());
  Transaction tx(conn_);
  DELTAVOL_RETURN_IF_ERROR(tx.status());
  const std::string& rid = job.request().request_id();
  auto existing = [&]() -> StatusOr<std::optional<v1::Job>> {
    DELTAVOL_ASSIGN_OR_RETURN(Result r,
                              Run(conn_, "SELECT job FROM deltavol_jobs WHERE request_id = $1",
                                  Params().Text(rid), "insert"));
    if (PQntuples(r.get()) == 0) return std::optional<v1::Job>();
    DELTAVOL_ASSIGN_OR_RETURN(v1::Job j, Parse(Bytes(r.get(), 0, 0)));
    return std::optional<v1::Job>(std::move(j));
  };
  if (!rid.empty()) {
    DELTAVOL_ASSIGN_OR_RETURN(auto found, existing());
    if (found) return *found;
  }
  if (job.state() == v1::QUEUED) {
    // One inserter at a time counts the queue, so replicas together keep --max-queued.
    DELTAVOL_RETURN_IF_ERROR(
        Run(conn_, "SELECT pg_advisory_xact_lock($1)", Params().Int(kQueueLock), "insert")
            .status());
    DELTAVOL_ASSIGN_OR_RETURN(
        Result c, Run(conn_, "SELECT COUNT(*)::bigint FROM deltavol_jobs WHERE state = $1",
                      Params().Int(v1::QUEUED), "count"));
    const int64_t queued = Int(c.get(), 0, 0);
    if (queued >= max_queued) {
      *queue_full = true;
      return ResourceExhaustedError("the job queue is full (" + std::to_string(queued) +
                                    " queued, --max-queued " + std::to_string(max_queued) + ")");
    }
  }
  Params p;
  p.Text(job.id()).Int(job.state()).Int(job.request().priority()).Int(job.attempt());
  if (rid.empty())
    p.Null();
  else
    p.Text(rid);
  p.Text(job.cache_key()).Bytes(job.SerializeAsString());
  DELTAVOL_ASSIGN_OR_RETURN(
      Result ins,
      Run(conn_,
          "INSERT INTO deltavol_jobs (id, state, priority, attempt, request_id, cache_key, job) "
          "VALUES ($1, $2, $3, $4, $5, $6, $7) ON CONFLICT (request_id) DO NOTHING "
          "RETURNING seq",
          p, "insert"));
  if (PQntuples(ins.get()) == 0) {
    // Another replica stored the same request id since the check above: that job is the one.
    DELTAVOL_ASSIGN_OR_RETURN(auto found, existing());
    if (found) return *found;
    return Status(StatusCode::kAborted, "job store (PostgreSQL): request id conflict; retry");
  }
  const int64_t seq = Int(ins.get(), 0, 0);
  for (const auto& [k, v] : job.request().labels()) {
    DELTAVOL_RETURN_IF_ERROR(
        Run(conn_, "INSERT INTO deltavol_labels (seq, key, value) VALUES ($1, $2, $3)",
            Params().Int(seq).Text(k).Text(v), "labels")
            .status());
  }
  if (job.state() == v1::QUEUED) DELTAVOL_RETURN_IF_ERROR(Notify(conn_));
  DELTAVOL_RETURN_IF_ERROR(tx.Commit());
  return job;
}

StatusOr<v1::Job> PostgresJobStore::Get(const std::string& id) {
  std::lock_guard<std::mutex> lock(mu_);
  DELTAVOL_RETURN_IF_ERROR(Connected());
  return GetLocked(id);
}

StatusOr<v1::Job> PostgresJobStore::GetLocked(const std::string& id) {
  DELTAVOL_ASSIGN_OR_RETURN(
      Result r, Run(conn_, "SELECT job, stage, progress FROM deltavol_jobs WHERE id = $1",
                    Params().Text(id), "get"));
  if (PQntuples(r.get()) == 0) return NotFoundError("job '" + id + "' not found");
  return JobAt(r.get(), 0, 0, true);
}

Status PostgresJobStore::Update(const v1::Job& job, v1::JobState expected_state,
                                int expected_attempt, int64_t fence) {
  std::lock_guard<std::mutex> lock(mu_);
  DELTAVOL_RETURN_IF_ERROR(Connected());
  Transaction tx(conn_);
  DELTAVOL_RETURN_IF_ERROR(tx.status());
  const bool running = job.state() == v1::RUNNING;
  Params p;
  p.Int(job.state()).Int(job.attempt()).Bytes(job.SerializeAsString()).Text(running ? "t" : "f");
  p.Text(job.id()).Int(expected_state).Int(expected_attempt).Int(fence);
  DELTAVOL_ASSIGN_OR_RETURN(Result r,
                            Run(conn_,
                                "UPDATE deltavol_jobs SET state = $1, attempt = $2, job = $3, "
                                "lease_owner = CASE WHEN $4::boolean THEN lease_owner END, "
                                "lease_expires = CASE WHEN $4::boolean THEN lease_expires END, "
                                "cancel_requested = $4::boolean AND cancel_requested, stage = NULL "
                                "WHERE id = $5 AND state = $6 AND attempt = $7 AND ($8::bigint = 0 "
                                "OR fence = $8::bigint)",
                                p, "update"));
  if (std::strcmp(PQcmdTuples(r.get()), "1") != 0) {
    return FailedPreconditionError("job " + job.id() + " changed under this update");
  }
  if (job.state() == v1::QUEUED) DELTAVOL_RETURN_IF_ERROR(Notify(conn_));
  return tx.Commit();
}

StatusOr<std::optional<Claim>> PostgresJobStore::ClaimNext(const Lease& lease) {
  std::lock_guard<std::mutex> lock(mu_);
  DELTAVOL_RETURN_IF_ERROR(Connected());
  Transaction tx(conn_);
  DELTAVOL_RETURN_IF_ERROR(tx.status());
  DELTAVOL_ASSIGN_OR_RETURN(Result q,
                            Run(conn_,
                                "SELECT seq, job FROM deltavol_jobs WHERE state = $1 "
                                "ORDER BY priority DESC, seq LIMIT 1 FOR UPDATE SKIP LOCKED",
                                Params().Int(v1::QUEUED), "claim"));
  if (PQntuples(q.get()) == 0) {
    DELTAVOL_RETURN_IF_ERROR(tx.Commit());
    return std::optional<Claim>();
  }
  const int64_t seq = Int(q.get(), 0, 0);
  DELTAVOL_ASSIGN_OR_RETURN(v1::Job job, Parse(Bytes(q.get(), 0, 1)));
  MarkClaimed(&job);
  Params p;
  p.Int(job.state()).Int(job.attempt()).Bytes(job.SerializeAsString()).Text(lease.owner);
  p.Text(Ms(lease.duration)).Int(seq);
  DELTAVOL_ASSIGN_OR_RETURN(
      Result u, Run(conn_,
                    "UPDATE deltavol_jobs SET state = $1, attempt = $2, job = $3, "
                    "fence = nextval('deltavol_fences'), lease_owner = $4, "
                    "lease_expires = now() + $5::bigint * interval '1 millisecond', "
                    "cancel_requested = false, stage = NULL WHERE seq = $6 RETURNING fence",
                    p, "claim"));
  const int64_t fence = Int(u.get(), 0, 0);
  DELTAVOL_RETURN_IF_ERROR(tx.Commit());
  return std::optional<Claim>(Claim{std::move(job), fence});
}

Status PostgresJobStore::Renew(const std::string& id, int64_t fence, const Lease& lease,
                               const std::string& stage, double progress, bool* cancel_requested) {
  std::lock_guard<std::mutex> lock(mu_);
  DELTAVOL_RETURN_IF_ERROR(Connected());
  char fraction[32];
  std::snprintf(fraction, sizeof fraction, "%.17g", progress);
  DELTAVOL_ASSIGN_OR_RETURN(
      Result r, Run(conn_,
                    "UPDATE deltavol_jobs SET "
                    "lease_expires = now() + $1::bigint * interval '1 millisecond', "
                    "stage = $5, progress = $6::double precision "
                    "WHERE id = $2 AND state = $3 AND fence = $4 RETURNING cancel_requested",
                    Params()
                        .Text(Ms(lease.duration))
                        .Text(id)
                        .Int(v1::RUNNING)
                        .Int(fence)
                        .Text(stage)
                        .Text(fraction),
                    "renew"));
  if (PQntuples(r.get()) == 0) {
    return FailedPreconditionError("job " + id +
                                   ": the lease was lost (the job was rescued or finished)");
  }
  *cancel_requested = Bool(r.get(), 0, 0);
  return OkStatus();
}

StatusOr<v1::Job> PostgresJobStore::RequestCancel(const std::string& id) {
  std::lock_guard<std::mutex> lock(mu_);
  DELTAVOL_RETURN_IF_ERROR(Connected());
  DELTAVOL_RETURN_IF_ERROR(Run(conn_,
                               "UPDATE deltavol_jobs SET cancel_requested = true "
                               "WHERE id = $1 AND state = $2",
                               Params().Text(id).Int(v1::RUNNING), "cancel")
                               .status());
  return GetLocked(id);
}

StatusOr<std::vector<v1::Job>> PostgresJobStore::RescueExpired(int max_attempts) {
  std::lock_guard<std::mutex> lock(mu_);
  DELTAVOL_RETURN_IF_ERROR(Connected());
  Transaction tx(conn_);
  DELTAVOL_RETURN_IF_ERROR(tx.status());
  DELTAVOL_ASSIGN_OR_RETURN(
      Result q, Run(conn_,
                    "SELECT seq, job FROM deltavol_jobs WHERE state = $1 AND lease_expires < now() "
                    "ORDER BY seq FOR UPDATE SKIP LOCKED",
                    Params().Int(v1::RUNNING), "rescue"));
  DELTAVOL_ASSIGN_OR_RETURN(std::vector<v1::Job> jobs, Jobs(q.get(), 1));
  bool requeued = false;
  for (size_t i = 0; i < jobs.size(); ++i) {
    MarkRescued(&jobs[i], max_attempts);
    requeued = requeued || jobs[i].state() == v1::QUEUED;
    DELTAVOL_RETURN_IF_ERROR(
        Run(conn_,
            "UPDATE deltavol_jobs SET state = $1, job = $2, lease_owner = NULL, "
            "lease_expires = NULL, cancel_requested = false, stage = NULL WHERE seq = $3",
            Params()
                .Int(jobs[i].state())
                .Bytes(jobs[i].SerializeAsString())
                .Int(Int(q.get(), static_cast<int>(i), 0)),
            "rescue")
            .status());
  }
  if (requeued) DELTAVOL_RETURN_IF_ERROR(Notify(conn_));
  DELTAVOL_RETURN_IF_ERROR(tx.Commit());
  return jobs;
}

bool PostgresJobStore::WaitForWork(std::chrono::milliseconds timeout) {
  std::lock_guard<std::mutex> lock(listen_mu_);
  if (!listen_ || PQstatus(listen_) != CONNECTION_OK) {
    if (listen_) PQfinish(listen_);
    listen_ = nullptr;
    auto c = Connect(url_);
    if (c.ok() && Run(*c, "LISTEN deltavol_work", "listen").ok()) {
      listen_ = *c;
    } else {
      if (c.ok()) PQfinish(*c);
      std::this_thread::sleep_for(timeout);  // unreachable: the caller's poll takes over
      return false;
    }
  }
  auto drain = [&] {
    bool any = false;
    while (PGnotify* n = PQnotifies(listen_)) {
      any = any || std::strcmp(n->relname, kChannel) == 0;
      PQfreemem(n);
    }
    return any;
  };
  if (PQconsumeInput(listen_) && drain()) return true;
  pollfd fd{PQsocket(listen_), POLLIN, 0};
  if (fd.fd < 0 || ::poll(&fd, 1, static_cast<int>(timeout.count())) <= 0) return false;
  return PQconsumeInput(listen_) && drain();
}

StatusOr<int64_t> PostgresJobStore::CountInState(v1::JobState state) {
  std::lock_guard<std::mutex> lock(mu_);
  DELTAVOL_RETURN_IF_ERROR(Connected());
  DELTAVOL_ASSIGN_OR_RETURN(
      Result r, Run(conn_, "SELECT COUNT(*)::bigint FROM deltavol_jobs WHERE state = $1",
                    Params().Int(state), "count"));
  return Int(r.get(), 0, 0);
}

StatusOr<std::vector<JobStore::Count>> PostgresJobStore::CountByStateAndPriority() {
  std::lock_guard<std::mutex> lock(mu_);
  DELTAVOL_RETURN_IF_ERROR(Connected());
  DELTAVOL_ASSIGN_OR_RETURN(
      Result r, Run(conn_,
                    "SELECT state::bigint, priority::bigint, COUNT(*)::bigint FROM deltavol_jobs "
                    "GROUP BY state, priority ORDER BY state, priority",
                    "count"));
  std::vector<Count> out;
  for (int i = 0; i < PQntuples(r.get()); ++i) {
    out.push_back({static_cast<v1::JobState>(Int(r.get(), i, 0)),
                   static_cast<int>(Int(r.get(), i, 1)), Int(r.get(), i, 2)});
  }
  return out;
}

StatusOr<std::optional<v1::Job>> PostgresJobStore::FindSucceeded(const std::string& cache_key) {
  std::lock_guard<std::mutex> lock(mu_);
  DELTAVOL_RETURN_IF_ERROR(Connected());
  DELTAVOL_ASSIGN_OR_RETURN(Result r,
                            Run(conn_,
                                "SELECT job FROM deltavol_jobs WHERE cache_key = $1 AND state = $2 "
                                "ORDER BY seq DESC LIMIT 1",
                                Params().Text(cache_key).Int(v1::SUCCEEDED), "cache lookup"));
  if (PQntuples(r.get()) == 0) return std::optional<v1::Job>();
  DELTAVOL_ASSIGN_OR_RETURN(v1::Job job, Parse(Bytes(r.get(), 0, 0)));
  return std::optional<v1::Job>(std::move(job));
}

StatusOr<ListPage> PostgresJobStore::List(const ListQuery& query) {
  std::lock_guard<std::mutex> lock(mu_);
  DELTAVOL_RETURN_IF_ERROR(Connected());
  Params p;
  int n = 0;
  auto next = [&] { return "$" + std::to_string(++n); };
  std::string sql = "SELECT seq, job, stage, progress FROM deltavol_jobs j WHERE seq < " + next();
  p.Int(query.before_seq > 0 ? query.before_seq : INT64_MAX);
  if (!query.states.empty()) {
    sql += " AND state IN (";
    for (size_t i = 0; i < query.states.size(); ++i) {
      sql += (i ? ", " : "") + next();
      p.Int(query.states[i]);
    }
    sql += ")";
  }
  for (const auto& [k, v] : query.labels) {
    sql += " AND EXISTS (SELECT 1 FROM deltavol_labels l WHERE l.seq = j.seq AND l.key = " + next();
    sql += " AND l.value = " + next() + ")";
    p.Text(k).Text(v);
  }
  sql += " ORDER BY seq DESC LIMIT " + next();
  p.Int(static_cast<int64_t>(query.limit) + 1);
  DELTAVOL_ASSIGN_OR_RETURN(Result r, Run(conn_, sql.c_str(), p, "list"));
  DELTAVOL_ASSIGN_OR_RETURN(std::vector<v1::Job> jobs, Jobs(r.get(), 1, true));
  ListPage page;
  if (static_cast<int>(jobs.size()) > query.limit) {
    jobs.resize(query.limit);
    page.next_before_seq = Int(r.get(), query.limit - 1, 0);
  }
  page.jobs = std::move(jobs);
  return page;
}

StatusOr<std::vector<v1::Job>> PostgresJobStore::AllInState(v1::JobState state) {
  std::lock_guard<std::mutex> lock(mu_);
  DELTAVOL_RETURN_IF_ERROR(Connected());
  DELTAVOL_ASSIGN_OR_RETURN(
      Result r, Run(conn_, "SELECT seq, job FROM deltavol_jobs WHERE state = $1 ORDER BY seq",
                    Params().Int(state), "list"));
  return Jobs(r.get(), 1);
}

}  // namespace deltavol::server
