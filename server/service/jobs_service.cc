#include "service/jobs_service.h"

#include <google/protobuf/util/message_differencer.h>
#include <google/protobuf/util/time_util.h>

#include <mutex>
#include <random>

#include "common/log.h"
#include "deltavol/v1/cas.pb.h"
#include "digest/digest.h"
#include "google/rpc/error_details.pb.h"
#include "google/rpc/status.pb.h"
#include "pipeline/pipeline.h"
#include "service/convert.h"
#include "service/rpc_status.h"
#include "service/submit_validation.h"
#include "service/trace_metadata.h"

namespace deltavol::server {
namespace {

using google::protobuf::util::TimeUtil;

grpc::ServerUnaryReactor* Done(grpc::CallbackServerContext* ctx, const grpc::Status& st) {
  auto* reactor = ctx->DefaultReactor();
  reactor->Finish(st);
  return reactor;
}

bool Terminal(v1::JobState s) {
  return s == v1::SUCCEEDED || s == v1::FAILED || s == v1::CANCELLED;
}

// Every output of a stored result is still in the blob store (a budget may have removed some).
bool OutputsStored(BlobStore* blobs, const v1::JobResult& result) {
  for (const auto& o : result.outputs()) {
    if (!blobs->Contains(o.digest())) return false;
  }
  return true;
}

std::string NewJobId() {
  static std::mutex mu;
  static std::mt19937_64 rng(std::random_device{}());
  std::lock_guard<std::mutex> lock(mu);
  char buf[24];
  std::snprintf(buf, sizeof(buf), "j-%016llx", static_cast<unsigned long long>(rng()));
  return buf;
}

// Server-streaming Watch. Woken by JobEvents (any thread) and by its own write completions; it
// reads the job when it is about to write, so a slow client skips states instead of queueing
// them. State is guarded by a mutex shared with the event callback, which outlives the reactor.
class WatchReactor : public grpc::ServerWriteReactor<v1::Job> {
 public:
  struct Shared {
    std::recursive_mutex mu;
    WatchReactor* reactor = nullptr;
  };

  WatchReactor(Scheduler* scheduler, JobEvents* events, std::string id)
      : scheduler_(scheduler),
        events_(events),
        id_(std::move(id)),
        shared_(std::make_shared<Shared>()) {
    std::lock_guard<std::recursive_mutex> lock(shared_->mu);
    shared_->reactor = this;
    handle_ = events_->Subscribe(id_, [shared = shared_] {
      std::lock_guard<std::recursive_mutex> l(shared->mu);
      if (shared->reactor) shared->reactor->Kick();
    });
    Kick();
  }

  void OnWriteDone(bool ok) override {
    std::lock_guard<std::recursive_mutex> lock(shared_->mu);
    writing_ = false;
    if (!ok) return End(grpc::Status(grpc::StatusCode::CANCELLED, "watcher went away"));
    if (last_terminal_) return End(grpc::Status::OK);
    if (dirty_ || events_->closed()) Kick();
  }

  void OnCancel() override {
    std::lock_guard<std::recursive_mutex> lock(shared_->mu);
    if (!writing_) End(grpc::Status(grpc::StatusCode::CANCELLED, "watch cancelled"));
  }

  void OnDone() override {
    {
      std::lock_guard<std::recursive_mutex> lock(shared_->mu);
      shared_->reactor = nullptr;
    }
    handle_.reset();
    delete this;
  }

 private:
  // Needs shared_->mu.
  void Kick() {
    if (finished_) return;
    if (writing_) {
      dirty_ = true;
      return;
    }
    dirty_ = false;
    if (events_->closed()) {
      return End(grpc::Status(grpc::StatusCode::UNAVAILABLE,
                              "the server is shutting down; watch again later"));
    }
    auto job = scheduler_->Get(id_);
    if (!job.ok()) return End(ToGrpc(job.status()));
    // Skip a snapshot identical to the last one written (e.g. a repeated progress value).
    if (sent_any_ && job->state() == message_.state() && job->stage() == message_.stage() &&
        job->progress() == message_.progress()) {
      return;
    }
    message_ = std::move(*job);
    last_terminal_ = Terminal(message_.state());
    writing_ = true;
    sent_any_ = true;
    StartWrite(&message_);
  }

  void End(const grpc::Status& st) {
    if (finished_) return;
    finished_ = true;
    Finish(st);
  }

  Scheduler* scheduler_;
  JobEvents* events_;
  std::string id_;
  std::shared_ptr<Shared> shared_;
  JobEvents::Handle handle_;
  v1::Job message_;
  bool writing_ = false, dirty_ = false, finished_ = false, sent_any_ = false;
  bool last_terminal_ = false;
};

}  // namespace

StatusOr<v1::Job> JobsService::Authorized(const grpc::CallbackServerContext& ctx, Action action,
                                          const std::string& id) const {
  DELTAVOL_ASSIGN_OR_RETURN(Identity who, auth_->Check(ctx, Action::kCapabilities));
  // Any known caller learns only whether the id exists; the job itself needs the role (or to
  // be its submitter).
  DELTAVOL_ASSIGN_OR_RETURN(v1::Job job, scheduler_->Get(id));
  DELTAVOL_RETURN_IF_ERROR(Authenticator::Allow(ctx, who, action, job.submitted_by()));
  return job;
}

grpc::Status JobsService::DoSubmit(const v1::SubmitRequest& req, const v1::TraceContext& trace,
                                   const Identity& who, v1::Job* response) {
  // Everything that can be checked before queueing is checked here, so that a job that is
  // accepted fails later only on the content of its files.
  auto settings = ValidateSubmit(req, options_.max_blob_bytes);
  if (!settings.ok()) return ToGrpc(settings.status());

  google::rpc::PreconditionFailure missing;
  for (const auto& [what, d] : {std::pair{"mesh", &req.mesh()}, std::pair{"scan", &req.scan()}}) {
    if (blobs_->Contains(*d)) continue;
    auto* v = missing.add_violations();
    v->set_type("MISSING");
    v->set_subject("blobs/" + digest::ToString(*d));
    v->set_description(std::string(what) + " blob not found: upload it first");
  }
  if (missing.violations_size() > 0) {
    std::string msg = "missing blobs:";
    for (const auto& v : missing.violations()) msg += " " + v.subject();
    return WithDetail(grpc::StatusCode::FAILED_PRECONDITION, msg, missing);
  }

  v1::Job job;
  job.set_id(NewJobId());
  job.set_state(v1::QUEUED);
  *job.mutable_request() = req;
  *job.mutable_create_time() = TimeUtil::GetCurrentTime();
  job.set_cache_key(CacheKey(req, *settings));
  *job.mutable_trace() = trace;
  job.set_submitted_by(who.name);
  const LogScope scope(FieldsOf(trace, job.id()));
  if (!req.skip_cache_lookup()) {
    // The newest identical job that succeeded (failed results are never cached).
    auto cached = scheduler_->FindCached(job.cache_key());
    if (!cached.ok()) return ToGrpc(cached.status());
    if (cached->has_value() && OutputsStored(blobs_, (*cached)->result())) {
      job.set_state(v1::SUCCEEDED);
      *job.mutable_result() = (*cached)->result();
      job.set_cached(true);
      job.set_cached_from((*cached)->id());
      job.set_progress(1.0);
      *job.mutable_start_time() = job.create_time();
      *job.mutable_finish_time() = job.create_time();
    }
  }
  bool queue_full = false;
  auto stored = scheduler_->Enqueue(job, &queue_full);
  if (!stored.ok()) {
    if (queue_full)
      return RetryLater(std::string(stored.status().message()), options_.retry_after_s);
    return ToGrpc(stored.status());
  }
  if (stored->id() != job.id() && stored->submitted_by() != who.name) {
    // Another identity's job: say nothing of it.
    return ToGrpc(Status(StatusCode::kAlreadyExists,
                         "request_id '" + req.request_id() + "' is taken: use another"));
  }
  if (stored->id() != job.id() &&
      !google::protobuf::util::MessageDifferencer::Equals(stored->request(), req)) {
    return ToGrpc(Status(StatusCode::kAlreadyExists, "request_id '" + req.request_id() +
                                                         "' was used for job " + stored->id() +
                                                         " with a different request"));
  }
  *response = std::move(*stored);
  return grpc::Status::OK;
}

grpc::ServerUnaryReactor* JobsService::Submit(grpc::CallbackServerContext* ctx,
                                              const v1::SubmitRequest* request, v1::Job* response) {
  auto who = auth_->Check(*ctx, Action::kSubmit);
  if (!who.ok()) return Done(ctx, ToGrpc(who.status()));
  return Done(ctx, DoSubmit(*request, TraceOf(*ctx, true), *who, response));
}

grpc::ServerUnaryReactor* JobsService::Get(grpc::CallbackServerContext* ctx,
                                           const v1::GetJobRequest* request, v1::Job* response) {
  auto job = Authorized(*ctx, Action::kReadJob, request->id());
  if (job.ok()) *response = std::move(*job);
  return Done(ctx, ToGrpc(job.status()));
}

grpc::ServerWriteReactor<v1::Job>* JobsService::Watch(grpc::CallbackServerContext* ctx,
                                                      const v1::WatchJobRequest* request) {
  auto job = Authorized(*ctx, Action::kReadJob, request->id());
  if (!job.ok()) {
    class Refused : public grpc::ServerWriteReactor<v1::Job> {
     public:
      explicit Refused(const grpc::Status& s) { Finish(s); }
      void OnDone() override { delete this; }
    };
    return new Refused(ToGrpc(job.status()));
  }
  return new WatchReactor(scheduler_, events_, request->id());
}

grpc::ServerUnaryReactor* JobsService::Cancel(grpc::CallbackServerContext* ctx,
                                              const v1::CancelJobRequest* request,
                                              v1::Job* response) {
  if (auto allowed = Authorized(*ctx, Action::kCancel, request->id()); !allowed.ok()) {
    return Done(ctx, ToGrpc(allowed.status()));
  }
  auto job = scheduler_->Cancel(request->id());
  if (job.ok()) *response = std::move(*job);
  return Done(ctx, ToGrpc(job.status()));
}

grpc::ServerUnaryReactor* JobsService::List(grpc::CallbackServerContext* ctx,
                                            const v1::ListJobsRequest* request,
                                            v1::ListJobsResponse* response) {
  if (auto who = auth_->Check(*ctx, Action::kList); !who.ok()) {
    return Done(ctx, ToGrpc(who.status()));
  }
  ListQuery q;
  for (int s : request->states()) q.states.push_back(static_cast<v1::JobState>(s));
  for (const auto& [k, v] : request->labels()) q.labels.emplace_back(k, v);
  if (request->page_size() < 0 || request->page_size() > 1000) {
    return Done(ctx, ToGrpc(InvalidArgumentError("page_size must be in [0, 1000]")));
  }
  q.limit = request->page_size() > 0 ? request->page_size() : 50;
  if (!request->page_token().empty()) {
    char* end = nullptr;
    const long long seq = std::strtoll(request->page_token().c_str(), &end, 10);
    if (*end != '\0' || seq <= 0) {
      return Done(ctx, ToGrpc(InvalidArgumentError("invalid page_token")));
    }
    q.before_seq = seq;
  }
  auto page = scheduler_->List(q);
  if (!page.ok()) return Done(ctx, ToGrpc(page.status()));
  for (v1::Job& job : page->jobs) {
    job.mutable_result()->clear_report_json();
    *response->add_jobs() = std::move(job);
  }
  if (page->next_before_seq > 0)
    response->set_next_page_token(std::to_string(page->next_before_seq));
  return Done(ctx, grpc::Status::OK);
}

grpc::ServerUnaryReactor* JobsService::Capabilities(grpc::CallbackServerContext* ctx,
                                                    const v1::CapabilitiesRequest*,
                                                    v1::ServerCapabilities* r) {
  if (auto who = auth_->Check(*ctx, Action::kCapabilities); !who.ok()) {
    return Done(ctx, ToGrpc(who.status()));
  }
  r->set_server_version(DELTAVOL_VERSION);
  r->set_pipeline_version(pipeline::kPipelineVersion);
  r->set_max_blob_bytes(options_.max_blob_bytes);
  r->set_max_message_bytes(options_.max_message_bytes);
  r->set_chunk_bytes(options_.chunk_bytes);
  r->set_max_queued_jobs(static_cast<int32_t>(options_.max_queued));
  r->set_workers(options_.workers);
  for (const char* f : {"stl", "obj", "ply"}) r->add_mesh_formats(f);
  for (const char* f : {"ply", "pcd", "xyz"}) r->add_scan_formats(f);
  r->set_default_timeout_seconds(options_.default_timeout_s);
  r->set_max_attempts(options_.max_attempts);
  return Done(ctx, grpc::Status::OK);
}

}  // namespace deltavol::server
