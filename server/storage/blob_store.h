// Content-addressed blob storage (the daemon's CAS): inputs uploaded by clients, outputs of jobs.
// An interface, so that a shared backend can sit beside the embedded on-disk one.
// Blobs are immutable and become visible only once complete and verified against their digest.
#pragma once

#include <memory>
#include <string>
#include <string_view>

#include "common/status.h"
#include "deltavol/v1/cas.pb.h"

namespace deltavol::server {

// An upload in progress. Append in order; Finish verifies and publishes. Destroying it without
// Finish keeps what was written, so the upload can resume (QueryWriteStatus).
class BlobUpload {
 public:
  virtual ~BlobUpload() = default;
  virtual int64_t committed_size() const = 0;
  // INVALID_ARGUMENT if `offset` is not committed_size() or the data would pass the digest size.
  virtual Status Append(int64_t offset, std::string_view data) = 0;
  // Verifies and publishes the blob: `hash` is its SHA-256 (hex), the digest's for an upload
  // begun with one (INVALID_ARGUMENT if it differs), the client's claim for a digest-last one.
  // INVALID_ARGUMENT (and the partial upload is discarded) if size or SHA-256 do not match.
  virtual Status Finish(std::string_view hash) = 0;
  // Drops the partial upload (a digest-last upload of a blob the store turned out to hold).
  virtual void Discard() = 0;
};

class BlobReader {
 public:
  virtual ~BlobReader() = default;
  virtual int64_t size() const = 0;
  // Up to `max_bytes` from `offset` into *out (replacing its content).
  virtual Status ReadAt(int64_t offset, int64_t max_bytes, std::string* out) = 0;
};

struct WriteStatus {
  int64_t committed_size = 0;
  bool complete = false;
};

class BlobStore {
 public:
  virtual ~BlobStore() = default;
  virtual bool Contains(const v1::Digest& digest) = 0;
  virtual WriteStatus QueryWriteStatus(const v1::Digest& digest) = 0;
  // ABORTED while another upload of the same blob is open; the caller retries later.
  virtual StatusOr<std::unique_ptr<BlobUpload>> BeginUpload(const v1::Digest& digest) = 0;
  // A digest-last upload of `size` bytes, named by the client's `upload_id` (already validated:
  // [A-Za-z0-9_-]{1,64}) until Finish gives the hash. ABORTED while the same id is open.
  virtual StatusOr<std::unique_ptr<BlobUpload>> BeginDeferredUpload(const std::string& upload_id,
                                                                    int64_t size) = 0;
  // Bytes held for a digest-last upload (complete is always false).
  virtual WriteStatus QueryDeferredWriteStatus(const std::string& upload_id, int64_t size) = 0;
  // NOT_FOUND if the blob is not stored.
  virtual StatusOr<std::unique_ptr<BlobReader>> OpenRead(const v1::Digest& digest) = 0;
  // Whole blob into memory (for jobs' inputs). NOT_FOUND if the blob is not stored.
  virtual StatusOr<std::string> ReadAll(const v1::Digest& digest) = 0;
  // Stores `data` (idempotent) and returns its digest.
  virtual StatusOr<v1::Digest> Put(std::string_view data) = 0;
};

}  // namespace deltavol::server
