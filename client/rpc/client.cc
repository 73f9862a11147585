#include "rpc/client.h"

#include <grpcpp/grpcpp.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <thread>

#include "deltavol/v1/cas.grpc.pb.h"
#include "deltavol/v1/jobs.grpc.pb.h"
#include "digest/digest.h"
#include "google/rpc/error_details.pb.h"
#include "google/rpc/status.pb.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "io/file_buffer.h"

namespace deltavol::client {

struct Client::Impl {
  ClientOptions options;
  std::shared_ptr<grpc::Channel> channel;
  std::unique_ptr<v1::ContentStore::Stub> cas;
  std::unique_ptr<v1::Jobs::Stub> jobs;
  std::unique_ptr<grpc::health::v1::Health::Stub> health;

  void Prepare(grpc::ClientContext* ctx, double seconds) const {
    ctx->set_deadline(std::chrono::system_clock::now() +
                      std::chrono::milliseconds(static_cast<int64_t>(seconds * 1000)));
    if (!options.token.empty()) ctx->AddMetadata("authorization", "Bearer " + options.token);
  }
};

namespace {

// The delay a RESOURCE_EXHAUSTED status asks for (google.rpc.RetryInfo), or -1 if it has none.
double RetryDelay(const grpc::Status& st) {
  google::rpc::Status details;
  if (st.error_details().empty() || !details.ParseFromString(st.error_details())) return -1;
  for (const auto& any : details.details()) {
    google::rpc::RetryInfo info;
    if (any.UnpackTo(&info)) {
      return info.retry_delay().seconds() + info.retry_delay().nanos() * 1e-9;
    }
  }
  return -1;
}

Status FromGrpc(const grpc::Status& st, const std::string& what) {
  if (st.ok()) return OkStatus();
  return Status(static_cast<StatusCode>(st.error_code()), what + ": " + st.error_message());
}

// Runs `call(ctx)` with a fresh context per attempt; retries UNAVAILABLE and a RESOURCE_EXHAUSTED
// that carries RetryInfo, with exponential backoff.
template <typename Call>
Status WithRetry(const Client::Impl& impl, const std::string& what, double deadline_s,
                 Call&& call) {
  double delay = impl.options.backoff_s;
  for (int attempt = 0;; ++attempt) {
    grpc::ClientContext ctx;
    impl.Prepare(&ctx, deadline_s);
    const grpc::Status st = call(&ctx);
    if (st.ok()) return OkStatus();
    const double asked = st.error_code() == grpc::StatusCode::RESOURCE_EXHAUSTED ? RetryDelay(st) : -1;
    // ABORTED: a concurrency conflict (e.g. the server still closing a broken upload stream).
    const bool retry = st.error_code() == grpc::StatusCode::UNAVAILABLE ||
                       st.error_code() == grpc::StatusCode::ABORTED || asked >= 0;
    if (!retry || attempt >= impl.options.max_retries) return FromGrpc(st, what);
    std::this_thread::sleep_for(std::chrono::duration<double>(std::max(delay, asked)));
    delay = std::min(delay * 2, 10.0);
  }
}

double StreamDeadline(const ClientOptions& o, int64_t bytes) {
  return o.deadline_s + static_cast<double>(bytes) / 10e6;  // >= 10 MB/s
}

}  // namespace

std::string StateName(v1::JobState state) {
  return state == v1::JOB_STATE_UNSPECIFIED ? "UNSPECIFIED" : v1::JobState_Name(state);
}

bool IsFinished(v1::JobState s) {
  return s == v1::SUCCEEDED || s == v1::FAILED || s == v1::CANCELLED;
}

Client::Client(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Client::~Client() = default;

StatusOr<std::unique_ptr<Client>> Client::Connect(const ClientOptions& options) {
  if (options.server.empty()) return InvalidArgumentError("--server must not be empty");
  if (!options.token.empty() && !options.tls) {
    return InvalidArgumentError("a token is sent only over TLS: add --tls");
  }
  if (!(options.deadline_s > 0)) return InvalidArgumentError("--deadline must be > 0");
  if (options.chunk_bytes < 1024 || options.chunk_bytes > (3 << 20)) {
    return InvalidArgumentError("chunk size must be in [1 KiB, 3 MiB]");
  }
  std::shared_ptr<grpc::ChannelCredentials> creds = grpc::InsecureChannelCredentials();
  if (options.tls) {
    grpc::SslCredentialsOptions ssl;
    if (!options.ca_file.empty()) {
      DELTAVOL_ASSIGN_OR_RETURN(io::FileContents pem, io::ReadFile(options.ca_file, 1 << 20));
      ssl.pem_root_certs = std::string(pem.view());
    }
    creds = grpc::SslCredentials(ssl);
  }
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(16 << 20);
  auto impl = std::make_unique<Impl>();
  impl->options = options;
  impl->channel = grpc::CreateCustomChannel(options.server, creds, args);
  impl->cas = v1::ContentStore::NewStub(impl->channel);
  impl->jobs = v1::Jobs::NewStub(impl->channel);
  impl->health = grpc::health::v1::Health::NewStub(impl->channel);
  return std::unique_ptr<Client>(new Client(std::move(impl)));
}

StatusOr<std::vector<v1::Digest>> Client::FindMissing(const std::vector<v1::Digest>& digests) {
  v1::FindMissingRequest req;
  for (const auto& d : digests) *req.add_digests() = d;
  v1::FindMissingResponse resp;
  DELTAVOL_RETURN_IF_ERROR(WithRetry(*impl_, "FindMissing", impl_->options.deadline_s,
                                     [&](grpc::ClientContext* ctx) {
                                       return impl_->cas->FindMissing(ctx, req, &resp);
                                     }));
  return std::vector<v1::Digest>(resp.missing().begin(), resp.missing().end());
}

StatusOr<v1::Digest> Client::Upload(std::string_view data, const ByteProgress& progress,
                                    bool* uploaded) {
  const v1::Digest d = digest::DigestOf(data);
  if (uploaded) *uploaded = false;
  DELTAVOL_ASSIGN_OR_RETURN(auto missing, FindMissing({d}));
  if (missing.empty()) return d;
  const std::string what = "upload of " + digest::ToString(d);
  const int64_t size = d.size_bytes();
  const int64_t chunk = impl_->options.chunk_bytes;
  DELTAVOL_RETURN_IF_ERROR(WithRetry(
      *impl_, what, StreamDeadline(impl_->options, size), [&](grpc::ClientContext* ctx) {
        // Resume from what the server holds (0 for a new upload).
        grpc::ClientContext qctx;
        impl_->Prepare(&qctx, impl_->options.deadline_s);
        v1::QueryWriteStatusRequest qreq;
        *qreq.mutable_digest() = d;
        v1::QueryWriteStatusResponse qresp;
        grpc::Status st = impl_->cas->QueryWriteStatus(&qctx, qreq, &qresp);
        if (!st.ok()) return st;
        if (qresp.complete()) return grpc::Status::OK;
        v1::WriteResponse resp;
        auto writer = impl_->cas->Write(ctx, &resp);
        int64_t offset = qresp.committed_size();
        if (offset < 0 || offset > size) {
          return grpc::Status(grpc::StatusCode::INTERNAL,
                              "the server reports " + std::to_string(offset) +
                                  " bytes committed of a " + std::to_string(size) + "-byte blob");
        }
        // One request reused for every chunk: its buffer is allocated (and paged in) once.
        v1::WriteRequest req;
        *req.mutable_digest() = d;
        do {
          if (offset > qresp.committed_size()) req.clear_digest();
          const int64_t n = std::min(chunk, size - offset);
          req.set_write_offset(offset);
          req.mutable_data()->assign(data.data() + offset, static_cast<size_t>(n));
          offset += n;
          req.set_finish_write(offset == size);
          if (!writer->Write(req)) break;
          if (progress) progress(offset, size);
        } while (offset < size);
        writer->WritesDone();
        grpc::Status done = writer->Finish();
        if (done.ok() && resp.committed_size() != size) {
          // The stream ended before the blob was complete: resume (retried as UNAVAILABLE).
          return grpc::Status(grpc::StatusCode::UNAVAILABLE,
                              "upload stopped at " + std::to_string(resp.committed_size()) +
                                  " of " + std::to_string(size) + " bytes");
        }
        return done;
      }));
  if (uploaded) *uploaded = true;
  return d;
}

StatusOr<std::string> Client::Read(const v1::Digest& d, const ByteProgress& progress) {
  std::string out;
  out.reserve(static_cast<size_t>(std::max<int64_t>(0, d.size_bytes())));
  DELTAVOL_RETURN_IF_ERROR(WithRetry(
      *impl_, "read of " + digest::ToString(d), StreamDeadline(impl_->options, d.size_bytes()),
      [&](grpc::ClientContext* ctx) {
        v1::ReadRequest req;
        *req.mutable_digest() = d;
        req.set_read_offset(static_cast<int64_t>(out.size()));  // resume after a break
        auto reader = impl_->cas->Read(ctx, req);
        v1::ReadResponse chunk;
        while (reader->Read(&chunk)) {
          out += chunk.data();
          if (progress) progress(static_cast<int64_t>(out.size()), d.size_bytes());
        }
        return reader->Finish();
      }));
  if (digest::Sha256Hex(out) != d.hash() || static_cast<int64_t>(out.size()) != d.size_bytes()) {
    return Status(StatusCode::kDataLoss, "blob " + digest::ToString(d) +
                                             " arrived corrupted (digest mismatch)");
  }
  return out;
}

StatusOr<v1::Job> Client::Submit(const v1::SubmitRequest& request) {
  v1::Job job;
  DELTAVOL_RETURN_IF_ERROR(WithRetry(*impl_, "Submit", impl_->options.deadline_s,
                                     [&](grpc::ClientContext* ctx) {
                                       return impl_->jobs->Submit(ctx, request, &job);
                                     }));
  return job;
}

StatusOr<v1::Job> Client::Get(const std::string& id) {
  v1::GetJobRequest req;
  req.set_id(id);
  v1::Job job;
  DELTAVOL_RETURN_IF_ERROR(WithRetry(*impl_, "Get", impl_->options.deadline_s,
                                     [&](grpc::ClientContext* ctx) {
                                       return impl_->jobs->Get(ctx, req, &job);
                                     }));
  return job;
}

StatusOr<v1::Job> Client::Cancel(const std::string& id) {
  v1::CancelJobRequest req;
  req.set_id(id);
  v1::Job job;
  DELTAVOL_RETURN_IF_ERROR(WithRetry(*impl_, "Cancel", impl_->options.deadline_s,
                                     [&](grpc::ClientContext* ctx) {
                                       return impl_->jobs->Cancel(ctx, req, &job);
                                     }));
  return job;
}

StatusOr<v1::ListJobsResponse> Client::List(const v1::ListJobsRequest& request) {
  v1::ListJobsResponse resp;
  DELTAVOL_RETURN_IF_ERROR(WithRetry(*impl_, "List", impl_->options.deadline_s,
                                     [&](grpc::ClientContext* ctx) {
                                       return impl_->jobs->List(ctx, request, &resp);
                                     }));
  return resp;
}

StatusOr<v1::ServerCapabilities> Client::Capabilities() {
  v1::ServerCapabilities caps;
  DELTAVOL_RETURN_IF_ERROR(WithRetry(*impl_, "Capabilities", impl_->options.deadline_s,
                                     [&](grpc::ClientContext* ctx) {
                                       return impl_->jobs->Capabilities(
                                           ctx, v1::CapabilitiesRequest(), &caps);
                                     }));
  return caps;
}

StatusOr<std::string> Client::Health() {
  grpc::health::v1::HealthCheckResponse resp;
  // No retries: the answer is about now.
  grpc::ClientContext ctx;
  impl_->Prepare(&ctx, impl_->options.deadline_s);
  const grpc::Status st =
      impl_->health->Check(&ctx, grpc::health::v1::HealthCheckRequest(), &resp);
  if (!st.ok()) return FromGrpc(st, "health check");
  return grpc::health::v1::HealthCheckResponse::ServingStatus_Name(resp.status());
}

StatusOr<v1::Job> Client::Watch(const std::string& id,
                                const std::function<void(const v1::Job&)>& on_update) {
  v1::Job last;
  bool finished = false;
  // A watch can last as long as the job: no deadline on the stream itself.
  DELTAVOL_RETURN_IF_ERROR(WithRetry(*impl_, "Watch", 1e9, [&](grpc::ClientContext* ctx) {
    v1::WatchJobRequest req;
    req.set_id(id);
    auto reader = impl_->jobs->Watch(ctx, req);
    v1::Job job;
    while (reader->Read(&job)) {
      last = job;
      if (on_update) on_update(job);
      finished = IsFinished(job.state());
    }
    grpc::Status st = reader->Finish();
    if (st.ok() && !finished) {
      return grpc::Status(grpc::StatusCode::UNAVAILABLE, "watch ended before the job finished");
    }
    return st;
  }));
  return last;
}

StatusOr<std::vector<std::string>> Client::FetchOutputs(const v1::Job& job, const std::string& dir) {
  if (job.state() != v1::SUCCEEDED) {
    return FailedPreconditionError("job " + job.id() + " is " + StateName(job.state()) +
                                   ": it has no outputs");
  }
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) return InvalidArgumentError(dir + ": cannot create: " + ec.message());
  std::vector<std::string> written;
  for (const v1::OutputBlob& o : job.result().outputs()) {
    if (o.name().empty() || o.name().find('/') != std::string::npos || o.name()[0] == '.') {
      return InvalidArgumentError("server sent an unsafe output name '" + o.name() + "'");
    }
    DELTAVOL_ASSIGN_OR_RETURN(std::string bytes, Read(o.digest()));
    const std::string path = (std::filesystem::path(dir) / o.name()).string();
    DELTAVOL_RETURN_IF_ERROR(io::WriteFileAtomic(path, bytes));
    written.push_back(path);
  }
  return written;
}

}  // namespace deltavol::client
