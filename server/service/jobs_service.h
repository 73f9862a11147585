// deltavol.v1.Jobs on the callback API. Submit validates everything it can (digests, settings,
// formats, transform, labels) and stores the job; geometry runs on the scheduler's workers.
// Watch streams hold no thread: they are woken by JobEvents and keep one write in flight.
#pragma once

#include <string>

#include "deltavol/v1/jobs.grpc.pb.h"
#include "queue/job_events.h"
#include "queue/scheduler.h"
#include "security/auth.h"
#include "storage/blob_store.h"

namespace deltavol::server {

struct JobsOptions {
  int64_t max_blob_bytes = 4LL << 30;
  int64_t max_message_bytes = 4 << 20;
  int64_t chunk_bytes = 1 << 20;
  int64_t max_queued = 1000;
  int workers = 1;
  int64_t default_timeout_s = 3600;
  int max_attempts = 3;
  int retry_after_s = 5;  // RetryInfo of a full queue
};

class JobsService final : public v1::Jobs::CallbackService {
 public:
  // Every call is checked by `auth` (security/auth.h) before it does anything.
  JobsService(Scheduler* scheduler, JobEvents* events, BlobStore* blobs, const Authenticator* auth,
              JobsOptions options)
      : scheduler_(scheduler), events_(events), blobs_(blobs), auth_(auth), options_(options) {}

  grpc::ServerUnaryReactor* Submit(grpc::CallbackServerContext* ctx,
                                   const v1::SubmitRequest* request, v1::Job* response) override;
  grpc::ServerUnaryReactor* Get(grpc::CallbackServerContext* ctx, const v1::GetJobRequest* request,
                                v1::Job* response) override;
  grpc::ServerWriteReactor<v1::Job>* Watch(grpc::CallbackServerContext* ctx,
                                           const v1::WatchJobRequest* request) override;
  grpc::ServerUnaryReactor* Cancel(grpc::CallbackServerContext* ctx,
                                   const v1::CancelJobRequest* request, v1::Job* response) override;
  grpc::ServerUnaryReactor* List(grpc::CallbackServerContext* ctx,
                                 const v1::ListJobsRequest* request,
                                 v1::ListJobsResponse* response) override;
  grpc::ServerUnaryReactor* Capabilities(grpc::CallbackServerContext* ctx,
                                         const v1::CapabilitiesRequest* request,
                                         v1::ServerCapabilities* response) override;

 private:
  grpc::Status DoSubmit(const v1::SubmitRequest& request, const v1::TraceContext& trace,
                        const Identity& who, v1::Job* response);
  // The job `id` if the caller may do `action` on it (NOT_FOUND, UNAUTHENTICATED or
  // PERMISSION_DENIED otherwise).
  StatusOr<v1::Job> Authorized(const grpc::CallbackServerContext& ctx, Action action,
                               const std::string& id) const;

  Scheduler* scheduler_;
  JobEvents* events_;
  BlobStore* blobs_;
  const Authenticator* auth_;
  JobsOptions options_;
};

}  // namespace deltavol::server
