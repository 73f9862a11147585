// The deltavold client library: everything `deltavol submit/watch/get/fetch/cancel/list/health/
// capabilities/batch` does over gRPC, through proto/ only. Uploads send only what the server
// lacks (FindMissing; large blobs stream while they are hashed and stop once the server says it
// has them) and resume interrupted uploads (QueryWriteStatus); calls are retried with
// exponential backoff on UNAVAILABLE and on RESOURCE_EXHAUSTED with RetryInfo (a full queue).
#pragma once

#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "common/status.h"
#include "deltavol/v1/cas.pb.h"
#include "deltavol/v1/jobs.pb.h"

namespace deltavol::client {

struct ClientOptions {
  std::string server = "127.0.0.1:50051";  // host:port, or any gRPC target ("dns:///...")
  double deadline_s = 30;                  // per unary call and per upload/download chunk stream
  int max_retries = 6;     // attempts after the first on UNAVAILABLE / RESOURCE_EXHAUSTED
  double backoff_s = 0.2;  // first retry delay, doubled each time (capped at 10 s)
  int64_t chunk_bytes = 1 << 20;
  // Blobs at least this large are uploaded digest last: streamed while a second thread hashes
  // them, the hash sent with a later chunk (the server drops the stream if it holds the blob
  // already). Smaller ones are hashed first and sent only if FindMissing lists them. 0: always
  // digest first.
  int64_t digest_last_bytes = 16 << 20;
  // A digest-last upload's id is derived from this, the blob's size and samples of its bytes
  // (UploadIdFor), so that another process of the same client resumes an upload this one
  // began. Empty: "<host name>:<user id>".
  std::string upload_namespace;
  // Transport security: TLS with the system roots or ca_file (PEM), the server's certificate
  // checked for tls_server_name (default: the host of `server`), mTLS with client_cert_file +
  // client_key_file (PEM), and a bearer token sent as "authorization: Bearer <token>" (only
  // over TLS).
  bool tls = false;
  std::string ca_file;
  std::string tls_server_name;
  std::string client_cert_file, client_key_file;
  std::string token;
  // Sent with every call as the "x-request-id" and "traceparent" metadata (proto/trace): the
  // daemon logs them on every line about a job this client submits. Empty: a new random
  // request id and a new W3C trace per Client. INVALID_ARGUMENT from Connect when malformed.
  std::string request_id;
  std::string traceparent;
};

// bytes done, bytes total
using ByteProgress = std::function<void(int64_t, int64_t)>;

class Client {
 public:
  // INVALID_ARGUMENT for bad options (e.g. a token without TLS, an unreadable ca_file, a
  // client certificate without its key).
  static StatusOr<std::unique_ptr<Client>> Connect(const ClientOptions& options);
  ~Client();

  // Uploads `data` unless the server has it; returns its digest. *uploaded tells whether this
  // call stored the blob (false if the server held it; a digest-last upload may have sent part
  // of it before the hash was known).
  StatusOr<v1::Digest> Upload(std::string_view data, const ByteProgress& progress = nullptr,
                              bool* uploaded = nullptr);
  // Which of `digests` the server lacks.
  StatusOr<std::vector<v1::Digest>> FindMissing(const std::vector<v1::Digest>& digests);
  StatusOr<std::string> Read(const v1::Digest& digest, const ByteProgress& progress = nullptr);

  StatusOr<v1::Job> Submit(const v1::SubmitRequest& request);
  StatusOr<v1::Job> Get(const std::string& id);
  StatusOr<v1::Job> Cancel(const std::string& id);
  StatusOr<v1::ListJobsResponse> List(const v1::ListJobsRequest& request);
  StatusOr<v1::ServerCapabilities> Capabilities();
  // "SERVING", "NOT_SERVING", ... of the whole server (readiness), or of a named health service
  // ("deltavol.liveness": serving until the process stops, also while it drains).
  StatusOr<std::string> Health(const std::string& service = "");

  // Streams the job's states to `on_update` until it is finished; re-attaches when the stream
  // breaks (UNAVAILABLE) within the retry budget. Returns the final job.
  StatusOr<v1::Job> Watch(const std::string& id,
                          const std::function<void(const v1::Job&)>& on_update);

  // Downloads every output of a SUCCEEDED job into `dir` (created), each verified against its
  // digest and written atomically. Returns the paths written.
  StatusOr<std::vector<std::string>> FetchOutputs(const v1::Job& job, const std::string& dir);

  struct Impl;

 private:
  explicit Client(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// "QUEUED", "RUNNING", ...
std::string StateName(v1::JobState state);

// The upload id of a digest-last upload of `data`: 32 hexadecimal characters of SHA-256 over
// `upload_namespace`, the size and 2 MiB of samples (the first and last MiB, 64 windows of
// 4 KiB between). Two blobs of one size that agree in every sample share it: the second then
// resumes the first's partial upload, the server refuses the digest, and the upload starts
// over under a random id.
std::string UploadIdFor(const std::string& upload_namespace, std::string_view data);
bool IsFinished(v1::JobState state);

}  // namespace deltavol::client
