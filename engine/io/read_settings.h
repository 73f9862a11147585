// Limits and policies shared by every reader in engine/io.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "common/cancel.h"
#include "common/status.h"

namespace deltavol::io {

struct ReadSettings {
  // Files larger than this are refused before they are read (bytes). Default 4 GiB.
  uint64_t max_file_bytes = 4ull << 30;
  // Largest triangle count a mesh file may declare or contain. 50 M triangles is ~2.4 GB of
  // indexed mesh in memory; raise it deliberately.
  uint64_t max_triangles = 50'000'000;
  // Largest vertex / point count a file may declare or contain (100 M points = 2.4 GB).
  uint64_t max_points = 100'000'000;
  // NaN/Inf coordinates are an error by default. Organised PCD clouds mark missing pixels with
  // NaN; set this to drop such points instead (the number dropped is reported as a warning).
  bool skip_invalid_points = false;
  // Checked every kCancelEvery elements (lines, facets, points, faces): once it fires the reader
  // stops with CANCELLED (a large file ends within a fraction of a second). nullptr: never.
  const CancelToken* cancel = nullptr;
};

inline constexpr uint64_t kCancelEvery = 1 << 15;

// CANCELLED when element `i` is a checkpoint and settings.cancel has fired.
inline Status CheckCancel(const ReadSettings& settings, uint64_t i) {
  if (settings.cancel && (i & (kCancelEvery - 1)) == 0 && settings.cancel->cancelled()) {
    return CancelledError("reading cancelled");
  }
  return OkStatus();
}

// Informational messages a reader wants the user to see (never errors).
using Warnings = std::vector<std::string>;

}  // namespace deltavol::io
