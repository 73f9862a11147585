#include "queue/scheduler.h"

#include <google/protobuf/util/time_util.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <exception>

#include "common/log.h"
#include "common/metrics.h"

namespace deltavol::server {
namespace {

using google::protobuf::util::TimeUtil;

using Clock = std::chrono::steady_clock;

bool Transient(StatusCode c) {
  return c == StatusCode::kInternal || c == StatusCode::kUnknown || c == StatusCode::kAborted ||
         c == StatusCode::kResourceExhausted || c == StatusCode::kUnavailable;
}

void SetError(v1::Job* job, StatusCode code, const std::string& message) {
  job->mutable_error()->set_code(static_cast<int>(code));
  job->mutable_error()->set_message(message);
}

}  // namespace

Scheduler::Scheduler(JobStore* store, JobEvents* events, Executor executor,
                     SchedulerOptions options)
    : store_(store),
      events_(events),
      executor_(std::move(executor)),
      options_(options),
      log_(Logger("scheduler")) {}

namespace {

LogFields FieldsOf(const v1::Job& job) {
  return {job.id(), job.trace().request_id(), job.trace().traceparent()};
}

}  // namespace

Scheduler::~Scheduler() { Drain(Clock::now()); }

Status Scheduler::Start() {
  if (!store_->shared()) {
    // This process is the store's only user: every RUNNING job is an orphan of a previous one.
    DELTAVOL_ASSIGN_OR_RETURN(std::vector<v1::Job> orphans, store_->AllInState(v1::RUNNING));
    for (v1::Job& job : orphans) {
      const int attempt = job.attempt();
      const LogScope scope(FieldsOf(job));
      MarkRescued(&job, options_.max_attempts);
      if (job.state() == v1::FAILED) {
        log_->error("job {}: failed after {} interrupted attempts", job.id(), attempt);
      } else {
        log_->warn("job {}: was running when the daemon stopped (attempt {}); queued again",
                   job.id(), attempt);
      }
      DELTAVOL_RETURN_IF_ERROR(store_->Update(job, v1::RUNNING, attempt));
    }
  }
  std::lock_guard<std::mutex> lock(mu_);
  if (started_) return FailedPreconditionError("scheduler already started");
  started_ = true;
  for (int i = 0; i < std::max(1, options_.workers); ++i)
    workers_.emplace_back([this] { WorkerLoop(); });
  watchdog_ = std::thread([this] { WatchdogLoop(); });
  if (store_->shared()) listener_ = std::thread([this] { ListenLoop(); });
  return OkStatus();
}

StatusOr<v1::Job> Scheduler::Enqueue(const v1::Job& job, bool* queue_full) {
  *queue_full = false;
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (draining_) return Status(StatusCode::kUnavailable, "the server is shutting down");
  }
  DELTAVOL_ASSIGN_OR_RETURN(v1::Job stored, store_->Insert(job, options_.max_queued, queue_full));
  if (stored.id() == job.id()) {
    const LogScope scope(FieldsOf(job));
    log_->info("job {}: {} (priority {}, mesh {}, scan {})", job.id(),
               job.state() == v1::QUEUED ? "queued" : "result from cache", job.request().priority(),
               job.request().mesh().hash().substr(0, 12),
               job.request().scan().hash().substr(0, 12));
    work_cv_.notify_one();
  }
  return stored;
}

void Scheduler::Overlay(v1::Job* job) const {
  auto it = running_.find(job->id());
  if (it == running_.end()) return;
  job->set_stage(it->second.stage);
  job->set_progress(it->second.progress);
}

StatusOr<v1::Job> Scheduler::Get(const std::string& id) {
  DELTAVOL_ASSIGN_OR_RETURN(v1::Job job, store_->Get(id));
  std::lock_guard<std::mutex> lock(mu_);
  Overlay(&job);
  return job;
}

StatusOr<ListPage> Scheduler::List(const ListQuery& query) {
  DELTAVOL_ASSIGN_OR_RETURN(ListPage page, store_->List(query));
  std::lock_guard<std::mutex> lock(mu_);
  for (v1::Job& job : page.jobs) Overlay(&job);
  return page;
}

StatusOr<v1::Job> Scheduler::Cancel(const std::string& id) {
  std::unique_lock<std::mutex> lock(mu_);
  if (auto it = running_.find(id); it != running_.end()) {
    if (it->second.reason == Reason::kNone) it->second.reason = Reason::kUser;
    it->second.token->Cancel();
    const LogScope scope(it->second.log);
    log_->info("job {}: cancel requested while running", id);
    DELTAVOL_ASSIGN_OR_RETURN(v1::Job job, store_->Get(id));
    Overlay(&job);
    return job;
  }
  // Not running here: this process's claims also happen under mu_, so a QUEUED job stays queued
  // until updated here, unless another replica claims it first (the update then fails and the
  // job is RUNNING there).
  DELTAVOL_ASSIGN_OR_RETURN(v1::Job job, store_->Get(id));
  if (job.state() == v1::QUEUED) {
    v1::Job cancelled = job;
    cancelled.set_state(v1::CANCELLED);
    *cancelled.mutable_finish_time() = TimeUtil::GetCurrentTime();
    SetError(&cancelled, StatusCode::kCancelled, "cancelled by a client while queued");
    const Status st = store_->Update(cancelled, v1::QUEUED, job.attempt());
    if (st.ok()) {
      lock.unlock();
      const LogScope scope(FieldsOf(job));
      log_->info("job {}: cancelled while queued", id);
      events_->Notify(id);
      return cancelled;
    }
    if (st.code() != StatusCode::kFailedPrecondition) return st;
    DELTAVOL_ASSIGN_OR_RETURN(job, store_->Get(id));
  }
  if (job.state() != v1::RUNNING) return job;
  // Running on another replica: it sees the request at its next lease renewal.
  DELTAVOL_ASSIGN_OR_RETURN(job, store_->RequestCancel(id));
  lock.unlock();
  const LogScope scope(FieldsOf(job));
  log_->info("job {}: cancel requested; it runs on {}", id,
             job.state() == v1::RUNNING ? "another replica" : "no replica any more");
  return job;
}

void Scheduler::WorkerLoop() {
  std::unique_lock<std::mutex> lock(mu_);
  const Lease lease{options_.owner, options_.lease};
  while (!draining_) {
    auto claimed = store_->ClaimNext(lease);
    if (!claimed.ok()) {
      log_->error("claiming a job failed: {}", claimed.status().message());
      work_cv_.wait_for(lock, options_.poll);
      continue;
    }
    if (!claimed->has_value()) {
      work_cv_.wait_for(lock, options_.poll);
      continue;
    }
    v1::Job job = std::move((*claimed)->job);
    const int64_t fence = (*claimed)->fence;
    Running& r = running_[job.id()];
    r.token = std::make_shared<CancelToken>();
    r.fence = fence;
    r.timeout_s = std::min(kMaxTimeoutSeconds, job.request().timeout_seconds() > 0
                                                   ? job.request().timeout_seconds()
                                                   : options_.default_timeout_s);
    r.deadline = Clock::now() + std::chrono::seconds(r.timeout_s);
    r.stage = job.stage();
    r.log = FieldsOf(job);
    Metrics::Get().Workers(static_cast<int>(running_.size()), std::max(1, options_.workers));
    auto token = r.token;
    lock.unlock();
    const LogScope scope(FieldsOf(job));
    log_->info("job {}: running (attempt {})", job.id(), job.attempt());
    events_->Notify(job.id());
    RunOne(std::move(job), fence, std::move(token));
    lock.lock();
  }
}

void Scheduler::RunOne(v1::Job job, int64_t fence, std::shared_ptr<CancelToken> token) {
  const std::string id = job.id();
  const int attempt = job.attempt();
  const auto t0 = Clock::now();
  auto progress = [&](std::string_view stage, double fraction) {
    {
      std::lock_guard<std::mutex> lock(mu_);
      auto it = running_.find(id);
      if (it == running_.end()) return;
      it->second.stage = std::string(stage);
      it->second.progress = fraction;
    }
    events_->Notify(id);
  };
  v1::Job out = job;
  Status st;
  try {
    st = executor_(job, *token, progress, &out);
  } catch (const std::exception& e) {
    st = InternalError(std::string("internal error: ") + e.what());
  } catch (...) {
    st = InternalError("internal error: unknown exception");
  }
  Reason reason;
  int64_t timeout_s;
  {
    std::lock_guard<std::mutex> lock(mu_);
    reason = running_[id].reason;
    timeout_s = running_[id].timeout_s;
  }
  const double seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  out.set_stage("");
  out.set_progress(st.ok() ? 1.0 : out.progress());
  bool info = false;
  const std::string outcome = Settle(st, reason, attempt, timeout_s, seconds, &out, &info);
  const Status saved = Commit(out, reason, attempt, fence);
  // What happened, logged once the store took it (a refused commit is logged instead).
  if (reason == Reason::kLost) {
    log_->warn("job {}: lease lost after {:.3f} s; this attempt's result is discarded", id,
               seconds);
  } else if (saved.code() == StatusCode::kFailedPrecondition) {
    log_->warn(
        "job {}: the store refused this attempt's result ({}): its lease ran out and "
        "another replica took the job",
        id, outcome);
  } else if (!saved.ok()) {
    log_->error("job {}: cannot store the result ({}): {}", id, outcome, saved.ToString());
  } else {
    log_->log(info ? spdlog::level::info : spdlog::level::warn, "job {}: {}", id, outcome);
    if (out.state() != v1::QUEUED) {
      Metrics::Get().JobFinished(v1::JobState_Name(out.state()), seconds);
    }
  }
  Metrics::Get().WorkerBusySeconds(seconds);
  idle_cv_.notify_all();
  if (saved.ok() && reason != Reason::kLost && out.state() == v1::QUEUED) work_cv_.notify_one();
  events_->Notify(id);
}

std::string Scheduler::Settle(const Status& st, Reason reason, int attempt, int64_t timeout_s,
                              double seconds, v1::Job* out, bool* info) const {
  std::string outcome;
  *info = false;
  if (reason == Reason::kLost) {
    // Another replica rescued the job after this lease ran out: the fence refuses whatever this
    // attempt would commit, so it commits nothing.
  } else if (st.ok()) {
    out->set_state(v1::SUCCEEDED);
    out->clear_error();
    *info = true;
    outcome = fmt::format("succeeded in {:.3f} s", seconds);
  } else if (reason == Reason::kDrain) {
    out->set_state(v1::QUEUED);
    out->set_attempt(attempt - 1);  // interrupted by the shutdown, not by the job
    outcome = fmt::format("interrupted by shutdown after {:.3f} s; queued again", seconds);
  } else if (reason == Reason::kUser) {
    out->set_state(v1::CANCELLED);
    SetError(out, StatusCode::kCancelled, "cancelled by a client while running");
    *info = true;
    outcome = fmt::format("cancelled after {:.3f} s", seconds);
  } else if (reason == Reason::kTimeout) {
    out->set_state(v1::FAILED);
    SetError(out, StatusCode::kDeadlineExceeded,
             "the job exceeded its time limit of " + std::to_string(timeout_s) + " s");
    outcome = fmt::format("timed out after {:.3f} s", seconds);
  } else if (Transient(st.code()) && attempt < options_.max_attempts) {
    out->set_state(v1::QUEUED);
    SetError(out, st.code(), "attempt " + std::to_string(attempt) + " failed: " + st.message());
    outcome = fmt::format("attempt {} failed ({}); queued again", attempt, st.ToString());
  } else {
    out->set_state(v1::FAILED);
    SetError(out, st.code(), st.message());
    outcome = "failed: " + st.ToString();
  }
  if (out->state() != v1::QUEUED) *out->mutable_finish_time() = TimeUtil::GetCurrentTime();
  return outcome;
}

Status Scheduler::Commit(const v1::Job& out, Reason reason, int attempt, int64_t fence) {
  Status saved;
  for (auto retry_until = Clock::now() + options_.lease;;) {
    // The store update and the removal from running_ happen together, so Get never sees the
    // job neither running nor finished.
    std::unique_lock<std::mutex> lock(mu_);
    if (reason != Reason::kLost) saved = store_->Update(out, v1::RUNNING, attempt, fence);
    // The store is unreachable (a shared database restarting): the job is still this worker's
    // while its lease lasts, so try again until then; past it, another replica re-runs it.
    if (saved.code() == StatusCode::kUnavailable && store_->shared() &&
        Clock::now() < retry_until) {
      lock.unlock();
      log_->warn("job {}: cannot store the result yet ({}); retrying", out.id(), saved.message());
      std::this_thread::sleep_for(std::chrono::milliseconds(250));
      continue;
    }
    running_.erase(out.id());
    Metrics::Get().Workers(static_cast<int>(running_.size()), std::max(1, options_.workers));
    return saved;
  }
}

void Scheduler::WatchdogLoop() {
  std::unique_lock<std::mutex> lock(mu_);
  auto next_beat = Clock::now();
  while (!draining_ || !running_.empty()) {
    const auto now = Clock::now();
    for (auto& [id, r] : running_) {
      if (r.reason == Reason::kNone && now > r.deadline) {
        r.reason = Reason::kTimeout;
        r.token->Cancel();
        const LogScope scope(r.log);
        log_->warn("job {}: time limit of {} s reached; cancelling", id, r.timeout_s);
      }
    }
    if (store_->shared() && now >= next_beat) {
      next_beat = now + options_.heartbeat;
      lock.unlock();
      Heartbeat();
      lock.lock();
    }
    idle_cv_.wait_for(lock, std::chrono::milliseconds(100));
  }
}

void Scheduler::Heartbeat() {
  struct Held {
    std::string id;
    int64_t fence;
    std::string stage;
    double progress;
    LogFields log;
  };
  std::vector<Held> held;
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (const auto& [id, r] : running_) held.push_back({id, r.fence, r.stage, r.progress, r.log});
  }
  const Lease lease{options_.owner, options_.lease};
  for (const auto& [id, fence, stage, progress, fields] : held) {
    const LogScope scope(fields);
    bool cancel = false;
    const Status st = store_->Renew(id, fence, lease, stage, progress, &cancel);
    if (!st.ok() && st.code() != StatusCode::kFailedPrecondition) {
      // The store is unreachable: keep working; if the lease runs out meanwhile, the fence
      // refuses the commit.
      log_->warn("job {}: cannot renew the lease: {}", id, st.ToString());
      continue;
    }
    std::lock_guard<std::mutex> lock(mu_);
    auto it = running_.find(id);
    if (it == running_.end() || it->second.fence != fence) continue;
    if (!st.ok()) {
      if (it->second.reason != Reason::kLost) {
        it->second.reason = Reason::kLost;
        it->second.token->Cancel();
        log_->warn("job {}: lease lost ({}); stopping it", id, st.message());
      }
    } else if (cancel && it->second.reason == Reason::kNone) {
      it->second.reason = Reason::kUser;
      it->second.token->Cancel();
      log_->info("job {}: cancel requested through another replica", id);
    }
  }
  auto rescued = store_->RescueExpired(options_.max_attempts);
  if (!rescued.ok()) {
    log_->warn("rescuing expired leases failed: {}", rescued.status().ToString());
    return;
  }
  // Watchers here of jobs that change on other replicas: re-read them.
  events_->NotifyAll();
  for (const v1::Job& job : *rescued) {
    const LogScope scope(FieldsOf(job));
    if (job.state() == v1::FAILED) {
      log_->error("job {}: its worker stopped (lease expired) on {} attempts; failed", job.id(),
                  job.attempt());
    } else {
      log_->warn("job {}: its worker stopped (lease expired, attempt {}); queued again", job.id(),
                 job.attempt());
    }
    events_->Notify(job.id());
  }
  if (!rescued->empty()) work_cv_.notify_all();
}

void Scheduler::ListenLoop() {
  for (;;) {
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (draining_) return;
    }
    if (store_->WaitForWork(std::chrono::milliseconds(500))) work_cv_.notify_all();
  }
}

void Scheduler::Drain(Clock::time_point deadline) {
  {
    std::unique_lock<std::mutex> lock(mu_);
    if (!started_) return;
    draining_ = true;
    work_cv_.notify_all();
    if (!running_.empty()) {
      log_->info("draining: waiting for {} running job(s)", running_.size());
    }
    idle_cv_.wait_until(lock, deadline, [&] { return running_.empty(); });
    for (auto& [id, r] : running_) {
      r.reason = Reason::kDrain;
      r.token->Cancel();
    }
  }
  for (std::thread& t : workers_) t.join();
  workers_.clear();
  if (listener_.joinable()) listener_.join();
  idle_cv_.notify_all();
  if (watchdog_.joinable()) watchdog_.join();
  std::lock_guard<std::mutex> lock(mu_);
  started_ = false;
}

bool Scheduler::draining() const {
  std::lock_guard<std::mutex> lock(mu_);
  return draining_;
}

int Scheduler::running() const {
  std::lock_guard<std::mutex> lock(mu_);
  return static_cast<int>(running_.size());
}

}  // namespace deltavol::server
