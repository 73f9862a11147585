// Several deltavold processes on one PostgreSQL and one shared data directory (issue 18), with
// faults: a replica SIGKILLed mid-job, PostgreSQL restarted under load, a replica paused past its
// lease. Every accepted job must end SUCCEEDED exactly once (one committed result, found by the
// replicas' logs), with the bytes of the local run. Needs DELTAVOL_TEST_POSTGRES (scripts/test.sh
// starts a throwaway server); skipped, and saying so, without it.
#include <gtest/gtest.h>
#include <signal.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <regex>
#include <thread>

#include "pipeline/repair.h"
#include "server/daemon_process.h"
#include "server/postgres_support.h"
#include "server/server_support.h"
#include "support/shapes.h"

namespace deltavol::testing {
namespace {

using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

std::unique_ptr<DaemonProcess> StartReplica(const std::string& dir, const std::string& store,
                                            int lease_s) {
  return std::make_unique<DaemonProcess>(std::vector<std::string>{
      DELTAVOLD_BIN, "--listen", "127.0.0.1:0", "--data-dir", dir, "--store", store, "--lease",
      std::to_string(lease_s), "--workers", "1", "--job-threads", "1"});
}

// The job a process holds now (its lease owner names its pid), or "".
std::string RunningOn(const std::string& db, pid_t pid) {
  return PgExec(db, "SELECT id FROM deltavol_jobs WHERE state = 2 AND lease_owner LIKE '%:" +
                        std::to_string(pid) + ":%' LIMIT 1");
}

// Polls Get through `c` (riding out UNAVAILABLE while the database is down) until the job ends.
StatusOr<v1::Job> AwaitEnd(client::Client& c, const std::string& id, std::chrono::seconds limit) {
  const auto until = Clock::now() + limit;
  for (;;) {
    auto job = c.Get(id);
    if (job.ok() && (job->state() == v1::SUCCEEDED || job->state() == v1::FAILED ||
                     job->state() == v1::CANCELLED)) {
      return job;
    }
    if (Clock::now() > until) {
      return Status(StatusCode::kDeadlineExceeded,
                    "job " + id + " did not end: " +
                        (job.ok() ? v1::JobState_Name(job->state()) : job.status().ToString()));
    }
    std::this_thread::sleep_for(50ms);
  }
}

// How many times the replicas' logs say the job's result was committed.
int Commits(const std::vector<std::unique_ptr<DaemonProcess>>& replicas, const std::string& id) {
  const std::regex re("job " + id + ": succeeded in");
  int n = 0;
  for (const auto& r : replicas) {
    const std::string log = r->Log();
    n += static_cast<int>(
        std::distance(std::sregex_iterator(log.begin(), log.end(), re), std::sregex_iterator()));
  }
  return n;
}

// Submits with a request id, retrying while the server is unavailable (what a client does).
StatusOr<v1::Job> SubmitRetrying(client::Client& c, v1::SubmitRequest req, const std::string& rid) {
  req.set_request_id(rid);
  req.set_skip_cache_lookup(true);  // every job really runs
  for (int i = 0;; ++i) {
    auto job = c.Submit(req);
    if (job.ok() || i >= 200 || job.status().code() != StatusCode::kUnavailable) return job;
    std::this_thread::sleep_for(100ms);
  }
}

// Two replicas on the test's database; `job` submitted through the first, and the index of the
// replica that runs it (-1 if none did within a minute).
struct Pair {
  std::vector<std::unique_ptr<DaemonProcess>> replicas;
  std::vector<std::unique_ptr<client::Client>> clients;
  std::string job;
  int holder = -1;
  void Stop() {
    for (auto& r : replicas) {
      r->Kill(SIGTERM);
      EXPECT_EQ(r->Wait(), 0) << r->Log();
    }
  }
};

Pair RunOnTwo(const std::string& db, const std::string& name, int lease_s,
              const SampleFiles& sample) {
  Pair p;
  const std::string dir = TempPath("replicas-" + name);
  std::filesystem::remove_all(dir);
  for (int r = 0; r < 2; ++r) {
    p.replicas.push_back(StartReplica(dir, db, lease_s));
    p.clients.push_back(ConnectTo(p.replicas.back()->Port()));
  }
  auto job = SubmitRetrying(*p.clients[0], UploadSample(*p.clients[0], sample), name);
  EXPECT_TRUE(job.ok()) << job.status().ToString();
  if (!job.ok()) return p;
  p.job = job->id();
  for (auto until = Clock::now() + 60s; p.holder < 0 && Clock::now() < until;) {
    for (int r = 0; r < 2 && p.holder < 0; ++r) {
      if (RunningOn(db, p.replicas[r]->pid()) == p.job) p.holder = r;
    }
    if (p.holder < 0) std::this_thread::sleep_for(2ms);
  }
  return p;
}

class ReplicasTest : public ::testing::Test {
 protected:
  void SetUp() override {
    std::string why;
    if (!db_.Create(&why)) GTEST_SKIP() << why;
    for (uint32_t seed : {31u, 32u, 33u}) samples_.push_back(MakeSample(seed));
    for (const auto& s : samples_) expected_.push_back(LocalDelta(s));
  }
  PgDatabase db_;
  std::vector<SampleFiles> samples_;
  std::vector<std::string> expected_;
};

// Three replicas take 30 jobs; one is SIGKILLed while it runs one. Ten rounds, each on a fresh
// schema and data dir; the counts are printed.
TEST_F(ReplicasTest, ThreeReplicasLoseNoJobWhenOneIsKilledMidJob) {
  constexpr int kJobs = 30, kRounds = 10;
  for (int round = 0; round < kRounds; ++round) {
    SCOPED_TRACE("round " + std::to_string(round));
    PgExec(db_.url(),
           "DROP TABLE IF EXISTS deltavol_labels, deltavol_jobs, deltavol_schema; "
           "DROP SEQUENCE IF EXISTS deltavol_fences");
    const std::string dir = TempPath("replicas-kill");
    std::filesystem::remove_all(dir);
    std::vector<std::unique_ptr<DaemonProcess>> replicas;
    std::vector<std::unique_ptr<client::Client>> clients;
    for (int r = 0; r < 3; ++r) {
      replicas.push_back(StartReplica(dir, db_.url(), 3));
      clients.push_back(ConnectTo(replicas.back()->Port()));
    }
    std::vector<v1::SubmitRequest> requests;
    for (const auto& s : samples_) requests.push_back(UploadSample(*clients[0], s));
    std::vector<std::string> ids;
    for (int i = 0; i < kJobs; ++i) {
      auto job = SubmitRetrying(*clients[i % 3], requests[i % 3],
                                "r" + std::to_string(round) + "-" + std::to_string(i));
      ASSERT_TRUE(job.ok()) << job.status().ToString();
      ids.push_back(job->id());
    }
    // SIGKILL replica 0 while it holds a job.
    std::string victim;
    for (auto until = Clock::now() + 60s; victim.empty() && Clock::now() < until;) {
      victim = RunningOn(db_.url(), replicas[0]->pid());
      if (victim.empty()) std::this_thread::sleep_for(2ms);
    }
    ASSERT_FALSE(victim.empty()) << "replica 0 never ran a job";
    replicas[0]->Kill(SIGKILL);
    EXPECT_EQ(replicas[0]->Wait(), 128 + SIGKILL);
    int rescued = 0;
    std::map<int, int> attempts;
    for (int i = 0; i < kJobs; ++i) {
      auto job = AwaitEnd(*clients[1 + i % 2], ids[i], 180s);
      ASSERT_TRUE(job.ok()) << job.status().ToString();
      ASSERT_EQ(job->state(), v1::SUCCEEDED) << ids[i] << ": " << job->error().message();
      ++attempts[job->attempt()];
      rescued += job->attempt() > 1;
      ASSERT_GE(job->result().outputs_size(), 1);
      auto bytes = clients[1]->Read(job->result().outputs(0).digest());
      ASSERT_TRUE(bytes.ok());
      EXPECT_EQ(*bytes, expected_[i % 3]) << ids[i];
      if (ids[i] == victim) {
        EXPECT_EQ(job->attempt(), 2) << "the killed attempt counts";
      }
    }
    EXPECT_GE(rescued, 1);
    std::string histogram;
    for (const auto& [a, n] : attempts) {
      histogram += " attempt " + std::to_string(a) + ": " + std::to_string(n);
    }
    std::printf(
        "replicas round %d: %d jobs submitted to 3 replicas, replica 0 killed mid-job; "
        "%d succeeded, each committed once; %d rescued;%s\n",
        round + 1, kJobs, kJobs, rescued, histogram.c_str());
    for (int r = 1; r < 3; ++r) {
      replicas[r]->Kill(SIGTERM);
      EXPECT_EQ(replicas[r]->Wait(), 0) << replicas[r]->Log();
    }
    // Each result committed once, by the replicas' complete logs (a replica logs a commit just
    // after it, so a watcher can see SUCCEEDED a moment before the line is written).
    for (const std::string& id : ids) EXPECT_EQ(Commits(replicas, id), 1) << id;
    if (HasFailure()) return;
  }
}

// PostgreSQL restarts under load: the replicas reconnect (claims, renewals, LISTEN) and every
// job accepted before, during (retried by the client) and after the restart ends SUCCEEDED once.
TEST_F(ReplicasTest, PostgresRestartsUnderLoadAndNoJobIsLost) {
  PgServer server;
  ASSERT_FALSE(server.url().empty());
  PgDatabase db;
  std::string why;
  ASSERT_TRUE(db.Create(&why, server.url()));
  const std::string dir = TempPath("replicas-restart");
  std::filesystem::remove_all(dir);
  std::vector<std::unique_ptr<DaemonProcess>> replicas;
  std::vector<std::unique_ptr<client::Client>> clients;
  for (int r = 0; r < 2; ++r) {
    replicas.push_back(StartReplica(dir, db.url(), 5));
    clients.push_back(ConnectTo(replicas.back()->Port()));
  }
  std::vector<v1::SubmitRequest> requests;
  for (const auto& s : samples_) requests.push_back(UploadSample(*clients[0], s));
  std::vector<std::pair<std::string, int>> ids;  // job, sample
  auto submit = [&](int i) {
    auto job = SubmitRetrying(*clients[i % 2], requests[i % 3], "pg-" + std::to_string(i));
    ASSERT_TRUE(job.ok()) << job.status().ToString();
    ids.emplace_back(job->id(), i % 3);
  };
  for (int i = 0; i < 12; ++i) submit(i);
  // Restart once a few have finished (the rest are queued or running).
  for (auto until = Clock::now() + 60s; Clock::now() < until;) {
    const std::string done = PgExec(db.url(), "SELECT COUNT(*) FROM deltavol_jobs WHERE state = 3");
    if (!done.empty() && std::stoi(done) >= 3) break;
    std::this_thread::sleep_for(20ms);
  }
  std::thread restart([&] { EXPECT_TRUE(server.Restart()); });
  for (int i = 12; i < 18; ++i) submit(i);  // during and after the restart
  restart.join();
  for (const auto& [id, sample] : ids) {
    auto job = AwaitEnd(*clients[0], id, 180s);
    ASSERT_TRUE(job.ok()) << job.status().ToString();
    ASSERT_EQ(job->state(), v1::SUCCEEDED) << id << ": " << job->error().message();
    auto bytes = clients[0]->Read(job->result().outputs(0).digest());
    ASSERT_TRUE(bytes.ok());
    EXPECT_EQ(*bytes, expected_[sample]) << id;
  }
  std::printf(
      "postgres restart: %zu jobs accepted by 2 replicas around a restart, all succeeded "
      "once\n",
      ids.size());
  for (auto& r : replicas) {
    r->Kill(SIGTERM);
    EXPECT_EQ(r->Wait(), 0) << r->Log();
  }
  for (const auto& [id, sample] : ids) EXPECT_EQ(Commits(replicas, id), 1) << id;
}

// A cancel sent to one replica stops the job another runs (it sees the request at its next lease
// renewal, every 0.5 s); the latency is printed, not asserted.
TEST_F(ReplicasTest, ACancelThroughOneReplicaStopsTheJobAnotherRuns) {
  Pair p = RunOnTwo(db_.url(), "cancel", 30, MakeSample(35, "cylinder", 0.1));
  ASSERT_GE(p.holder, 0) << "no replica ran the job";
  const auto t0 = Clock::now();
  auto asked = p.clients[1 - p.holder]->Cancel(p.job);
  ASSERT_TRUE(asked.ok()) << asked.status().ToString();
  auto done = AwaitEnd(*p.clients[1 - p.holder], p.job, 60s);
  ASSERT_TRUE(done.ok()) << done.status().ToString();
  EXPECT_EQ(done->state(), v1::CANCELLED) << done->error().message();
  std::printf("cross-replica cancel: CANCELLED %.2f s after the request\n",
              std::chrono::duration<double>(Clock::now() - t0).count());
  p.Stop();
}

// A replica paused (SIGSTOP) for longer than its lease: the other rescues and finishes the job;
// when the paused one resumes, its lease renewal and any commit are refused by the fence.
TEST_F(ReplicasTest, APausedReplicaCannotCommitAfterItsLeaseRanOut) {
  const SampleFiles slow = MakeSample(34, "cylinder", 0.1);  // a few seconds on one thread
  const std::string expected = LocalDelta(slow);
  Pair p = RunOnTwo(db_.url(), "pause", 2, slow);
  ASSERT_GE(p.holder, 0) << "no replica ran the job";
  p.replicas[p.holder]->Kill(SIGSTOP);
  client::Client& other = *p.clients[1 - p.holder];
  auto done = AwaitEnd(other, p.job, 180s);
  ASSERT_TRUE(done.ok()) << done.status().ToString();
  ASSERT_EQ(done->state(), v1::SUCCEEDED) << done->error().message();
  EXPECT_EQ(done->attempt(), 2);
  p.replicas[p.holder]->Kill(SIGCONT);
  // The resumed replica finds its lease gone (or its commit refused) and keeps its hands off.
  const std::regex refused("job " + p.job + ": (lease lost|the store refused)");
  bool seen = false;
  for (auto until = Clock::now() + 60s; !seen && Clock::now() < until;) {
    seen = std::regex_search(p.replicas[p.holder]->Log(), refused);
    if (!seen) std::this_thread::sleep_for(50ms);
  }
  EXPECT_TRUE(seen) << p.replicas[p.holder]->Log();
  auto after = other.Get(p.job);
  ASSERT_TRUE(after.ok());
  EXPECT_EQ(after->state(), v1::SUCCEEDED);
  EXPECT_EQ(after->attempt(), 2);
  auto bytes = other.Read(after->result().outputs(0).digest());
  ASSERT_TRUE(bytes.ok());
  EXPECT_EQ(*bytes, expected);
  p.Stop();
  EXPECT_EQ(Commits(p.replicas, p.job), 1);
}

}  // namespace
}  // namespace deltavol::testing
