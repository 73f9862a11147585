#include "rpc/client.h"

#include <grpcpp/grpcpp.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <mutex>
#include <optional>
#include <random>
#include <thread>

#include "deltavol/v1/cas.grpc.pb.h"
#include "deltavol/v1/jobs.grpc.pb.h"
#include "digest/digest.h"
#include "google/rpc/error_details.pb.h"
#include "google/rpc/status.pb.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "io/file_buffer.h"
#include "trace/trace_context.h"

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
    ctx->AddMetadata(trace::kRequestIdKey, options.request_id);
    ctx->AddMetadata(trace::kTraceparentKey, options.traceparent);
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
    const double asked =
        st.error_code() == grpc::StatusCode::RESOURCE_EXHAUSTED ? RetryDelay(st) : -1;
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

// 32 random hex characters: a digest-last upload's id.
std::string RandomUploadId() {
  std::random_device rd;
  std::mt19937_64 gen((static_cast<uint64_t>(rd()) << 32) ^ rd());
  char buf[33];
  std::snprintf(buf, sizeof buf, "%016llx%016llx", static_cast<unsigned long long>(gen()),
                static_cast<unsigned long long>(gen()));
  return buf;
}

// The blob's digest, computed by a thread of its own while the upload streams.
class BackgroundDigest {
 public:
  explicit BackgroundDigest(std::string_view data)
      : thread_([this, data] {
          v1::Digest d = digest::DigestOf(data);
          std::lock_guard<std::mutex> lock(mu_);
          digest_ = std::move(d);
        }) {}
  ~BackgroundDigest() { Wait(); }
  // The digest if it is ready.
  std::optional<v1::Digest> Peek() {
    std::lock_guard<std::mutex> lock(mu_);
    return digest_;
  }
  const v1::Digest& Wait() {
    if (thread_.joinable()) thread_.join();
    return *digest_;
  }

 private:
  std::mutex mu_;
  std::optional<v1::Digest> digest_;
  std::thread thread_;
};

// Asks QueryWriteStatus how much the server holds of an upload (0 for a new one); INTERNAL if
// the answer does not fit a `size`-byte blob.
grpc::Status CommittedSize(const Client::Impl& impl, const v1::QueryWriteStatusRequest& req,
                           int64_t size, v1::QueryWriteStatusResponse* resp) {
  grpc::ClientContext ctx;
  impl.Prepare(&ctx, impl.options.deadline_s);
  grpc::Status st = impl.cas->QueryWriteStatus(&ctx, req, resp);
  if (st.ok() && (resp->committed_size() < 0 || resp->committed_size() > size)) {
    return grpc::Status(grpc::StatusCode::INTERNAL,
                        "the server reports " + std::to_string(resp->committed_size()) +
                            " bytes committed of a " + std::to_string(size) + "-byte blob");
  }
  return st;
}

// Streams data[offset, end) in chunks of chunk_bytes, one Write call. `name(first, last, req)`
// sets each request's naming fields (digest, upload_id) before it is sent. One request is
// reused for every chunk: its buffer is allocated (and paged in) once. A stream that ends
// before the blob is complete is UNAVAILABLE, so that WithRetry resumes it.
template <typename NameFn>
grpc::Status StreamChunks(const Client::Impl& impl, grpc::ClientContext* ctx, std::string_view data,
                          int64_t offset, const ByteProgress& progress, NameFn&& name,
                          v1::WriteResponse* resp) {
  const int64_t size = static_cast<int64_t>(data.size());
  auto writer = impl.cas->Write(ctx, resp);
  v1::WriteRequest req;
  bool first = true;
  do {
    const int64_t n = std::min(impl.options.chunk_bytes, size - offset);
    name(first, offset + n == size, &req);
    first = false;
    req.set_write_offset(offset);
    req.mutable_data()->assign(data.data() + offset, static_cast<size_t>(n));
    req.set_finish_write(offset + n == size);
    if (!writer->Write(req)) break;  // the server ended the call (Finish tells why)
    offset += n;
    if (progress) progress(offset, size);
  } while (offset < size);
  writer->WritesDone();
  grpc::Status done = writer->Finish();
  if (done.ok() && resp->committed_size() != size) {
    return grpc::Status(grpc::StatusCode::UNAVAILABLE,
                        "upload stopped at " + std::to_string(resp->committed_size()) + " of " +
                            std::to_string(size) + " bytes");
  }
  return done;
}

// Digest last (cas.proto): streams `data` under upload id `id` while `hashing` hashes it; the
// first chunk sent after the hash is ready carries it (the last chunk waits for it). A broken
// stream resumes from QueryWriteStatus(upload_id) within the retry budget.
Status UploadDigestLastAs(const Client::Impl& impl, std::string_view data, const std::string& id,
                          BackgroundDigest& hashing, const ByteProgress& progress, bool* uploaded) {
  const int64_t size = static_cast<int64_t>(data.size());
  bool stored = false;
  DELTAVOL_RETURN_IF_ERROR(WithRetry(
      impl, "upload " + id, StreamDeadline(impl.options, size), [&](grpc::ClientContext* ctx) {
        v1::QueryWriteStatusRequest qreq;
        qreq.mutable_digest()->set_size_bytes(size);
        qreq.set_upload_id(id);
        v1::QueryWriteStatusResponse qresp;
        grpc::Status st = CommittedSize(impl, qreq, size, &qresp);
        if (!st.ok()) return st;
        bool hash_sent = false;
        auto name = [&](bool first, bool last, v1::WriteRequest* req) {
          req->clear_digest();
          req->clear_upload_id();
          if (first) {
            req->set_upload_id(id);
            req->mutable_digest()->set_size_bytes(size);
          }
          if (hash_sent) return;
          std::optional<v1::Digest> d = last ? hashing.Wait() : hashing.Peek();
          if (d) {
            *req->mutable_digest() = *d;
            hash_sent = true;
          }
        };
        v1::WriteResponse resp;
        st = StreamChunks(impl, ctx, data, qresp.committed_size(), progress, name, &resp);
        stored = st.ok() && !resp.already_stored();
        return st;
      }));
  if (uploaded) *uploaded = stored;
  return OkStatus();
}

// Under the id UploadIdFor derives (a new process of this client resumes it), or, when the
// server refuses the digest because the partial upload under that id held other bytes, once
// more under a random id.
StatusOr<v1::Digest> UploadDigestLast(const Client::Impl& impl, std::string_view data,
                                      const ByteProgress& progress, bool* uploaded) {
  if (uploaded) *uploaded = false;
  BackgroundDigest hashing(data);
  Status st = UploadDigestLastAs(impl, data, UploadIdFor(impl.options.upload_namespace, data),
                                 hashing, progress, uploaded);
  if (st.code() == StatusCode::kInvalidArgument &&
      st.message().find("digest mismatch") != std::string::npos) {
    st = UploadDigestLastAs(impl, data, RandomUploadId(), hashing, progress, uploaded);
  }
  DELTAVOL_RETURN_IF_ERROR(st);
  return hashing.Wait();
}

}  // namespace

std::string UploadIdFor(const std::string& upload_namespace, std::string_view data) {
  constexpr size_t kEnd = 1 << 20, kWindow = 4096, kWindows = 64;
  std::string key = upload_namespace + '\n' + std::to_string(data.size()) + '\n';
  key.append(data.substr(0, kEnd));
  if (data.size() > 2 * kEnd) {
    const size_t middle = data.size() - 2 * kEnd;
    for (size_t k = 0; k < kWindows; ++k) {
      key.append(data.substr(kEnd + middle * k / kWindows, std::min(kWindow, middle)));
    }
  }
  if (data.size() > kEnd) key.append(data.substr(std::max(kEnd, data.size() - kEnd)));
  return digest::DigestOf(key).hash().substr(0, 32);
}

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
  if (!options.request_id.empty() && !trace::ValidRequestId(options.request_id)) {
    return InvalidArgumentError("request id '" + options.request_id +
                                "': 1-128 printable ASCII characters without spaces");
  }
  if (!options.traceparent.empty() && !trace::ValidTraceparent(options.traceparent)) {
    return InvalidArgumentError("traceparent '" + options.traceparent +
                                "' is not a W3C trace context (00-<32 hex>-<16 hex>-<2 hex>)");
  }
  if (options.chunk_bytes < 1024 || options.chunk_bytes > (3 << 20)) {
    return InvalidArgumentError("chunk size must be in [1 KiB, 3 MiB]");
  }
  if (options.client_cert_file.empty() != options.client_key_file.empty()) {
    return InvalidArgumentError("mTLS needs both --client-cert and --client-key");
  }
  if (!options.tls && !(options.ca_file.empty() && options.client_cert_file.empty() &&
                        options.tls_server_name.empty())) {
    return InvalidArgumentError("--ca-file, --client-cert and --tls-server-name need --tls");
  }
  std::shared_ptr<grpc::ChannelCredentials> creds = grpc::InsecureChannelCredentials();
  grpc::ChannelArguments args;
  if (options.tls) {
    grpc::SslCredentialsOptions ssl;
    const auto read_pem = [](const std::string& path, std::string* out) -> Status {
      DELTAVOL_ASSIGN_OR_RETURN(io::FileContents pem, io::ReadFile(path, 1 << 20));
      *out = std::string(pem.view());
      return OkStatus();
    };
    if (!options.ca_file.empty())
      DELTAVOL_RETURN_IF_ERROR(read_pem(options.ca_file, &ssl.pem_root_certs));
    if (!options.client_cert_file.empty()) {
      DELTAVOL_RETURN_IF_ERROR(read_pem(options.client_cert_file, &ssl.pem_cert_chain));
      DELTAVOL_RETURN_IF_ERROR(read_pem(options.client_key_file, &ssl.pem_private_key));
    }
    creds = grpc::SslCredentials(ssl);
    if (!options.tls_server_name.empty()) {
      args.SetSslTargetNameOverride(options.tls_server_name);
    }
  }
  args.SetMaxReceiveMessageSize(16 << 20);
  auto impl = std::make_unique<Impl>();
  impl->options = options;
  if (impl->options.request_id.empty()) impl->options.request_id = trace::NewRequestId();
  if (impl->options.traceparent.empty()) impl->options.traceparent = trace::NewTraceparent();
  if (impl->options.upload_namespace.empty()) {
    char host[256] = "";
    ::gethostname(host, sizeof host - 1);
    impl->options.upload_namespace = std::string(host) + ":" + std::to_string(::getuid());
  }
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
  DELTAVOL_RETURN_IF_ERROR(WithRetry(
      *impl_, "FindMissing", impl_->options.deadline_s,
      [&](grpc::ClientContext* ctx) { return impl_->cas->FindMissing(ctx, req, &resp); }));
  return std::vector<v1::Digest>(resp.missing().begin(), resp.missing().end());
}

StatusOr<v1::Digest> Client::Upload(std::string_view data, const ByteProgress& progress,
                                    bool* uploaded) {
  const int64_t threshold = impl_->options.digest_last_bytes;
  if (threshold > 0 && static_cast<int64_t>(data.size()) >= threshold) {
    return UploadDigestLast(*impl_, data, progress, uploaded);
  }
  const v1::Digest d = digest::DigestOf(data);
  if (uploaded) *uploaded = false;
  DELTAVOL_ASSIGN_OR_RETURN(auto missing, FindMissing({d}));
  if (missing.empty()) return d;
  const std::string what = "upload of " + digest::ToString(d);
  bool stored = false;  // by this call (another client may store it meanwhile)
  DELTAVOL_RETURN_IF_ERROR(WithRetry(
      *impl_, what, StreamDeadline(impl_->options, d.size_bytes()), [&](grpc::ClientContext* ctx) {
        // Resume from what the server holds (0 for a new upload).
        v1::QueryWriteStatusRequest qreq;
        *qreq.mutable_digest() = d;
        v1::QueryWriteStatusResponse qresp;
        grpc::Status st = CommittedSize(*impl_, qreq, d.size_bytes(), &qresp);
        if (!st.ok() || qresp.complete()) return st;
        auto name = [&](bool first, bool, v1::WriteRequest* req) {
          if (first) {
            *req->mutable_digest() = d;
          } else {
            req->clear_digest();
          }
        };
        v1::WriteResponse resp;
        st = StreamChunks(*impl_, ctx, data, qresp.committed_size(), progress, name, &resp);
        stored = st.ok() && !resp.already_stored();
        return st;
      }));
  if (uploaded) *uploaded = stored;
  return d;
}

StatusOr<std::string> Client::Read(const v1::Digest& d, const ByteProgress& progress) {
  std::string out;
  out.reserve(static_cast<size_t>(std::max<int64_t>(0, d.size_bytes())));
  DELTAVOL_RETURN_IF_ERROR(
      WithRetry(*impl_, "read of " + digest::ToString(d),
                StreamDeadline(impl_->options, d.size_bytes()), [&](grpc::ClientContext* ctx) {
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
    return Status(StatusCode::kDataLoss,
                  "blob " + digest::ToString(d) + " arrived corrupted (digest mismatch)");
  }
  return out;
}

StatusOr<v1::Job> Client::Submit(const v1::SubmitRequest& request) {
  v1::Job job;
  DELTAVOL_RETURN_IF_ERROR(
      WithRetry(*impl_, "Submit", impl_->options.deadline_s,
                [&](grpc::ClientContext* ctx) { return impl_->jobs->Submit(ctx, request, &job); }));
  return job;
}

StatusOr<v1::Job> Client::Get(const std::string& id) {
  v1::GetJobRequest req;
  req.set_id(id);
  v1::Job job;
  DELTAVOL_RETURN_IF_ERROR(
      WithRetry(*impl_, "Get", impl_->options.deadline_s,
                [&](grpc::ClientContext* ctx) { return impl_->jobs->Get(ctx, req, &job); }));
  return job;
}

StatusOr<v1::Job> Client::Cancel(const std::string& id) {
  v1::CancelJobRequest req;
  req.set_id(id);
  v1::Job job;
  DELTAVOL_RETURN_IF_ERROR(
      WithRetry(*impl_, "Cancel", impl_->options.deadline_s,
                [&](grpc::ClientContext* ctx) { return impl_->jobs->Cancel(ctx, req, &job); }));
  return job;
}

StatusOr<v1::ListJobsResponse> Client::List(const v1::ListJobsRequest& request) {
  v1::ListJobsResponse resp;
  DELTAVOL_RETURN_IF_ERROR(
      WithRetry(*impl_, "List", impl_->options.deadline_s,
                [&](grpc::ClientContext* ctx) { return impl_->jobs->List(ctx, request, &resp); }));
  return resp;
}

StatusOr<v1::ServerCapabilities> Client::Capabilities() {
  v1::ServerCapabilities caps;
  DELTAVOL_RETURN_IF_ERROR(
      WithRetry(*impl_, "Capabilities", impl_->options.deadline_s, [&](grpc::ClientContext* ctx) {
        return impl_->jobs->Capabilities(ctx, v1::CapabilitiesRequest(), &caps);
      }));
  return caps;
}

StatusOr<std::string> Client::Health(const std::string& service) {
  grpc::health::v1::HealthCheckResponse resp;
  // No retries: the answer is about now.
  grpc::ClientContext ctx;
  impl_->Prepare(&ctx, impl_->options.deadline_s);
  grpc::health::v1::HealthCheckRequest req;
  req.set_service(service);
  const grpc::Status st = impl_->health->Check(&ctx, req, &resp);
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

StatusOr<std::vector<std::string>> Client::FetchOutputs(const v1::Job& job,
                                                        const std::string& dir) {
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
