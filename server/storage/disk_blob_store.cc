#include "storage/disk_blob_store.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>

#include "digest/digest.h"

namespace deltavol::server {
namespace {

namespace fs = std::filesystem;

Status Errno(const std::string& what) {
  return InternalError(what + ": " + std::strerror(errno));
}

Status FsyncDir(const std::string& dir) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY);
  if (fd < 0) return Errno("open " + dir);
  const int rc = ::fsync(fd);
  ::close(fd);
  return rc == 0 ? OkStatus() : Errno("fsync " + dir);
}

Status WriteAll(int fd, std::string_view data, const std::string& path) {
  while (!data.empty()) {
    const ssize_t n = ::write(fd, data.data(), data.size());
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return Errno("write " + path);
    data.remove_prefix(static_cast<size_t>(n));
  }
  return OkStatus();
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

class DiskUpload : public BlobUpload {
 public:
  DiskUpload(DiskBlobStore* store, v1::Digest digest, std::string path, int fd, int64_t size)
      : store_(store), digest_(std::move(digest)), path_(std::move(path)), fd_(fd),
        committed_(size) {}
  ~DiskUpload() override {
    if (fd_ >= 0) ::close(fd_);
    store_->Release(digest::ToString(digest_));
  }
  Status Init() { return HashPrefix(fd_, committed_, &hash_, path_); }

  int64_t committed_size() const override { return committed_; }

  Status Append(int64_t offset, std::string_view data) override {
    if (offset != committed_) {
      return InvalidArgumentError("write_offset " + std::to_string(offset) + " for blob " +
                                  digest::ToString(digest_) + ": the server holds " +
                                  std::to_string(committed_) + " bytes; resume from there");
    }
    if (static_cast<int64_t>(data.size()) > digest_.size_bytes() - committed_) {
      return InvalidArgumentError("upload of blob " + digest::ToString(digest_) +
                                  " is longer than its digest's size_bytes");
    }
    DELTAVOL_RETURN_IF_ERROR(WriteAll(fd_, data, path_));
    hash_.Update(data);
    committed_ += static_cast<int64_t>(data.size());
    // Start writeback while the upload goes on, so the fsync of Finish has little left to do.
    if (committed_ - flushed_ >= kWritebackBytes) {
      ::sync_file_range(fd_, flushed_, committed_ - flushed_, SYNC_FILE_RANGE_WRITE);
      flushed_ = committed_;
    }
    return OkStatus();
  }

  Status Finish() override {
    if (committed_ != digest_.size_bytes()) {
      return InvalidArgumentError("finish_write for blob " + digest::ToString(digest_) +
                                  " after " + std::to_string(committed_) + " bytes");
    }
    const std::string got = hash_.FinalHex();
    if (got != digest_.hash()) {
      ::close(fd_);
      fd_ = -1;
      ::unlink(path_.c_str());
      committed_ = 0;
      return InvalidArgumentError("digest mismatch: the uploaded bytes hash to " + got +
                                  ", not " + digest_.hash() + "; upload discarded");
    }
    if (::fsync(fd_) != 0) return Errno("fsync " + path_);
    ::close(fd_);
    fd_ = -1;
    return store_->Publish(path_, digest_);
  }

 private:
  DiskBlobStore* store_;
  v1::Digest digest_;
  std::string path_;
  static constexpr int64_t kWritebackBytes = 8 << 20;
  int fd_;
  int64_t committed_;
  int64_t flushed_ = 0;
  digest::Sha256 hash_;
};

class DiskReader : public BlobReader {
 public:
  DiskReader(int fd, int64_t size, std::string path) : fd_(fd), size_(size), path_(std::move(path)) {}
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
  return ::stat(BlobPath(d).c_str(), &st) == 0 && st.st_size == d.size_bytes();
}

WriteStatus DiskBlobStore::QueryWriteStatus(const v1::Digest& d) {
  if (Contains(d)) return {d.size_bytes(), true};
  struct stat st;
  if (::stat(UploadPath(d).c_str(), &st) == 0) return {static_cast<int64_t>(st.st_size), false};
  return {0, false};
}

StatusOr<std::unique_ptr<BlobUpload>> DiskBlobStore::BeginUpload(const v1::Digest& d) {
  const std::string key = digest::ToString(d);
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (!open_uploads_.insert(key).second) {
      return Status(StatusCode::kAborted,
                    "another upload of blob " + key + " is in progress; retry later");
    }
  }
  const std::string path = UploadPath(d);
  const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (fd < 0) {
    Release(key);
    return Errno("open " + path);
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
  auto up = std::make_unique<DiskUpload>(this, d, path, fd, size);
  DELTAVOL_RETURN_IF_ERROR(up->Init());
  return std::unique_ptr<BlobUpload>(std::move(up));
}

void DiskBlobStore::Release(const std::string& key) {
  std::lock_guard<std::mutex> lock(mu_);
  open_uploads_.erase(key);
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
  char name[] = "put-XXXXXX";
  const std::string tmpl = dir_ + "/tmp/" + name;
  std::string path = tmpl;
  const int fd = ::mkstemp(path.data());
  if (fd < 0) return Errno("create " + tmpl);
  Status st = WriteAll(fd, data, path);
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
