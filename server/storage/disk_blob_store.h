// The embedded CAS: one file per blob under <dir>/blobs/<hash[0:2]>/<hash>-<size>, uploads under
// <dir>/uploads/<hash>-<size>.part (digest-last ones: <dir>/uploads/id-<upload_id>-<size>.part).
// Publishing is fsync + atomic rename + directory fsync, so a crash never leaves a visible partial
// blob. Thread-safe, and safe for several processes sharing the directory (replicas on one
// ReadWriteMany volume, docs/scale-out.md): a partial upload is flock()ed by its writer, so a
// second writer of the same digest gets ABORTED (retry) instead of interleaving its bytes, and
// expiry skips files another process holds; two publishers of one digest rename identical,
// verified bytes onto the same name, which is atomic either way.
#pragma once

#include <chrono>
#include <map>
#include <mutex>
#include <string>
#include <utility>

#include "storage/blob_store.h"

namespace deltavol::server {

class DiskBlobStore : public BlobStore {
 public:
  // Creates the directories. INVALID_ARGUMENT if `dir` cannot be created or written.
  static StatusOr<std::unique_ptr<DiskBlobStore>> Open(const std::string& dir);

  bool Contains(const v1::Digest& digest) override;
  WriteStatus QueryWriteStatus(const v1::Digest& digest) override;
  StatusOr<std::unique_ptr<BlobUpload>> BeginUpload(const v1::Digest& digest) override;
  StatusOr<std::unique_ptr<BlobUpload>> BeginDeferredUpload(const std::string& upload_id,
                                                            int64_t size) override;
  WriteStatus QueryDeferredWriteStatus(const std::string& upload_id, int64_t size) override;
  StatusOr<std::unique_ptr<BlobReader>> OpenRead(const v1::Digest& digest) override;
  StatusOr<std::string> ReadAll(const v1::Digest& digest) override;
  StatusOr<v1::Digest> Put(std::string_view data) override;

  std::string BlobPath(const v1::Digest& digest) const;
  std::string UploadPath(const v1::Digest& digest) const;
  std::string DeferredUploadPath(const std::string& upload_id, int64_t size) const;
  // Removes the partial uploads (uploads/*.part) not written for `max_age` and not open now:
  // abandoned ones would otherwise stay forever, across restarts. Returns how many and their
  // bytes.
  std::pair<uint64_t, uint64_t> ExpireUploads(std::chrono::seconds max_age);
  // Called by an upload when it closes.
  void Release(const std::string& key);
  // Publishes a verified file (fsync'ed) at `tmp_path` as the blob.
  Status Publish(const std::string& tmp_path, const v1::Digest& digest);

 private:
  explicit DiskBlobStore(std::string dir) : dir_(std::move(dir)) {}
  StatusOr<std::unique_ptr<BlobUpload>> Begin(const v1::Digest& digest, const std::string& key,
                                              const std::string& path);
  std::string dir_;
  std::mutex mu_;
  std::map<std::string, std::string> open_uploads_;  // key -> its .part path
};

}  // namespace deltavol::server
