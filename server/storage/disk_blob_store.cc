#include "storage/disk_blob_store.h"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cerrno>
#include <condition_variable>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <filesystem>
#include <memory>
#include <mutex>
#include <set>
#include <thread>
#include <tuple>
#include <vector>

#include "common/log.h"
#include "digest/digest.h"

namespace deltavol::server {
namespace {

namespace fs = std::filesystem;

// INTERNAL, or RESOURCE_EXHAUSTED when the disk is full: the caller may retry once room is made.
Status Errno(const std::string& what) {
  const int err = errno;
  if (err == ENOSPC || err == EDQUOT) {
    return ResourceExhaustedError(what + ": " + std::strerror(err) +
                                  " (the data dir's disk is full; nothing stored was changed)");
  }
  return InternalError(what + ": " + std::strerror(err));
}

Status FsyncDir(const std::string& dir) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY);
  if (fd < 0) return Errno("open " + dir);
  const int rc = ::fsync(fd);
  ::close(fd);
  return rc == 0 ? OkStatus() : Errno("fsync " + dir);
}

// Writes all of `data` at `offset`; 0 or the errno of the failed write (EIO for a write of 0).
int PwriteAll(int fd, std::string_view data, int64_t offset) {
  while (!data.empty()) {
    const ssize_t n = ::pwrite(fd, data.data(), data.size(), offset);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return n < 0 ? errno : EIO;
    data.remove_prefix(static_cast<size_t>(n));
    offset += n;
  }
  return 0;
}

Status WriteError(int err, const std::string& path) {
  errno = err;
  return Errno("write " + path);
}

// Hashes [0, size) of an open file (to resume an upload after a restart).
Status HashPrefix(int fd, int64_t size, digest::Sha256* h, const std::string& path) {
  std::string buf(1 << 20, '\0');
  int64_t off = 0;
  while (off < size) {
    const ssize_t n = ::pread(fd, buf.data(), std::min<int64_t>(buf.size(), size - off), off);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return Errno("read " + path);
    h->Update(std::string_view(buf.data(), static_cast<size_t>(n)));
    off += n;
  }
  return OkStatus();
}

// Bytes of an upload are staged in aligned buffers and written with O_DIRECT in whole stages:
// on these VMs buffered writes run at the page cache's first-touch speed (~0.4 GB/s), direct
// ones at the disk's (docs/benchmarks.md). Each full stage goes to two threads at once, one
// hashing (in byte order) and one writing, while the stream delivers the next (Append only
// copies), so hashing, disk and network overlap; Append blocks when every spare stage is in
// flight. A third thread flushes what was written every kFlushBytes (FlushLoop), so Finish's
// fsync has little left. The last partial stage goes through the
// page cache when the stream ends (Finish, or a broken stream: what was accepted is kept for a
// resume). Without O_DIRECT (e.g. tmpfs) whole stages go through the page cache instead.
class DiskUpload : public BlobUpload {
 public:
  // `digest`: the blob's, or only its size for a digest-last upload; `key`: the store's name of
  // the open upload ("<hash>/<size>", or "id-<upload_id>-<size>"), released on destruction.
  DiskUpload(DiskBlobStore* store, v1::Digest digest, std::string key, std::string path, int fd,
             int64_t size)
      : store_(store),
        digest_(std::move(digest)),
        key_(std::move(key)),
        name_(digest_.hash().empty() ? "upload " + key_ : "blob " + key_),
        path_(std::move(path)),
        fd_(fd),
        fill_begin_(size / kAlign * kAlign) {}
  ~DiskUpload() override {
    Status st = Drain();  // what was accepted stays in the file, for a resume
    if (fd_ >= 0 && st.ok()) (void)WriteTail();
    {
      std::lock_guard<std::mutex> lock(mu_);
      stop_ = stop_flusher_ = true;
    }
    cv_.notify_all();
    if (hasher_.joinable()) hasher_.join();
    if (writer_.joinable()) writer_.join();
    if (flusher_.joinable()) flusher_.join();
    if (direct_fd_ >= 0) ::close(direct_fd_);
    if (fd_ >= 0) ::close(fd_);
    store_->Release(key_);
  }

  // Hashes what an earlier, interrupted upload left and stages its last partial block, so that
  // direct writes stay aligned.
  Status Init(int64_t size) {
    for (auto& b : buffers_) {
      void* p = nullptr;
      if (::posix_memalign(&p, kAlign, kStageBytes) != 0) {
        return ResourceExhaustedError("no memory for an upload buffer");
      }
      b.reset(static_cast<char*>(p));
    }
    for (size_t i = 1; i < buffers_.size(); ++i) free_.push_back(i);
    DELTAVOL_RETURN_IF_ERROR(HashPrefix(fd_, size, &hash_, path_));
    const size_t partial = static_cast<size_t>(size - fill_begin_);
    if (partial > 0 && ::pread(fd_, buffers_[fill_].get(), partial, fill_begin_) !=
                           static_cast<ssize_t>(partial)) {
      return Errno("read " + path_);
    }
    fill_len_ = fill_hashed_ = partial;
    direct_fd_ = ::open(path_.c_str(), O_WRONLY | O_DIRECT | O_CLOEXEC);  // -1: unsupported
    hasher_ = std::thread([this] {
      WorkerLoop(&hash_jobs_, [this](const Job& job) {
        hash_.Update(std::string_view(buffers_[job.buffer].get() + job.hash_from,
                                      kStageBytes - job.hash_from));
        return OkStatus();
      });
    });
    writer_ = std::thread([this] {
      WorkerLoop(&write_jobs_, [this](const Job& job) {
        Status st = WriteStage(buffers_[job.buffer].get(), job.offset);
        if (st.ok()) written_ += static_cast<int64_t>(kStageBytes);
        return st;
      });
    });
    flusher_ = std::thread([this] { FlushLoop(); });
    return OkStatus();
  }

  int64_t committed_size() const override { return fill_begin_ + static_cast<int64_t>(fill_len_); }

  Status Append(int64_t offset, std::string_view data) override {
    const int64_t committed = committed_size();
    if (offset != committed) {
      return InvalidArgumentError("write_offset " + std::to_string(offset) + " for " + name_ +
                                  ": the server holds " + std::to_string(committed) +
                                  " bytes; resume from there");
    }
    if (static_cast<int64_t>(data.size()) > digest_.size_bytes() - committed) {
      return InvalidArgumentError("the data of " + name_ + " is longer than its size_bytes");
    }
    while (!data.empty()) {
      const size_t n = std::min(data.size(), kStageBytes - fill_len_);
      std::memcpy(buffers_[fill_].get() + fill_len_, data.data(), n);
      fill_len_ += n;
      data.remove_prefix(n);
      if (fill_len_ == kStageBytes) DELTAVOL_RETURN_IF_ERROR(HandOver());
    }
    return OkStatus();
  }

  Status Finish(std::string_view hash) override {
    if (!digest_.hash().empty() && hash != digest_.hash()) {
      return InvalidArgumentError("finish of " + name_ +
                                  " with another hash: " + std::string(hash));
    }
    const int64_t committed = committed_size();
    if (committed != digest_.size_bytes()) {
      return InvalidArgumentError("finish_write for " + name_ + " after " +
                                  std::to_string(committed) + " bytes");
    }
    DELTAVOL_RETURN_IF_ERROR(Drain());
    DELTAVOL_RETURN_IF_ERROR(StopFlusher());
    hash_.Update(std::string_view(buffers_[fill_].get() + fill_hashed_, fill_len_ - fill_hashed_));
    fill_hashed_ = fill_len_;
    const std::string got = hash_.FinalHex();
    if (got != hash) {
      Unlink();
      return InvalidArgumentError("digest mismatch: the uploaded bytes hash to " + got + ", not " +
                                  std::string(hash) + "; upload discarded");
    }
    DELTAVOL_RETURN_IF_ERROR(WriteTail());
    if (::fsync(fd_) != 0) return Errno("fsync " + path_);
    ::close(fd_);
    fd_ = -1;
    digest_.set_hash(got);
    return store_->Publish(path_, digest_);
  }

  void Discard() override {
    (void)Drain();
    (void)StopFlusher();
    Unlink();
  }

 private:
  static constexpr size_t kAlign = 4096;
  static constexpr size_t kStageBytes = 4 << 20;
  static constexpr int64_t kFlushBytes = 32 << 20;

  struct FreeDeleter {
    void operator()(char* p) const { std::free(p); }
  };
  struct Job {
    size_t buffer;
    int64_t offset;    // file offset, a multiple of kAlign
    size_t hash_from;  // bytes at the start already hashed (a resumed upload's last block)
  };

  // The full fill stage to the hasher and the writer; the next free buffer becomes the fill stage.
  Status HandOver() {
    std::unique_lock<std::mutex> lock(mu_);
    if (!error_.ok()) return error_;
    hash_jobs_.push_back({fill_, fill_begin_, fill_hashed_});
    write_jobs_.push_back({fill_, fill_begin_, fill_hashed_});
    users_[fill_] = 2;
    cv_.notify_all();
    cv_.wait(lock, [&] { return !free_.empty() || !error_.ok(); });
    if (!error_.ok()) return error_;
    fill_ = free_.front();
    free_.pop_front();
    fill_begin_ += static_cast<int64_t>(kStageBytes);
    fill_len_ = 0;
    fill_hashed_ = 0;
    return OkStatus();
  }

  // Waits until every handed-over stage is hashed and written.
  Status Drain() {
    std::unique_lock<std::mutex> lock(mu_);
    cv_.wait(lock, [&] {
      return (hash_jobs_.empty() && write_jobs_.empty() && busy_ == 0) || !error_.ok();
    });
    return error_;
  }

  // The hasher's and the writer's loop: jobs from `queue` in order; a stage's buffer is free
  // again when both are done with it.
  template <typename Fn>
  void WorkerLoop(std::deque<Job>* queue, Fn&& work) {
    std::unique_lock<std::mutex> lock(mu_);
    while (true) {
      cv_.wait(lock, [&] { return stop_ || !queue->empty(); });
      if (queue->empty()) return;  // stop_
      const Job job = queue->front();
      queue->pop_front();
      ++busy_;
      lock.unlock();
      Status st = work(job);
      lock.lock();
      --busy_;
      if (!st.ok() && error_.ok()) error_ = st;
      if (--users_[job.buffer] == 0) free_.push_back(job.buffer);
      cv_.notify_all();
    }
  }

  // The flusher's loop: an fdatasync whenever kFlushBytes more have been written, while the
  // stream goes on. Direct writes leave the data in the disk's volatile cache (on these VMs the
  // host's page cache), and the flush that makes them durable costs about as much as the writes
  // (~150 ms for 256 MiB, docs/benchmarks.md): flushed during the stream, it overlaps the
  // network instead of following it, and Finish's fsync has at most kFlushBytes left. An error
  // is kept for Finish (Linux reports a writeback error to one fsync only).
  void FlushLoop() {
    std::unique_lock<std::mutex> lock(mu_);
    int64_t flushed = 0;
    while (true) {
      cv_.wait(lock, [&] { return stop_flusher_ || written_ - flushed >= kFlushBytes; });
      if (stop_flusher_) return;
      const int64_t upto = written_;
      lock.unlock();
      const int rc = ::fdatasync(fd_);
      const int err = errno;
      lock.lock();
      if (rc != 0 && error_.ok()) error_ = WriteError(err, path_);
      flushed = upto;
    }
  }

  // Closes and deletes the partial file; nothing is left to resume.
  void Unlink() {
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
    ::unlink(path_.c_str());
    fill_begin_ = 0;
    fill_len_ = 0;
  }

  // Ends the flusher (waiting for a flush in progress) before fd_ is synced or closed.
  Status StopFlusher() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      stop_flusher_ = true;
    }
    cv_.notify_all();
    if (flusher_.joinable()) flusher_.join();
    std::lock_guard<std::mutex> lock(mu_);
    return error_;
  }

  // One full stage at `offset` (aligned), direct when possible.
  Status WriteStage(const char* b, int64_t offset) {
    const int err = PwriteAll(direct_fd_ >= 0 ? direct_fd_ : fd_, {b, kStageBytes}, offset);
    if (err == EINVAL && direct_fd_ >= 0) {
      // Opened, but the file system refuses this direct write (e.g. a larger block size): from
      // here on through the page cache. Only the writer thread uses direct_fd_.
      ::close(direct_fd_);
      direct_fd_ = -1;
      return WriteStage(b, offset);
    }
    if (err != 0) return WriteError(err, path_);
    if (direct_fd_ < 0) {  // start writeback now, so the fsync of Finish has little left to do
      ::sync_file_range(fd_, offset, kStageBytes, SYNC_FILE_RANGE_WRITE);
    }
    return OkStatus();
  }

  // The fill stage (< one stage) through the page cache, at its place in the file.
  Status WriteTail() {
    const int err = PwriteAll(fd_, {buffers_[fill_].get(), fill_len_}, fill_begin_);
    return err == 0 ? OkStatus() : WriteError(err, path_);
  }

  DiskBlobStore* store_;
  v1::Digest digest_;
  std::string key_, name_;
  std::string path_;
  int fd_;
  int direct_fd_ = -1;
  // Stage buffers: one filling (owned by the stream), the others with the hasher and the writer.
  std::array<std::unique_ptr<char, FreeDeleter>, 5> buffers_;
  std::array<int, 5> users_{};  // threads still to finish with each handed-over buffer
  size_t fill_ = 0;
  int64_t fill_begin_;  // file offset of the fill stage, a multiple of kAlign
  size_t fill_len_ = 0;
  size_t fill_hashed_ = 0;  // of the fill stage, bytes already hashed (resume)
  digest::Sha256 hash_;     // in byte order: the hasher's stages, then the fill stage at Finish
  std::mutex mu_;           // guards the fields below
  std::condition_variable cv_;
  std::deque<Job> hash_jobs_, write_jobs_;
  std::deque<size_t> free_;
  int busy_ = 0;  // jobs being worked on
  bool stop_ = false;
  bool stop_flusher_ = false;
  Status error_;
  std::atomic<int64_t> written_{0};  // bytes of full stages written by this upload
  std::thread hasher_, writer_, flusher_;
};

class DiskReader : public BlobReader {
 public:
  DiskReader(int fd, int64_t size, std::string path)
      : fd_(fd), size_(size), path_(std::move(path)) {}
  ~DiskReader() override { ::close(fd_); }
  int64_t size() const override { return size_; }
  Status ReadAt(int64_t offset, int64_t max_bytes, std::string* out) override {
    const int64_t n = std::max<int64_t>(0, std::min(max_bytes, size_ - offset));
    out->resize(static_cast<size_t>(n));
    int64_t got = 0;
    while (got < n) {
      const ssize_t r = ::pread(fd_, out->data() + got, n - got, offset + got);
      if (r < 0 && errno == EINTR) continue;
      if (r <= 0) return Errno("read " + path_);
      got += r;
    }
    return OkStatus();
  }

 private:
  int fd_;
  int64_t size_;
  std::string path_;
};

}  // namespace

StatusOr<std::unique_ptr<DiskBlobStore>> DiskBlobStore::Open(const std::string& dir) {
  std::error_code ec;
  fs::create_directories(fs::path(dir) / "blobs", ec);
  if (!ec) fs::create_directories(fs::path(dir) / "uploads", ec);
  if (!ec) fs::create_directories(fs::path(dir) / "tmp", ec);
  if (ec) return InvalidArgumentError(dir + ": cannot create the blob store: " + ec.message());
  // Outputs half-written by a process that died (uploads are kept: they resume).
  for (const auto& entry : fs::directory_iterator(fs::path(dir) / "tmp", ec)) {
    fs::remove(entry.path(), ec);
  }
  if (::access(dir.c_str(), W_OK) != 0) return InvalidArgumentError(dir + ": not writable");
  return std::unique_ptr<DiskBlobStore>(new DiskBlobStore(dir));
}

std::string DiskBlobStore::BlobPath(const v1::Digest& d) const {
  return dir_ + "/blobs/" + d.hash().substr(0, 2) + "/" + d.hash() + "-" +
         std::to_string(d.size_bytes());
}

std::string DiskBlobStore::UploadPath(const v1::Digest& d) const {
  return dir_ + "/uploads/" + d.hash() + "-" + std::to_string(d.size_bytes()) + ".part";
}

bool DiskBlobStore::Contains(const v1::Digest& d) {
  struct stat st;
  const std::string path = BlobPath(d);
  if (::stat(path.c_str(), &st) != 0 || st.st_size != d.size_bytes()) return false;
  Touch(path);  // a Submit or FindMissing about to use it
  return true;
}

void DiskBlobStore::Touch(const std::string& path) const {
  if (budget_bytes_.load(std::memory_order_relaxed) > 0) {
    ::utimensat(AT_FDCWD, path.c_str(), nullptr, 0);
  }
}

WriteStatus DiskBlobStore::QueryWriteStatus(const v1::Digest& d) {
  if (Contains(d)) return {d.size_bytes(), true};
  struct stat st;
  if (::stat(UploadPath(d).c_str(), &st) == 0) return {static_cast<int64_t>(st.st_size), false};
  return {0, false};
}

std::string DiskBlobStore::DeferredUploadPath(const std::string& upload_id, int64_t size) const {
  return dir_ + "/uploads/id-" + upload_id + "-" + std::to_string(size) + ".part";
}

WriteStatus DiskBlobStore::QueryDeferredWriteStatus(const std::string& upload_id, int64_t size) {
  struct stat st;
  if (::stat(DeferredUploadPath(upload_id, size).c_str(), &st) == 0) {
    return {static_cast<int64_t>(st.st_size), false};
  }
  return {0, false};
}

StatusOr<std::unique_ptr<BlobUpload>> DiskBlobStore::BeginUpload(const v1::Digest& d) {
  return Begin(d, digest::ToString(d), UploadPath(d));
}

StatusOr<std::unique_ptr<BlobUpload>> DiskBlobStore::BeginDeferredUpload(
    const std::string& upload_id, int64_t size) {
  v1::Digest d;
  d.set_size_bytes(size);
  return Begin(d, "id-" + upload_id + "-" + std::to_string(size),
               DeferredUploadPath(upload_id, size));
}

StatusOr<std::unique_ptr<BlobUpload>> DiskBlobStore::Begin(const v1::Digest& d,
                                                           const std::string& key,
                                                           const std::string& path) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (!open_uploads_.emplace(key, path).second) {
      return Status(StatusCode::kAborted,
                    "another upload of " + key + " is in progress; retry later");
    }
  }
  {
    struct stat part;
    const int64_t have = ::stat(path.c_str(), &part) == 0 ? part.st_size : 0;
    if (Status st = MakeRoom(std::max<int64_t>(0, d.size_bytes() - have)); !st.ok()) {
      Release(key);
      return st;
    }
    std::lock_guard<std::mutex> lock(budget_mu_);
    room_[key] = std::max<int64_t>(0, d.size_bytes() - have);
  }
  const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd < 0) {
    Release(key);
    return Errno("open " + path);
  }
  // Replicas sharing the directory: the writer holds the partial file's lock until it closes it,
  // so two processes never append to one .part (the second retries, then finds the blob).
  if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
    ::close(fd);
    Release(key);
    return Status(StatusCode::kAborted, "another process is uploading " + key + "; retry later");
  }
  struct stat st;
  ::fstat(fd, &st);
  int64_t size = st.st_size;
  if (size > d.size_bytes()) {  // a stale partial longer than the blob: start over
    if (::ftruncate(fd, 0) != 0) {
      ::close(fd);
      Release(key);
      return Errno("truncate " + path);
    }
    size = 0;
  }
  auto up = std::make_unique<DiskUpload>(this, d, key, path, fd, size);
  DELTAVOL_RETURN_IF_ERROR(up->Init(size));
  return std::unique_ptr<BlobUpload>(std::move(up));
}

std::pair<uint64_t, uint64_t> DiskBlobStore::ExpireUploads(std::chrono::seconds max_age) {
  std::lock_guard<std::mutex> lock(mu_);  // no upload begins or ends meanwhile
  std::set<std::string> open;
  for (const auto& [key, path] : open_uploads_) open.insert(fs::path(path).filename().string());
  const auto cutoff = fs::file_time_type::clock::now() - max_age;
  uint64_t count = 0, bytes = 0;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(fs::path(dir_) / "uploads", ec)) {
    const fs::path& p = entry.path();
    if (p.extension() != ".part" || !entry.is_regular_file(ec) ||
        open.count(p.filename().string())) {
      continue;
    }
    const auto written = fs::last_write_time(p, ec);
    if (ec || written >= cutoff) continue;
    // Open in another process sharing the directory (it holds the lock): not abandoned.
    const int fd = ::open(p.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) continue;
    const bool idle = ::flock(fd, LOCK_EX | LOCK_NB) == 0;
    const uint64_t size = entry.file_size(ec);
    if (idle && fs::remove(p, ec)) ++count, bytes += ec ? 0 : size;
    ::close(fd);
  }
  return {count, bytes};
}

void DiskBlobStore::Release(const std::string& key) {
  {
    std::lock_guard<std::mutex> lock(budget_mu_);
    room_.erase(key);
  }
  std::lock_guard<std::mutex> lock(mu_);
  open_uploads_.erase(key);
}

void DiskBlobStore::SetBudget(Budget budget) {
  std::lock_guard<std::mutex> lock(budget_mu_);
  budget_bytes_ = budget.max_bytes;
  budget_ = std::move(budget);
}

DiskBlobStore::Usage DiskBlobStore::Measure() const {
  Usage u;
  std::error_code ec;
  for (const auto& e : fs::recursive_directory_iterator(fs::path(dir_) / "blobs", ec)) {
    if (!e.is_regular_file(ec)) continue;
    ++u.blobs;
    u.blob_bytes += static_cast<int64_t>(e.file_size(ec));
  }
  for (const auto& e : fs::directory_iterator(fs::path(dir_) / "uploads", ec)) {
    if (e.is_regular_file(ec)) u.upload_bytes += static_cast<int64_t>(e.file_size(ec));
  }
  return u;
}

Status DiskBlobStore::MakeRoom(int64_t bytes) {
  std::lock_guard<std::mutex> lock(budget_mu_);
  if (budget_.max_bytes <= 0) return OkStatus();
  const Usage u = Measure();
  int64_t promised = 0;  // what open uploads may still write
  for (const auto& [key, room] : room_) promised += room;
  int64_t used = u.blob_bytes + u.upload_bytes + promised;
  if (used + bytes <= budget_.max_bytes) return OkStatus();
  // The least recently used first, outside the pinned and the recently used.
  std::set<std::string> pinned;
  if (budget_.pinned) {
    auto p = budget_.pinned();
    if (!p.ok()) return p.status();  // not knowing what jobs need, remove nothing
    pinned = std::move(*p);
  }
  const auto recent = fs::file_time_type::clock::now() - budget_.keep_recent;
  std::vector<std::tuple<fs::file_time_type, fs::path, int64_t>> candidates;
  std::error_code ec;
  for (const auto& e : fs::recursive_directory_iterator(fs::path(dir_) / "blobs", ec)) {
    if (!e.is_regular_file(ec)) continue;
    const std::string name = e.path().filename().string();  // <hash>-<size>
    const size_t dash = name.rfind('-');
    if (dash == std::string::npos) continue;
    if (pinned.count(name.substr(0, dash) + "/" + name.substr(dash + 1))) continue;
    const auto used_at = e.last_write_time(ec);
    if (ec || used_at >= recent) continue;
    candidates.emplace_back(used_at, e.path(), static_cast<int64_t>(e.file_size(ec)));
  }
  std::sort(candidates.begin(), candidates.end());
  int64_t removed = 0, count = 0;
  for (const auto& [when, path, size] : candidates) {
    if (used + bytes <= budget_.max_bytes) break;
    if (fs::remove(path, ec)) used -= size, removed += size, ++count;
  }
  if (count > 0) {
    Logger("cas")->info(
        "removed {} least recently used blob(s) of {} bytes for the budget of {} "
        "bytes (--max-store-bytes)",
        count, removed, budget_.max_bytes);
  }
  if (used + bytes <= budget_.max_bytes) return OkStatus();
  return ResourceExhaustedError("the blob store is full: " + std::to_string(used) + " of its " +
                                std::to_string(budget_.max_bytes) +
                                " bytes (--max-store-bytes) are blobs that queued or "
                                "running jobs need, or were used in the last " +
                                std::to_string(budget_.keep_recent.count()) +
                                " s, and uploads in progress; " + std::to_string(bytes) +
                                " more do not fit");
}

Status DiskBlobStore::Publish(const std::string& tmp_path, const v1::Digest& d) {
  const fs::path dest(BlobPath(d));
  std::error_code ec;
  fs::create_directories(dest.parent_path(), ec);
  if (ec) return InternalError(dest.parent_path().string() + ": " + ec.message());
  if (::rename(tmp_path.c_str(), dest.c_str()) != 0) return Errno("rename to " + dest.string());
  return FsyncDir(dest.parent_path().string());
}

StatusOr<std::unique_ptr<BlobReader>> DiskBlobStore::OpenRead(const v1::Digest& d) {
  const std::string path = BlobPath(d);
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return NotFoundError("blob " + digest::ToString(d) + " not found");
  struct stat st;
  if (::fstat(fd, &st) != 0 || st.st_size != d.size_bytes()) {
    ::close(fd);
    return NotFoundError("blob " + digest::ToString(d) + " not found");
  }
  Touch(path);
  return std::unique_ptr<BlobReader>(std::make_unique<DiskReader>(fd, st.st_size, path));
}

StatusOr<std::string> DiskBlobStore::ReadAll(const v1::Digest& d) {
  DELTAVOL_ASSIGN_OR_RETURN(auto reader, OpenRead(d));
  std::string out;
  DELTAVOL_RETURN_IF_ERROR(reader->ReadAt(0, reader->size(), &out));
  return out;
}

StatusOr<v1::Digest> DiskBlobStore::Put(std::string_view data) {
  const v1::Digest d = digest::DigestOf(data);
  if (Contains(d)) return d;
  DELTAVOL_RETURN_IF_ERROR(MakeRoom(static_cast<int64_t>(data.size())));
  char name[] = "put-XXXXXX";
  const std::string tmpl = dir_ + "/tmp/" + name;
  std::string path = tmpl;
  const int fd = ::mkstemp(path.data());
  if (fd < 0) return Errno("create " + tmpl);
  const int err = PwriteAll(fd, data, 0);
  Status st = err == 0 ? OkStatus() : WriteError(err, path);
  if (st.ok() && ::fsync(fd) != 0) st = Errno("fsync " + path);
  ::close(fd);
  if (st.ok()) st = Publish(path, d);
  if (!st.ok()) {
    ::unlink(path.c_str());
    return st;
  }
  return d;
}

}  // namespace deltavol::server
