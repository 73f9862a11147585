// libFuzzer target: io::ParseMesh on arbitrary bytes, one binary per format (DELTAVOL_FUZZ_FORMAT
// is "stl", "obj" or "ply"). A parse must fail with a status or return a mesh whose faces index
// its vertices; anything else (a crash, a sanitizer report, a leak, an allocation beyond
// -rss_limit_mb) is a finding.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string_view>

#include "io/mesh_io.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace deltavol;
  static const io::MeshFormat format = *io::MeshFormatFromName(DELTAVOL_FUZZ_FORMAT);
  io::ReadSettings limits;  // the defaults, as the daemon and the CLI use them
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  const auto r = io::ParseMesh(bytes, "fuzz." DELTAVOL_FUZZ_FORMAT, limits, format);
  if (!r.ok()) return 0;
  const size_t nv = r->mesh.vertices.size();
  for (const Tri& t : r->mesh.faces) {
    for (int k = 0; k < 3; ++k) {
      if (t[k] < 0 || static_cast<size_t>(t[k]) >= nv) std::abort();  // an index past the mesh
    }
  }
  if (r->mesh.faces.size() > limits.max_triangles || nv > limits.max_points) std::abort();
  return 0;
}
