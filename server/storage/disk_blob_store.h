// The embedded CAS: one file per blob under <dir>/blobs/<hash[0:2]>/<hash>-<size>, uploads under
// <dir>/uploads/<hash>-<size>.part (digest-last ones: <dir>/uploads/id-<upload_id>-<size>.part).
// Publishing is fsync + atomic rename + directory fsync, so a crash never leaves a visible partial
// blob. Thread-safe, and safe for several processes sharing the directory (replicas on one
// ReadWriteMany volume, docs/scale-out.md): a partial upload is flock()ed by its writer, so a
// second writer of the same digest gets ABORTED (retry) instead of interleaving its bytes, and
// expiry skips files another process holds; two publishers of one digest rename identical,
// verified bytes onto the same name, which is atomic either way.
//
// Disk: a full disk (ENOSPC, EDQUOT) fails the write that met it with RESOURCE_EXHAUSTED and
// leaves every stored blob as it was. With a budget (SetBudget), blobs are a cache: before an
// upload or a Put would take the store (blobs and partial uploads) over it, the least recently
// used blobs are removed, except those a queued or running job needs and those used (uploaded,
// looked up or read) within `keep_recent`; if that cannot make room, RESOURCE_EXHAUSTED.
#pragma once

#include <atomic>
#include <chrono>
#include <functional>
#include <map>
#include <mutex>
#include <set>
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

  struct Budget {
    int64_t max_bytes = 0;  // blobs + partial uploads; 0 = no budget
    std::chrono::seconds keep_recent{600};
    // digest::ToString of every blob that queued or running jobs need (read when room is made).
    std::function<StatusOr<std::set<std::string>>()> pinned;
  };
  void SetBudget(Budget budget);
  // Room for `bytes` more under the budget, removing blobs as above. OK without a budget.
  Status MakeRoom(int64_t bytes);
  struct Usage {
    int64_t blobs = 0, blob_bytes = 0, upload_bytes = 0;
  };
  Usage Measure() const;

 private:
  explicit DiskBlobStore(std::string dir) : dir_(std::move(dir)) {}
  StatusOr<std::unique_ptr<BlobUpload>> Begin(const v1::Digest& digest, const std::string& key,
                                              const std::string& path);
  // Marks a blob used now (its file's modification time), for the budget's eviction order.
  void Touch(const std::string& path) const;

  std::string dir_;
  std::mutex mu_;
  std::map<std::string, std::string> open_uploads_;  // key -> its .part path
  std::mutex budget_mu_;  // one eviction at a time; guards budget_ and room_
  Budget budget_;
  std::atomic<int64_t> budget_bytes_{0};  // budget_.max_bytes, for Touch without the lock
  std::map<std::string, int64_t> room_;   // open uploads: key -> bytes made room for
};

}  // namespace deltavol::server
