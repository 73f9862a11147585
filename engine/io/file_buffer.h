// Whole-file reading with a size limit, and crash-safe whole-file writing.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

#include "common/memory.h"
#include "common/status.h"

namespace deltavol::io {

// Reads `path` into memory. NOT_FOUND if it does not exist, INVALID_ARGUMENT if it is not a
// regular file or is larger than `max_bytes` (checked with stat() before any allocation).
struct FileContents {
  ByteBuffer bytes;
  std::string_view view() const { return {bytes.data.get(), bytes.size}; }
};
StatusOr<FileContents> ReadFile(const std::string& path, uint64_t max_bytes);

// Writes `data` to `path` atomically: a temporary file in the same directory is written, fsync'ed
// and renamed over `path`, so a crash never leaves a half-written output.
Status WriteFileAtomic(const std::string& path, std::string_view data);

}  // namespace deltavol::io
