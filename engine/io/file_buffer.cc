#include "io/file_buffer.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

namespace deltavol::io {
namespace {

std::string ErrnoText() { return std::strerror(errno); }

}  // namespace

StatusOr<FileContents> ReadFile(const std::string& path, uint64_t max_bytes) {
  // O_NONBLOCK: opening a FIFO for reading otherwise waits for a writer (an input that hung);
  // it is refused below as not a regular file. Reads of a regular file ignore the flag.
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NONBLOCK);
  if (fd < 0) {
    if (errno == ENOENT) return NotFoundError(path + ": no such file");
    return InvalidArgumentError(path + ": cannot open: " + ErrnoText());
  }
  struct stat st;
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd);
    return InvalidArgumentError(path + ": not a regular file");
  }
  const uint64_t size = static_cast<uint64_t>(st.st_size);
  if (size > max_bytes) {
    ::close(fd);
    return InvalidArgumentError(path + ": file is " + std::to_string(size) +
                                " bytes, over the limit of " + std::to_string(max_bytes) +
                                " bytes (raise max_file_bytes to accept it)");
  }
  FileContents data{AllocateBytes(size)};
  uint64_t done = 0;
  while (done < size) {
    const ssize_t n = ::read(fd, data.bytes.data.get() + done, size - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      const std::string err = ErrnoText();
      ::close(fd);
      return InvalidArgumentError(path + ": read failed at byte " + std::to_string(done) + ": " +
                                  err);
    }
    if (n == 0) break;  // file shrank while reading
    done += static_cast<uint64_t>(n);
  }
  ::close(fd);
  data.bytes.size = done;
  return data;
}

Status WriteFileAtomic(const std::string& path, std::string_view data) {
  const std::string tmp = path + ".tmp." + std::to_string(::getpid());
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) return InvalidArgumentError(path + ": cannot create: " + ErrnoText());
  size_t done = 0;
  while (done < data.size()) {
    const ssize_t n = ::write(fd, data.data() + done, data.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      const std::string err = ErrnoText();
      ::close(fd);
      ::unlink(tmp.c_str());
      return Status(StatusCode::kResourceExhausted, path + ": write failed: " + err);
    }
    done += static_cast<size_t>(n);
  }
  const bool synced = ::fsync(fd) == 0;
  const bool closed = ::close(fd) == 0;
  if (!synced || !closed) {
    const std::string err = ErrnoText();
    ::unlink(tmp.c_str());
    return Status(StatusCode::kResourceExhausted, path + ": flush failed: " + err);
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const std::string err = ErrnoText();
    ::unlink(tmp.c_str());
    return InvalidArgumentError(path + ": cannot rename into place: " + err);
  }
  return OkStatus();
}

}  // namespace deltavol::io
