// One conformance suite for every JobStore (issue 18): the same tests against the embedded SQLite
// store and the shared PostgreSQL store. The PostgreSQL cases need a server: DELTAVOL_TEST_POSTGRES
// = a libpq URI whose last path part is a database the tests may connect to (scripts/test.sh starts
// a throwaway server and sets it); each test gets a database of its own. Without it they are
// skipped, and say so.
#include <gtest/gtest.h>
#include <libpq-fe.h>
#include <sqlite3.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <set>
#include <thread>

#include "server/postgres_support.h"
#include "storage/open_job_store.h"
#include "storage/postgres_job_store.h"
#include "storage/sqlite_job_store.h"
#include "support/shapes.h"

namespace deltavol::server {
namespace {

using namespace std::chrono_literals;

// A fresh directory, removed afterwards.
class ScratchDir {
 public:
  ScratchDir() {
    static std::atomic<int> n{0};
    path_ = testing::TempPath("job-store-" + std::to_string(n++));
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
  }
  ~ScratchDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

// One store under test: where it lives, and how to open another handle on it (another process
// or replica, as far as the store can tell).
class Backend {
 public:
  explicit Backend(std::string kind) : kind_(std::move(kind)) {}
  // False (with the reason) when this backend cannot run here.
  bool Setup(std::string* why) {
    if (kind_ == "sqlite") {
      url_ = "sqlite:" + dir_.path() + "/jobs.sqlite";
      return true;
    }
    if (!pg_.Create(why)) return false;
    url_ = pg_.url();
    return true;
  }
  std::unique_ptr<JobStore> Open() {
    auto s = OpenJobStore(url_, dir_.path());
    EXPECT_TRUE(s.ok()) << s.status().ToString();
    return s.ok() ? std::move(*s) : nullptr;
  }
  StatusOr<std::unique_ptr<JobStore>> TryOpen() { return OpenJobStore(url_, dir_.path()); }
  // Sets the stored schema version (to test a newer schema than the binary's).
  void SetSchemaVersion(int v) {
    if (kind_ == "sqlite") {
      sqlite3* db = nullptr;
      ASSERT_EQ(sqlite3_open((dir_.path() + "/jobs.sqlite").c_str(), &db), SQLITE_OK);
      ASSERT_EQ(sqlite3_exec(db, ("PRAGMA user_version = " + std::to_string(v)).c_str(), nullptr,
                             nullptr, nullptr),
                SQLITE_OK);
      sqlite3_close(db);
    } else {
      testing::PgExec(url_, "UPDATE deltavol_schema SET version = " + std::to_string(v));
    }
  }
  const std::string& kind() const { return kind_; }
  const std::string& url() const { return url_; }
  const std::string& db() const { return pg_.name(); }
  const std::string& admin() const { return pg_.admin(); }
  const std::string& dir() const { return dir_.path(); }

 private:
  std::string kind_;
  ScratchDir dir_;
  testing::PgDatabase pg_;
  std::string url_;
};

v1::Job MakeJob(const std::string& id, int priority = 0, const std::string& request_id = "",
                std::map<std::string, std::string> labels = {}) {
  v1::Job job;
  job.set_id(id);
  job.set_state(v1::QUEUED);
  job.set_cache_key("key-" + id);
  job.mutable_request()->set_priority(priority);
  job.mutable_request()->set_request_id(request_id);
  for (const auto& [k, v] : labels) (*job.mutable_request()->mutable_labels())[k] = v;
  return job;
}

class JobStoreTest : public ::testing::TestWithParam<std::string> {
 protected:
  void SetUp() override {
    backend_ = std::make_unique<Backend>(GetParam());
    std::string why;
    if (!backend_->Setup(&why)) GTEST_SKIP() << why;
    store_ = backend_->Open();
    ASSERT_TRUE(store_);
  }
  void Insert(const v1::Job& job, int64_t max_queued = 1000) {
    bool full = false;
    auto r = store_->Insert(job, max_queued, &full);
    ASSERT_TRUE(r.ok()) << r.status().ToString();
  }
  Claim MustClaim(JobStore* s, std::chrono::milliseconds lease = 30s) {
    auto c = s->ClaimNext(Lease{"test", lease});
    EXPECT_TRUE(c.ok()) << c.status().ToString();
    EXPECT_TRUE(c.ok() && c->has_value());
    return c.ok() && c->has_value() ? **c : Claim{};
  }

  std::unique_ptr<Backend> backend_;
  std::unique_ptr<JobStore> store_;
};

TEST_P(JobStoreTest, InsertsGetsAndSaysWhenAJobIsUnknown) {
  Insert(MakeJob("a", 3, "", {{"line", "7"}}));
  auto got = store_->Get("a");
  ASSERT_TRUE(got.ok());
  EXPECT_EQ(got->request().priority(), 3);
  EXPECT_EQ(got->request().labels().at("line"), "7");
  EXPECT_EQ(store_->Get("nope").status().code(), StatusCode::kNotFound);
  EXPECT_EQ(store_->shared(), GetParam() == "postgres");
}

TEST_P(JobStoreTest, ARepeatedRequestIdReturnsTheFirstJob) {
  Insert(MakeJob("first", 0, "req-1"));
  bool full = false;
  auto again = store_->Insert(MakeJob("second", 0, "req-1"), 1000, &full);
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(again->id(), "first");
  EXPECT_EQ(store_->Get("second").status().code(), StatusCode::kNotFound);
  EXPECT_EQ(*store_->CountInState(v1::QUEUED), 1);
}

TEST_P(JobStoreTest, AFullQueueRefusesWithResourceExhausted) {
  Insert(MakeJob("a"), 2);
  Insert(MakeJob("b"), 2);
  bool full = false;
  auto r = store_->Insert(MakeJob("c"), 2, &full);
  EXPECT_EQ(r.status().code(), StatusCode::kResourceExhausted);
  EXPECT_TRUE(full);
  v1::Job done = MakeJob("cached");
  done.set_state(v1::SUCCEEDED);  // a result-cache hit is not queued: no limit
  Insert(done, 2);
}

TEST_P(JobStoreTest, ClaimsByPriorityThenAgeWithFreshFences) {
  Insert(MakeJob("low-old", 0));
  Insert(MakeJob("high", 5));
  Insert(MakeJob("low-new", 0));
  std::vector<std::string> order;
  std::set<int64_t> fences;
  for (int i = 0; i < 3; ++i) {
    Claim c = MustClaim(store_.get());
    order.push_back(c.job.id());
    EXPECT_EQ(c.job.state(), v1::RUNNING);
    EXPECT_EQ(c.job.attempt(), 1);
    EXPECT_TRUE(c.job.has_start_time());
    EXPECT_GT(c.fence, 0);
    fences.insert(c.fence);
    EXPECT_EQ(store_->Get(c.job.id())->state(), v1::RUNNING);
  }
  EXPECT_EQ(order, (std::vector<std::string>{"high", "low-old", "low-new"}));
  EXPECT_EQ(fences.size(), 3u);
  auto none = store_->ClaimNext(Lease{"test", 30s});
  ASSERT_TRUE(none.ok());
  EXPECT_FALSE(none->has_value());
}

TEST_P(JobStoreTest, UpdatesOnlyWithTheExpectedStateAttemptAndFence) {
  Insert(MakeJob("a"));
  Claim c = MustClaim(store_.get());
  v1::Job done = c.job;
  done.set_state(v1::SUCCEEDED);
  EXPECT_EQ(store_->Update(done, v1::RUNNING, 2, c.fence).code(), StatusCode::kFailedPrecondition);
  EXPECT_EQ(store_->Update(done, v1::QUEUED, 1, c.fence).code(), StatusCode::kFailedPrecondition);
  EXPECT_EQ(store_->Update(done, v1::RUNNING, 1, c.fence + 1000).code(),
            StatusCode::kFailedPrecondition);
  ASSERT_TRUE(store_->Update(done, v1::RUNNING, 1, c.fence).ok());
  EXPECT_EQ(store_->Get("a")->state(), v1::SUCCEEDED);
  // Finished: the claim is gone with its lease.
  bool cancel = false;
  EXPECT_EQ(store_->Renew("a", c.fence, Lease{"test", 30s}, "", 0, &cancel).code(),
            StatusCode::kFailedPrecondition);
  auto found = store_->FindSucceeded("key-a");
  ASSERT_TRUE(found.ok() && found->has_value());
  EXPECT_EQ((*found)->id(), "a");
}

TEST_P(JobStoreTest, ConcurrentClaimersNeverGetTheSameJob) {
  constexpr int kJobs = 120, kClaimers = 4;
  for (int i = 0; i < kJobs; ++i) Insert(MakeJob("j" + std::to_string(i), i % 3));
  std::vector<std::unique_ptr<JobStore>> handles;
  for (int t = 0; t < kClaimers; ++t) handles.push_back(backend_->Open());
  std::vector<std::vector<std::string>> got(kClaimers);
  std::vector<std::thread> threads;
  for (int t = 0; t < kClaimers; ++t) {
    threads.emplace_back([&, t] {
      for (;;) {
        auto c = handles[t]->ClaimNext(Lease{"claimer" + std::to_string(t), 30s});
        if (!c.ok()) {
          ADD_FAILURE() << c.status().ToString();
          return;
        }
        if (!c->has_value()) return;
        got[t].push_back((*c)->job.id());
      }
    });
  }
  for (auto& th : threads) th.join();
  std::multiset<std::string> all;
  for (const auto& g : got) all.insert(g.begin(), g.end());
  EXPECT_EQ(all.size(), static_cast<size_t>(kJobs));
  EXPECT_EQ(std::set<std::string>(all.begin(), all.end()).size(), static_cast<size_t>(kJobs));
  EXPECT_EQ(*store_->CountInState(v1::RUNNING), kJobs);
}

TEST_P(JobStoreTest, AnExpiredLeaseIsRescuedAndItsClaimIsFencedOff) {
  Insert(MakeJob("a"));
  Claim stale = MustClaim(store_.get(), 200ms);
  auto early = store_->RescueExpired(3);
  ASSERT_TRUE(early.ok());
  EXPECT_TRUE(early->empty());  // still leased
  std::this_thread::sleep_for(600ms);
  auto rescued = store_->RescueExpired(3);
  ASSERT_TRUE(rescued.ok());
  ASSERT_EQ(rescued->size(), 1u);
  EXPECT_EQ((*rescued)[0].state(), v1::QUEUED);
  EXPECT_EQ(store_->Get("a")->state(), v1::QUEUED);
  Claim fresh = MustClaim(store_.get());
  EXPECT_EQ(fresh.job.attempt(), 2);
  EXPECT_NE(fresh.fence, stale.fence);
  // The stale worker wakes up: it can neither renew nor commit, at either attempt.
  bool cancel = false;
  EXPECT_EQ(store_->Renew("a", stale.fence, Lease{"test", 30s}, "", 0, &cancel).code(),
            StatusCode::kFailedPrecondition);
  v1::Job late = stale.job;
  late.set_state(v1::SUCCEEDED);
  EXPECT_EQ(store_->Update(late, v1::RUNNING, 1, stale.fence).code(),
            StatusCode::kFailedPrecondition);
  late.set_attempt(2);
  EXPECT_EQ(store_->Update(late, v1::RUNNING, 2, stale.fence).code(),
            StatusCode::kFailedPrecondition);
  EXPECT_EQ(store_->Get("a")->state(), v1::RUNNING);
  EXPECT_TRUE(store_->Renew("a", fresh.fence, Lease{"test", 30s}, "", 0, &cancel).ok());
}

TEST_P(JobStoreTest, AJobWhoseWorkersKeepDyingFailsAfterMaxAttempts) {
  Insert(MakeJob("poison"));
  for (int attempt = 1; attempt <= 2; ++attempt) {
    Claim c = MustClaim(store_.get(), 100ms);
    EXPECT_EQ(c.job.attempt(), attempt);
    std::this_thread::sleep_for(300ms);
    auto r = store_->RescueExpired(2);
    ASSERT_TRUE(r.ok());
    ASSERT_EQ(r->size(), 1u);
    EXPECT_EQ((*r)[0].state(), attempt < 2 ? v1::QUEUED : v1::FAILED);
  }
  auto failed = store_->Get("poison");
  EXPECT_EQ(failed->state(), v1::FAILED);
  EXPECT_EQ(failed->error().code(), static_cast<int>(StatusCode::kInternal));
  EXPECT_NE(failed->error().message().find("giving up"), std::string::npos);
}

TEST_P(JobStoreTest, RenewalsKeepALeaseAlive) {
  Insert(MakeJob("a"));
  Claim c = MustClaim(store_.get(), 400ms);
  for (int i = 0; i < 8; ++i) {
    std::this_thread::sleep_for(100ms);
    bool cancel = true;
    ASSERT_TRUE(store_->Renew("a", c.fence, Lease{"test", 400ms}, "fit", 0.1 * i, &cancel).ok());
    EXPECT_FALSE(cancel);
    auto r = store_->RescueExpired(3);
    ASSERT_TRUE(r.ok());
    EXPECT_TRUE(r->empty());
    // The live stage and progress, as every handle (replica) sees them.
    auto seen = backend_->Open()->Get("a");
    ASSERT_TRUE(seen.ok());
    EXPECT_EQ(seen->stage(), "fit");
    EXPECT_DOUBLE_EQ(seen->progress(), 0.1 * i);
    EXPECT_EQ(store_->List(ListQuery{})->jobs.at(0).stage(), "fit");
  }
  v1::Job done = c.job;
  done.set_state(v1::SUCCEEDED);
  done.set_stage("");
  done.set_progress(1);
  ASSERT_TRUE(store_->Update(done, v1::RUNNING, 1, c.fence).ok());
  EXPECT_EQ(store_->Get("a")->stage(), "");
  EXPECT_EQ(store_->Get("a")->progress(), 1);
}

TEST_P(JobStoreTest, ACancelRequestReachesTheClaimThroughAnotherHandle) {
  Insert(MakeJob("run"));
  Insert(MakeJob("wait"));
  Claim c = MustClaim(store_.get());
  auto other = backend_->Open();
  auto asked = other->RequestCancel("run");
  ASSERT_TRUE(asked.ok());
  EXPECT_EQ(asked->state(), v1::RUNNING);
  bool cancel = false;
  ASSERT_TRUE(store_->Renew("run", c.fence, Lease{"test", 30s}, "", 0, &cancel).ok());
  EXPECT_TRUE(cancel);
  // A queued job is returned unchanged (the scheduler cancels those itself).
  auto queued = other->RequestCancel("wait");
  ASSERT_TRUE(queued.ok());
  EXPECT_EQ(queued->state(), v1::QUEUED);
  EXPECT_EQ(other->RequestCancel("nope").status().code(), StatusCode::kNotFound);
  // The request ends with the claim: the next claim of a requeued job starts clean.
  v1::Job back = c.job;
  back.set_state(v1::QUEUED);
  ASSERT_TRUE(store_->Update(back, v1::RUNNING, 1, c.fence).ok());
  Claim again = MustClaim(store_.get());
  ASSERT_EQ(again.job.id(), "run");
  ASSERT_TRUE(store_->Renew("run", again.fence, Lease{"test", 30s}, "", 0, &cancel).ok());
  EXPECT_FALSE(cancel);
}

TEST_P(JobStoreTest, ListsByStateAndLabelsNewestFirstInPages) {
  for (int i = 0; i < 5; ++i) {
    Insert(MakeJob("j" + std::to_string(i), 0, "", {{"cell", i % 2 ? "odd" : "even"}}));
  }
  MustClaim(store_.get());  // j0 runs
  ListQuery q;
  q.labels = {{"cell", "even"}};
  q.limit = 2;
  auto p1 = store_->List(q);
  ASSERT_TRUE(p1.ok());
  ASSERT_EQ(p1->jobs.size(), 2u);
  EXPECT_EQ(p1->jobs[0].id(), "j4");
  EXPECT_EQ(p1->jobs[1].id(), "j2");
  ASSERT_NE(p1->next_before_seq, 0);
  q.before_seq = p1->next_before_seq;
  auto p2 = store_->List(q);
  ASSERT_EQ(p2->jobs.size(), 1u);
  EXPECT_EQ(p2->jobs[0].id(), "j0");
  EXPECT_EQ(p2->next_before_seq, 0);
  ListQuery running;
  running.states = {v1::RUNNING, v1::SUCCEEDED};
  auto r = store_->List(running);
  ASSERT_EQ(r->jobs.size(), 1u);
  EXPECT_EQ(r->jobs[0].id(), "j0");
  EXPECT_EQ(store_->AllInState(v1::QUEUED)->size(), 4u);
  EXPECT_EQ(*store_->CountInState(v1::RUNNING), 1);
  Insert(MakeJob("urgent", 9));
  auto counts = store_->CountByStateAndPriority();
  ASSERT_TRUE(counts.ok()) << counts.status().ToString();
  ASSERT_EQ(counts->size(), 3u);  // (QUEUED, 0) x4, (QUEUED, 9) x1, (RUNNING, 0) x1
  EXPECT_EQ((*counts)[0].state, v1::QUEUED);
  EXPECT_EQ((*counts)[0].priority, 0);
  EXPECT_EQ((*counts)[0].jobs, 4);
  EXPECT_EQ((*counts)[1].priority, 9);
  EXPECT_EQ((*counts)[1].jobs, 1);
  EXPECT_EQ((*counts)[2].state, v1::RUNNING);
  EXPECT_EQ((*counts)[2].jobs, 1);
}

TEST_P(JobStoreTest, ASchemaNewerThanTheBinaryIsRefused) {
  Insert(MakeJob("a"));
  store_.reset();
  backend_->SetSchemaVersion(99);
  auto s = backend_->TryOpen();
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(s.status().message().find("newer"), std::string::npos) << s.status().message();
}

TEST_P(JobStoreTest, ReplicasStartingTogetherMigrateOnce) {
  store_.reset();
  // A fresh database for PostgreSQL; for SQLite, another file.
  std::string url = backend_->url() + (GetParam() == "sqlite" ? "2" : "");
  if (GetParam() == "postgres") {
    const std::string db = backend_->db() + "_fresh";
    testing::PgExec(backend_->admin(), "CREATE DATABASE " + db);
    url = backend_->admin().substr(0, backend_->admin().rfind('/') + 1) + db;
  }
  std::vector<std::thread> threads;
  std::atomic<int> ok{0};
  for (int i = 0; i < 4; ++i) {
    threads.emplace_back([&] {
      auto s = OpenJobStore(url, backend_->dir());
      if (s.ok())
        ++ok;
      else
        ADD_FAILURE() << s.status().ToString();
    });
  }
  for (auto& t : threads) t.join();
  EXPECT_EQ(ok.load(), 4);
  if (GetParam() == "postgres") {
    testing::PgExec(backend_->admin(), "DROP DATABASE " + backend_->db() + "_fresh WITH (FORCE)");
  }
}

TEST_P(JobStoreTest, AnnouncesNewWorkToListenersOfASharedStore) {
  if (!store_->shared()) {
    EXPECT_FALSE(store_->WaitForWork(50ms));  // nothing to listen to: returns at once
    return;
  }
  auto listener = backend_->Open();
  EXPECT_FALSE(listener->WaitForWork(100ms));  // subscribes; nothing announced yet
  std::thread inserter([&] {
    std::this_thread::sleep_for(200ms);
    Insert(MakeJob("new"));
  });
  const auto t0 = std::chrono::steady_clock::now();
  bool woke = false;
  while (!woke && std::chrono::steady_clock::now() - t0 < 10s) woke = listener->WaitForWork(1s);
  inserter.join();
  EXPECT_TRUE(woke);
}

INSTANTIATE_TEST_SUITE_P(Stores, JobStoreTest, ::testing::Values("sqlite", "postgres"),
                         [](const auto& info) { return info.param; });

// Store selection and the errors of a wrong URL.
TEST(OpenJobStoreTest, NamesTheProblemWithAWrongStore) {
  ScratchDir dir;
  auto unknown = OpenJobStore("mysql://db/jobs", dir.path());
  EXPECT_EQ(unknown.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(unknown.status().message().find("postgres://"), std::string::npos);
  auto unreachable =
      OpenJobStore("postgresql://nobody:secret@127.0.0.1:1/jobs?connect_timeout=2", dir.path());
  EXPECT_EQ(unreachable.status().code(), StatusCode::kUnavailable);
  EXPECT_EQ(unreachable.status().message().find("secret"), std::string::npos)
      << unreachable.status().message();
  auto malformed = OpenJobStore("postgresql://host/db?no_such_option=1", dir.path());
  EXPECT_EQ(malformed.status().code(), StatusCode::kInvalidArgument)
      << malformed.status().ToString();
  auto sqlite = OpenJobStore("", dir.path());
  ASSERT_TRUE(sqlite.ok());
  EXPECT_TRUE(std::filesystem::exists(dir.path() + "/jobs.sqlite"));
  EXPECT_EQ(DescribeStore("postgresql://u:pw@h:5432/d", ""), "postgresql://u:***@h:5432/d");
}

// A database file from before the schema was versioned opens, keeps its jobs and gains leases.
TEST(SqliteJobStoreTest, MigratesADatabaseFromBeforeVersioning) {
  ScratchDir dir;
  const std::string path = dir.path() + "/jobs.sqlite";
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  const std::string bytes = MakeJob("old").SerializeAsString();
  ASSERT_EQ(sqlite3_exec(db, R"sql(
CREATE TABLE jobs (seq INTEGER PRIMARY KEY AUTOINCREMENT, id TEXT NOT NULL UNIQUE,
  state INTEGER NOT NULL, priority INTEGER NOT NULL, attempt INTEGER NOT NULL,
  request_id TEXT UNIQUE, cache_key TEXT NOT NULL, job BLOB NOT NULL);
CREATE TABLE labels (seq INTEGER NOT NULL REFERENCES jobs (seq), key TEXT NOT NULL,
  value TEXT NOT NULL, PRIMARY KEY (seq, key));)sql",
                         nullptr, nullptr, nullptr),
            SQLITE_OK);
  sqlite3_stmt* st = nullptr;
  ASSERT_EQ(sqlite3_prepare_v2(db,
                               "INSERT INTO jobs (id, state, priority, attempt, cache_key, job) "
                               "VALUES ('old', 1, 0, 0, 'k', ?)",
                               -1, &st, nullptr),
            SQLITE_OK);
  sqlite3_bind_blob(st, 1, bytes.data(), static_cast<int>(bytes.size()), SQLITE_TRANSIENT);
  ASSERT_EQ(sqlite3_step(st), SQLITE_DONE);
  sqlite3_finalize(st);
  sqlite3_close(db);
  auto store = SqliteJobStore::Open(path);
  ASSERT_TRUE(store.ok()) << store.status().ToString();
  auto c = (*store)->ClaimNext(Lease{"t", 30s});
  ASSERT_TRUE(c.ok() && c->has_value()) << c.status().ToString();
  EXPECT_EQ((*c)->job.id(), "old");
  EXPECT_GT((*c)->fence, 0);
}

// The database goes away under a PostgreSQL store (its connection is killed): a call may fail
// UNAVAILABLE, the next ones reconnect, and nothing stored is lost.
TEST(PostgresJobStoreTest, ReconnectsAfterTheServerDropsItsConnection) {
  Backend b("postgres");
  std::string why;
  if (!b.Setup(&why)) GTEST_SKIP() << why;
  auto store = b.Open();
  ASSERT_TRUE(store);
  bool full = false;
  ASSERT_TRUE(store->Insert(MakeJob("kept"), 10, &full).ok());
  testing::PgExec(b.admin(),
                  "SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE datname = '" +
                      b.db() + "' AND pid <> pg_backend_pid()");
  auto first = store->Get("kept");
  if (!first.ok()) {
    EXPECT_EQ(first.status().code(), StatusCode::kUnavailable) << first.status().ToString();
  }
  auto second = store->Get("kept");
  ASSERT_TRUE(second.ok()) << second.status().ToString();
  EXPECT_EQ(second->id(), "kept");
}

}  // namespace
}  // namespace deltavol::server
