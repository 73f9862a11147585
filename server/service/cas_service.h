// deltavol.v1.ContentStore on the callback API: uploads, resumable writes and reads of blobs.
// Handlers do only blob I/O (never geometry) and keep one write outstanding per stream.
#pragma once

#include <map>
#include <memory>
#include <mutex>
#include <string>

#include "deltavol/v1/cas.grpc.pb.h"
#include "security/auth.h"
#include "storage/blob_store.h"

namespace deltavol::server {

struct CasOptions {
  int64_t max_blob_bytes = 4LL << 30;  // larger digests are INVALID_ARGUMENT
  int64_t chunk_bytes = 1 << 20;       // Read chunk size
  // Write streams open at once, in all and per client (its identity with tokens on, else its
  // peer address without the port);
  // beyond them Write is RESOURCE_EXHAUSTED with RetryInfo (each holds ~21 MB and 3 threads).
  int max_uploads = 64;
  int max_uploads_per_client = 8;
  int retry_after_s = 1;
};

// Counts the Write streams open, in all and per client. Thread-safe.
class UploadSlots : public std::enable_shared_from_this<UploadSlots> {
 public:
  UploadSlots(int total, int per_client) : total_(total), per_client_(per_client) {}
  // A slot for `client`, or empty with the reason (the limit reached and its flag).
  std::shared_ptr<void> Acquire(const std::string& client, std::string* why);
  int open() const;

 private:
  void Release(const std::string& client);

  const int total_, per_client_;
  mutable std::mutex mu_;
  int open_ = 0;
  std::map<std::string, int> by_client_;
};

class CasService final : public v1::ContentStore::CallbackService {
 public:
  // Every call is checked by `auth` (security/auth.h) before it does anything.
  CasService(BlobStore* blobs, const Authenticator* auth, CasOptions options)
      : blobs_(blobs),
        auth_(auth),
        options_(options),
        slots_(std::make_shared<UploadSlots>(options.max_uploads, options.max_uploads_per_client)) {
  }

  grpc::ServerUnaryReactor* FindMissing(grpc::CallbackServerContext* ctx,
                                        const v1::FindMissingRequest* request,
                                        v1::FindMissingResponse* response) override;
  grpc::ServerReadReactor<v1::WriteRequest>* Write(grpc::CallbackServerContext* ctx,
                                                   v1::WriteResponse* response) override;
  grpc::ServerUnaryReactor* QueryWriteStatus(grpc::CallbackServerContext* ctx,
                                             const v1::QueryWriteStatusRequest* request,
                                             v1::QueryWriteStatusResponse* response) override;
  grpc::ServerWriteReactor<v1::ReadResponse>* Read(grpc::CallbackServerContext* ctx,
                                                   const v1::ReadRequest* request) override;

  int open_uploads() const { return slots_->open(); }

 private:
  BlobStore* blobs_;
  const Authenticator* auth_;
  CasOptions options_;
  std::shared_ptr<UploadSlots> slots_;  // shared with the streams, which may outlive a call
};

}  // namespace deltavol::server
