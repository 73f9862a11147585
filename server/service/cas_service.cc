#include "service/cas_service.h"

#include <algorithm>
#include <set>

#include "common/log.h"
#include "common/metrics.h"
#include "digest/digest.h"
#include "service/convert.h"
#include "service/rpc_status.h"
#include "service/trace_metadata.h"

namespace deltavol::server {
namespace {

// A digest-last upload's id: 1-64 characters of [A-Za-z0-9_-] (it names a file).
Status ValidateUploadId(const std::string& id) {
  const bool ok = !id.empty() && id.size() <= 64 && std::all_of(id.begin(), id.end(), [](char c) {
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' ||
           c == '-';
  });
  return ok ? OkStatus()
            : InvalidArgumentError("upload_id must be 1-64 characters of [A-Za-z0-9_-]");
}

// The size of a digest-last upload (its hash may still be empty).
Status ValidateSize(const v1::Digest& d, int64_t max_size) {
  if (d.size_bytes() < 0) return InvalidArgumentError("digest size_bytes must be >= 0");
  if (d.size_bytes() > max_size) {
    return InvalidArgumentError("an upload of " + std::to_string(d.size_bytes()) +
                                " bytes is larger than the server's limit of " +
                                std::to_string(max_size) + " bytes (--max-blob-bytes)");
  }
  return OkStatus();
}

grpc::ServerUnaryReactor* Done(grpc::CallbackServerContext* ctx, const Status& st) {
  auto* reactor = ctx->DefaultReactor();
  reactor->Finish(ToGrpc(st));
  return reactor;
}

// Client-streaming upload: each chunk is appended to the blob's partial file; the last one
// (finish_write) verifies the digest and publishes the blob. Digest last (upload_id set): the
// hash may come with any later message; once it names a blob the store holds, the stream ends
// at once and the partial upload is dropped.
class WriteReactor : public grpc::ServerReadReactor<v1::WriteRequest> {
 public:
  WriteReactor(BlobStore* blobs, int64_t max_blob_bytes, v1::WriteResponse* response,
               std::shared_ptr<void> slot, LogFields log)
      : blobs_(blobs),
        max_blob_bytes_(max_blob_bytes),
        response_(response),
        slot_(std::move(slot)),
        log_(std::move(log)) {
    StartRead(&request_);
  }

  void OnReadDone(bool ok) override {
    if (!ok) {
      // The client half-closed without finish_write: report what is held, so it can resume.
      response_->set_committed_size(upload_ ? upload_->committed_size() : 0);
      return End(grpc::Status::OK);
    }
    const LogScope scope(log_);
    const Status st = Handle();
    if (!st.ok()) return End(ToGrpc(st));
    if (finished_) return End(grpc::Status::OK);
    StartRead(&request_);
  }

  void OnDone() override { delete this; }

 private:
  // Closes the upload session before the call ends, so a client that resumes right after this
  // answer never finds the blob still "in progress".
  void End(const grpc::Status& st) {
    upload_.reset();
    Finish(st);
  }

  Status Handle() {
    if (!upload_) {
      if (!request_.has_digest()) {
        return InvalidArgumentError("the first WriteRequest must carry the blob's digest");
      }
      upload_id_ = request_.upload_id();
      if (upload_id_.empty()) {
        digest_ = request_.digest();
        DELTAVOL_RETURN_IF_ERROR(digest::Validate(digest_, max_blob_bytes_));
        if (blobs_->Contains(digest_)) {  // already stored: nothing to upload
          response_->set_committed_size(digest_.size_bytes());
          response_->set_already_stored(true);
          finished_ = true;
          return OkStatus();
        }
        DELTAVOL_ASSIGN_OR_RETURN(upload_, blobs_->BeginUpload(digest_));
      } else {
        DELTAVOL_RETURN_IF_ERROR(ValidateUploadId(upload_id_));
        DELTAVOL_RETURN_IF_ERROR(ValidateSize(request_.digest(), max_blob_bytes_));
        digest_.set_size_bytes(request_.digest().size_bytes());
        DELTAVOL_ASSIGN_OR_RETURN(upload_,
                                  blobs_->BeginDeferredUpload(upload_id_, digest_.size_bytes()));
        // A resumed upload may name its hash at once (and the blob may be stored by now).
        DELTAVOL_RETURN_IF_ERROR(TakeDigest(request_.digest()));
        if (finished_) return OkStatus();
      }
    } else {
      if (!request_.upload_id().empty() && request_.upload_id() != upload_id_) {
        return InvalidArgumentError("a Write stream carries one upload; got a second upload_id");
      }
      if (request_.has_digest()) DELTAVOL_RETURN_IF_ERROR(TakeDigest(request_.digest()));
      if (finished_) return OkStatus();
    }
    DELTAVOL_RETURN_IF_ERROR(upload_->Append(request_.write_offset(), request_.data()));
    Metrics::Get().UploadBytes(request_.data().size());
    if (request_.finish_write()) {
      if (digest_.hash().empty()) {
        return InvalidArgumentError("finish_write of upload " + upload_id_ +
                                    " without the blob's hash (digest.hash)");
      }
      DELTAVOL_RETURN_IF_ERROR(upload_->Finish(digest_.hash()));
      Logger("cas")->info("stored blob {}", digest::ToString(digest_));
      response_->set_committed_size(digest_.size_bytes());
      finished_ = true;
    }
    return OkStatus();
  }

  // A later message's digest: the same as the first, or for a digest-last upload the same size
  // and (the first time) the hash. A hash naming a blob already stored ends the upload.
  Status TakeDigest(const v1::Digest& d) {
    if (digest::operator==(d, digest_)) return OkStatus();
    if (upload_id_.empty() || !digest_.hash().empty() || d.size_bytes() != digest_.size_bytes()) {
      return InvalidArgumentError("a Write stream carries one blob; got a second digest");
    }
    if (d.hash().empty()) return OkStatus();
    DELTAVOL_RETURN_IF_ERROR(digest::Validate(d, max_blob_bytes_));
    digest_ = d;
    if (blobs_->Contains(digest_)) {
      upload_->Discard();
      Logger("cas")->info("upload {}: blob {} already stored, partial upload dropped", upload_id_,
                          digest::ToString(digest_));
      response_->set_committed_size(digest_.size_bytes());
      response_->set_already_stored(true);
      finished_ = true;
    }
    return OkStatus();
  }

  BlobStore* blobs_;
  int64_t max_blob_bytes_;
  v1::WriteResponse* response_;
  v1::WriteRequest request_;
  v1::Digest digest_;
  std::string upload_id_;
  std::unique_ptr<BlobUpload> upload_;
  bool finished_ = false;
  std::shared_ptr<void> slot_;  // its UploadSlots slot, given back when the stream is done
  LogFields log_;               // the call's request id and trace (service/trace_metadata.h)
};

// The peer address without its port: "ipv4:10.0.0.7:53412" -> "ipv4:10.0.0.7".
std::string ClientOf(const std::string& peer) {
  const size_t colon = peer.rfind(':');
  if (peer.rfind("ipv4:", 0) == 0 || peer.rfind("ipv6:", 0) == 0) {
    if (colon != std::string::npos && colon > 4) return peer.substr(0, colon);
  }
  return peer;
}

// Server-streaming download, one chunk in flight at a time.
class ReadReactor : public grpc::ServerWriteReactor<v1::ReadResponse> {
 public:
  ReadReactor(std::unique_ptr<BlobReader> reader, int64_t offset, int64_t end, int64_t chunk)
      : reader_(std::move(reader)), offset_(offset), end_(end), chunk_(chunk) {
    Next();
  }
  void OnWriteDone(bool ok) override {
    if (!ok) return Finish(grpc::Status(grpc::StatusCode::CANCELLED, "client went away"));
    Next();
  }
  void OnDone() override { delete this; }

 private:
  void Next() {
    if (offset_ >= end_ && sent_any_) return Finish(grpc::Status::OK);
    const Status st =
        reader_->ReadAt(offset_, std::min(chunk_, end_ - offset_), response_.mutable_data());
    if (!st.ok()) return Finish(ToGrpc(st));
    offset_ += static_cast<int64_t>(response_.data().size());
    sent_any_ = true;
    StartWrite(&response_);
  }

  std::unique_ptr<BlobReader> reader_;
  int64_t offset_, end_, chunk_;
  bool sent_any_ = false;
  v1::ReadResponse response_;
};

}  // namespace

grpc::ServerUnaryReactor* CasService::FindMissing(grpc::CallbackServerContext* ctx,
                                                  const v1::FindMissingRequest* request,
                                                  v1::FindMissingResponse* response) {
  if (auto who = auth_->Check(*ctx, Action::kUpload); !who.ok()) return Done(ctx, who.status());
  if (request->digests_size() > 10000) {
    return Done(ctx, InvalidArgumentError("FindMissing takes at most 10000 digests"));
  }
  std::set<std::string> seen;
  for (const v1::Digest& d : request->digests()) {
    const Status st = digest::Validate(d, options_.max_blob_bytes);
    if (!st.ok()) return Done(ctx, st);
    if (seen.insert(digest::ToString(d)).second && !blobs_->Contains(d)) {
      *response->add_missing() = d;
    }
  }
  return Done(ctx, OkStatus());
}

std::shared_ptr<void> UploadSlots::Acquire(const std::string& client, std::string* why) {
  std::lock_guard<std::mutex> lock(mu_);
  if (open_ >= total_) {
    *why = "the server has " + std::to_string(open_) +
           " uploads open, its limit (--max-uploads); retry later";
    return nullptr;
  }
  int& mine = by_client_[client];
  if (mine >= per_client_) {
    *why = "this client has " + std::to_string(mine) +
           " uploads open, the limit per client (--max-uploads-per-client); retry when one ends";
    return nullptr;
  }
  ++mine, ++open_;
  // Holds this object (not the service), so a stream that outlives the service gives back safely.
  auto self = shared_from_this();
  return std::shared_ptr<void>(this, [self, client](void*) { self->Release(client); });
}

void UploadSlots::Release(const std::string& client) {
  std::lock_guard<std::mutex> lock(mu_);
  --open_;
  if (--by_client_[client] == 0) by_client_.erase(client);
}

int UploadSlots::open() const {
  std::lock_guard<std::mutex> lock(mu_);
  return open_;
}

grpc::ServerReadReactor<v1::WriteRequest>* CasService::Write(grpc::CallbackServerContext* ctx,
                                                             v1::WriteResponse* response) {
  class Refused : public grpc::ServerReadReactor<v1::WriteRequest> {
   public:
    explicit Refused(const grpc::Status& s) { Finish(s); }
    void OnDone() override { delete this; }
  };
  auto who = auth_->Check(*ctx, Action::kUpload);
  if (!who.ok()) return new Refused(ToGrpc(who.status()));
  std::string why;
  std::shared_ptr<void> slot =
      slots_->Acquire(auth_->enabled() ? "token:" + who->name : ClientOf(ctx->peer()), &why);
  if (!slot) {
    const LogScope scope(FieldsOf(TraceOf(*ctx, false)));
    Logger("cas")->warn("upload from {} refused: {}", ctx->peer(), why);
    return new Refused(RetryLater(why, options_.retry_after_s));
  }
  return new WriteReactor(blobs_, options_.max_blob_bytes, response, std::move(slot),
                          FieldsOf(TraceOf(*ctx, false)));
}

grpc::ServerUnaryReactor* CasService::QueryWriteStatus(grpc::CallbackServerContext* ctx,
                                                       const v1::QueryWriteStatusRequest* request,
                                                       v1::QueryWriteStatusResponse* response) {
  if (auto who = auth_->Check(*ctx, Action::kUpload); !who.ok()) return Done(ctx, who.status());
  if (!request->upload_id().empty()) {
    Status st = ValidateUploadId(request->upload_id());
    if (st.ok()) st = ValidateSize(request->digest(), options_.max_blob_bytes);
    if (!st.ok()) return Done(ctx, st);
    const WriteStatus ws =
        blobs_->QueryDeferredWriteStatus(request->upload_id(), request->digest().size_bytes());
    response->set_committed_size(ws.committed_size);
    response->set_complete(false);
    return Done(ctx, OkStatus());
  }
  const Status st = digest::Validate(request->digest(), options_.max_blob_bytes);
  if (!st.ok()) return Done(ctx, st);
  const WriteStatus ws = blobs_->QueryWriteStatus(request->digest());
  response->set_committed_size(ws.committed_size);
  response->set_complete(ws.complete);
  return Done(ctx, OkStatus());
}

grpc::ServerWriteReactor<v1::ReadResponse>* CasService::Read(grpc::CallbackServerContext* ctx,
                                                             const v1::ReadRequest* request) {
  Status st = auth_->Check(*ctx, Action::kReadBlob).status();
  if (st.ok()) st = digest::Validate(request->digest(), options_.max_blob_bytes);
  std::unique_ptr<BlobReader> reader;
  int64_t end = 0;
  if (st.ok()) {
    auto opened = blobs_->OpenRead(request->digest());
    if (!opened.ok()) {
      st = opened.status();
    } else {
      reader = std::move(*opened);
      const int64_t size = reader->size();
      if (request->read_offset() < 0 || request->read_offset() > size) {
        st = OutOfRangeError("read_offset " + std::to_string(request->read_offset()) +
                             " outside blob of " + std::to_string(size) + " bytes");
      } else if (request->read_limit() < 0) {
        st = InvalidArgumentError("read_limit must be >= 0");
      } else {
        // (offset <= size here: size - offset cannot overflow, offset + limit could.)
        const int64_t rest = size - request->read_offset();
        end = request->read_limit() > 0 && request->read_limit() < rest
                  ? request->read_offset() + request->read_limit()
                  : size;
      }
    }
  }
  if (!st.ok()) {
    // A reactor that only finishes.
    class Failed : public grpc::ServerWriteReactor<v1::ReadResponse> {
     public:
      explicit Failed(const grpc::Status& s) { Finish(s); }
      void OnDone() override { delete this; }
    };
    return new Failed(ToGrpc(st));
  }
  return new ReadReactor(std::move(reader), request->read_offset(), end, options_.chunk_bytes);
}

}  // namespace deltavol::server
