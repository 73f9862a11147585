// libFuzzer target: io::ParsePointCloud on arbitrary bytes, one binary per format
// (DELTAVOL_FUZZ_FORMAT is "ply", "pcd" or "xyz"). A parse must fail with a status or return at
// most max_points points, all finite (skip_invalid_points is off); anything else is a finding.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string_view>

#include "io/cloud_io.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace deltavol;
  static const io::CloudFormat format = *io::CloudFormatFromName(DELTAVOL_FUZZ_FORMAT);
  io::ReadSettings limits;
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  const auto r = io::ParsePointCloud(bytes, "fuzz." DELTAVOL_FUZZ_FORMAT, limits, format);
  if (!r.ok()) return 0;
  if (r->cloud.points.size() > limits.max_points) std::abort();
  for (const Vec3& p : r->cloud.points) {
    if (!p.allFinite()) std::abort();  // NaN/Inf must be refused by default
  }
  return 0;
}
