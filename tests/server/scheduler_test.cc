// The Scheduler on its own, with a scripted Executor instead of the pipeline: order, retries,
// cancellation, timeouts, draining and recovery, against the embedded SQLite store.
#include "queue/scheduler.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "storage/open_job_store.h"
#include "support/shapes.h"

namespace deltavol::server {
namespace {

using namespace std::chrono_literals;

v1::Job MakeJob(const std::string& id, int priority = 0, int64_t timeout_s = 0) {
  v1::Job job;
  job.set_id(id);
  job.set_state(v1::QUEUED);
  job.set_cache_key("key-" + id);
  job.mutable_request()->set_priority(priority);
  job.mutable_request()->set_timeout_seconds(timeout_s);
  return job;
}

// A store in a fresh directory, a scheduler over it, and what its executor saw.
class SchedulerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    static std::atomic<int> n{0};
    dir_ = testing::TempPath("scheduler-" + std::to_string(n++));
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_);
    auto store = OpenJobStore("sqlite", dir_);
    ASSERT_TRUE(store.ok()) << store.status().ToString();
    store_ = std::move(*store);
  }
  void TearDown() override {
    if (scheduler_) scheduler_->Drain(std::chrono::steady_clock::now() + 5s);
    scheduler_.reset();
    store_.reset();
    std::filesystem::remove_all(dir_);
  }
  // `run` is the executor's body for each attempt.
  void Start(std::function<Status(const v1::Job&, const CancelToken&)> run,
             SchedulerOptions o = {}) {
    o.poll = 20ms;
    scheduler_ = std::make_unique<Scheduler>(
        store_.get(), &events_,
        [this, run](const v1::Job& job, const CancelToken& cancel, const ProgressFn&,
                    v1::Job* out) {
          {
            std::lock_guard<std::mutex> lock(mu_);
            started_.push_back(job.id());
          }
          const Status st = run(job, cancel);
          if (st.ok()) out->mutable_result()->set_total_volume_mm3(1.5);
          return st;
        },
        o);
    ASSERT_TRUE(scheduler_->Start().ok());
  }
  v1::Job Enqueue(const v1::Job& job) {
    bool full = false;
    auto r = scheduler_->Enqueue(job, &full);
    EXPECT_TRUE(r.ok()) << r.status().ToString();
    return r.ok() ? *r : v1::Job();
  }
  // The job once it is in a final state (or as it is after 20 s).
  v1::Job Final(const std::string& id) {
    for (int i = 0; i < 2000; ++i) {
      auto j = scheduler_->Get(id);
      if (j.ok() && (j->state() == v1::SUCCEEDED || j->state() == v1::FAILED ||
                     j->state() == v1::CANCELLED)) {
        return *j;
      }
      std::this_thread::sleep_for(10ms);
    }
    auto j = scheduler_->Get(id);
    return j.ok() ? *j : v1::Job();
  }
  std::vector<std::string> started() {
    std::lock_guard<std::mutex> lock(mu_);
    return started_;
  }

  std::string dir_;
  std::unique_ptr<JobStore> store_;
  JobEvents events_;
  std::unique_ptr<Scheduler> scheduler_;
  std::mutex mu_;
  std::vector<std::string> started_;
};

// Waits on `gate` (or a cancel), so that jobs queue up behind the first.
Status Gated(std::atomic<bool>* gate, const CancelToken& cancel) {
  while (!gate->load() && !cancel.cancelled()) std::this_thread::sleep_for(2ms);
  return cancel.cancelled() ? CancelledError("job cancelled") : OkStatus();
}

TEST_F(SchedulerTest, RunsByPriorityThenInOrderOfArrival) {
  std::atomic<bool> gate{false};
  Start([&](const v1::Job&, const CancelToken& c) { return Gated(&gate, c); });
  Enqueue(MakeJob("first"));
  while (started().empty()) std::this_thread::sleep_for(2ms);  // "first" holds the worker
  Enqueue(MakeJob("low-a", 0));
  Enqueue(MakeJob("high", 5));
  Enqueue(MakeJob("low-b", 0));
  gate = true;
  for (const char* id : {"first", "low-a", "high", "low-b"}) {
    EXPECT_EQ(Final(id).state(), v1::SUCCEEDED) << id;
  }
  EXPECT_EQ(started(), (std::vector<std::string>{"first", "high", "low-a", "low-b"}));
  EXPECT_DOUBLE_EQ(Final("high").result().total_volume_mm3(), 1.5);
}

TEST_F(SchedulerTest, TransientErrorsAreRetriedAndBadInputFailsAtOnce) {
  std::atomic<int> flaky{0};
  SchedulerOptions o;
  o.max_attempts = 3;
  Start(
      [&](const v1::Job& job, const CancelToken&) -> Status {
        if (job.id() == "flaky" && flaky++ < 2)
          return Status(StatusCode::kUnavailable, "store hiccup");
        if (job.id() == "always") return InternalError("boom");
        if (job.id() == "bad") return InvalidArgumentError("scan.ply: no points");
        return OkStatus();
      },
      o);
  Enqueue(MakeJob("flaky"));
  Enqueue(MakeJob("always"));
  Enqueue(MakeJob("bad"));
  const v1::Job flaky_job = Final("flaky");
  EXPECT_EQ(flaky_job.state(), v1::SUCCEEDED);
  EXPECT_EQ(flaky_job.attempt(), 3);
  const v1::Job always = Final("always");
  EXPECT_EQ(always.state(), v1::FAILED);
  EXPECT_EQ(always.attempt(), 3);
  EXPECT_EQ(always.error().code(), static_cast<int>(StatusCode::kInternal));
  EXPECT_NE(always.error().message().find("boom"), std::string::npos);
  const v1::Job bad = Final("bad");
  EXPECT_EQ(bad.state(), v1::FAILED);
  EXPECT_EQ(bad.attempt(), 1);
  EXPECT_EQ(bad.error().code(), static_cast<int>(StatusCode::kInvalidArgument));
}

TEST_F(SchedulerTest, CancelEndsAQueuedJobAtOnceAndARunningOneThroughItsToken) {
  std::atomic<bool> gate{false};
  Start([&](const v1::Job&, const CancelToken& c) { return Gated(&gate, c); });
  Enqueue(MakeJob("running"));
  while (started().empty()) std::this_thread::sleep_for(2ms);
  Enqueue(MakeJob("queued"));
  auto q = scheduler_->Cancel("queued");
  ASSERT_TRUE(q.ok());
  EXPECT_EQ(q->state(), v1::CANCELLED);
  ASSERT_TRUE(scheduler_->Cancel("running").ok());
  EXPECT_EQ(Final("running").state(), v1::CANCELLED);
  EXPECT_EQ(started(), std::vector<std::string>{"running"});  // the queued one never ran
  EXPECT_EQ(scheduler_->Cancel("no-such-job").status().code(), StatusCode::kNotFound);
}

TEST_F(SchedulerTest, AJobPastItsTimeLimitFailsWithDeadlineExceeded) {
  std::atomic<bool> never{false};
  Start([&](const v1::Job&, const CancelToken& c) { return Gated(&never, c); });
  Enqueue(MakeJob("slow", 0, 1));
  const v1::Job j = Final("slow");
  EXPECT_EQ(j.state(), v1::FAILED);
  EXPECT_EQ(j.error().code(), static_cast<int>(StatusCode::kDeadlineExceeded));
}

TEST_F(SchedulerTest, AFullQueueAndADrainingSchedulerRefuseNewJobs) {
  std::atomic<bool> gate{false};
  SchedulerOptions o;
  o.max_queued = 1;
  Start([&](const v1::Job&, const CancelToken& c) { return Gated(&gate, c); }, o);
  Enqueue(MakeJob("a"));
  while (started().empty()) std::this_thread::sleep_for(2ms);
  Enqueue(MakeJob("b"));
  bool full = false;
  auto c = scheduler_->Enqueue(MakeJob("c"), &full);
  EXPECT_EQ(c.status().code(), StatusCode::kResourceExhausted);
  EXPECT_TRUE(full);
  // Draining: the running job is cancelled at the deadline and queued again, not failed.
  scheduler_->Drain(std::chrono::steady_clock::now() + 100ms);
  EXPECT_TRUE(scheduler_->draining());
  EXPECT_EQ(scheduler_->Enqueue(MakeJob("d"), &full).status().code(), StatusCode::kUnavailable);
  auto a = scheduler_->Get("a");
  ASSERT_TRUE(a.ok());
  EXPECT_EQ(a->state(), v1::QUEUED);
  EXPECT_EQ(scheduler_->running(), 0);
}

TEST_F(SchedulerTest, AJobLeftRunningByADeadProcessIsRunAgainAfterStart) {
  bool full = false;
  ASSERT_TRUE(store_->Insert(MakeJob("orphan"), 10, &full).ok());
  auto claim = store_->ClaimNext({"dead-process", 30000ms});  // claimed, then the process died
  ASSERT_TRUE(claim.ok() && claim->has_value()) << claim.status().ToString();
  Start([](const v1::Job&, const CancelToken&) { return OkStatus(); });
  const v1::Job j = Final("orphan");
  EXPECT_EQ(j.state(), v1::SUCCEEDED);
  EXPECT_EQ(j.attempt(), 2);
}

}  // namespace
}  // namespace deltavol::server
