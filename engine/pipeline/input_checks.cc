#include "pipeline/input_checks.h"

#include <algorithm>
#include <cstdio>
#include <string>
#include <vector>

#include "mesh/analysis.h"

namespace deltavol::pipeline {
namespace {

// The largest ratio of the scan's extent to the mesh's that is taken as the same units.
constexpr double kMaxScanToMeshExtent = 20;

}  // namespace

Status CheckClosedReference(const TriangleMesh& mesh, const mesh::MeshTopology& topo) {
  if (mesh::IsWatertight(topo)) {
    const auto [a, b] = mesh::OverlappingShells(mesh, topo);
    if (a < 0) return OkStatus();
    return InvalidArgumentError(
        "the reference mesh has overlapping shells (components " + std::to_string(a) + " and " +
        std::to_string(b) +
        " of its faces: each is closed, but their solids overlap, so the part's "
        "inside is counted twice there); merge them into one surface (a Boolean union)");
  }
  return InvalidArgumentError("the reference mesh is not a closed solid (" +
                              mesh::WatertightDefects(topo) +
                              " after welding): the delta volume needs an inside; close or repair "
                              "the mesh (`deltavol inspect` lists what is wrong)");
}

Status CheckUnits(const TriangleMesh& mesh, std::span<const Vec3> scan) {
  // The scan's extent from its 1st to 99th percentiles per axis: stray outliers do not count.
  Vec3 extent;
  std::vector<double> v(scan.size());
  for (int a = 0; a < 3; ++a) {
    for (size_t i = 0; i < scan.size(); ++i) v[i] = scan[i][a];
    const size_t lo = v.size() / 100, hi = v.size() - 1 - v.size() / 100;
    std::nth_element(v.begin(), v.begin() + lo, v.end());
    const double low = v[lo];
    std::nth_element(v.begin(), v.begin() + hi, v.end());
    extent[a] = v[hi] - low;
  }
  const double part = ComputeAabb(mesh.vertices).diagonal(), seen = extent.norm();
  if (!(part > 0) || seen <= kMaxScanToMeshExtent * part) return OkStatus();
  const double ratio = seen / part;
  char text[400];
  std::snprintf(text, sizeof text,
                "the scan is %.0f x larger than the reference mesh (%.4g against %.4g units "
                "across): are both in mm? A mesh in metres with a scan in mm gives about 1000 x, "
                "in inches about 25 x (convert the mesh; or crop a scanned background, or the "
                "scan is of another object)",
                ratio, seen, part);
  return FailedPreconditionError(text);
}

}  // namespace deltavol::pipeline
