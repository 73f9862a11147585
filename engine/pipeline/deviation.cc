#include "pipeline/deviation.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstring>

#include "registration/icp.h"
#include "spatial/closest_point_index.h"

namespace deltavol::pipeline {
namespace {

struct Box {
  Aabb box;
  int id;
};

std::vector<Box> RegionBoxes(const std::vector<RegionResult>& regions, double grow) {
  std::vector<Box> out;
  for (const RegionResult& r : regions) {
    Aabb b = ComputeAabb(r.volume.shell.vertices);
    if (b.empty()) continue;
    b.min -= Vec3::Constant(grow);
    b.max += Vec3::Constant(grow);
    out.push_back({b, r.id});
  }
  return out;
}

int Inside(const std::vector<Box>& boxes, const Vec3& p) {
  for (const Box& b : boxes) {
    if ((p.array() >= b.box.min.array()).all() && (p.array() <= b.box.max.array()).all()) {
      return b.id;
    }
  }
  return -1;
}

void PutLe(std::string* out, const void* v, size_t n) {
  out->append(static_cast<const char*>(v), n);  // x86-64 and aarch64 are little-endian
}

}  // namespace

std::array<uint8_t, 3> DeviationColour(double d, double range) {
  // Diverging blue - grey - red (the end colours of Moreland's cool-warm map), linear in RGB.
  static constexpr double kBlue[3] = {59, 76, 192}, kGrey[3] = {221, 221, 221},
                          kRed[3] = {180, 4, 38};
  const double t = range > 0 && std::isfinite(d) ? std::clamp(d / range, -1.0, 1.0) : 0.0;
  const double* end = t < 0 ? kBlue : kRed;
  const double u = std::abs(t);
  std::array<uint8_t, 3> c;
  for (int k = 0; k < 3; ++k)
    c[k] = static_cast<uint8_t>(std::lround(kGrey[k] + u * (end[k] - kGrey[k])));
  return c;
}

StatusOr<DeviationCloud> ComputeDeviation(const spatial::ClosestPointIndex& cad,
                                          const PointCloud& scan, const PipelineResult& r,
                                          const PipelineSettings& s, const CancelToken* cancel) {
  const size_t n = scan.points.size();
  if (r.point_removed.size() != n) {
    return FailedPreconditionError(
        "deviation: the pipeline kept no per-point outlier flags (outputs.deviation_ply off)");
  }
  DeviationCloud out;
  const std::vector<Vec3> registered =
      registration::TransformPoints(r.registration.T_mesh_scan, scan.points);
  const std::vector<spatial::ClosestPoint> hits = cad.QueryBatch(registered);
  if (cancel && cancel->cancelled()) return CancelledError("job cancelled");
  const bool scan_frame = s.output_frame == PipelineSettings::OutputFrame::kScan;
  out.points = scan_frame ? scan.points : registered;
  const double low = r.low_threshold_mm;
  const double grow = low + 2 * r.median_spacing_mm;
  const std::vector<Box> damage = RegionBoxes(r.regions, grow);
  const std::vector<Box> excess = RegionBoxes(r.excess_regions, grow);
  out.signed_distance.resize(n);
  out.region.assign(n, -1);
  out.point_class.resize(n);
  std::vector<double> deviating;
  for (size_t i = 0; i < n; ++i) {
    const double d = hits[i].found() ? hits[i].signed_distance : 0.0;
    out.signed_distance[i] = static_cast<float>(d);
    PointClass c = PointClass::kFit;
    if (r.point_removed[i]) {
      c = PointClass::kOutlier;
    } else if (d < -low || d > low) {
      const int id = Inside(d < 0 ? damage : excess, out.points[i]);
      out.region[i] = id;
      c = id < 0 ? PointClass::kNoise : d < 0 ? PointClass::kDamaged : PointClass::kExcess;
      if (id >= 0) deviating.push_back(std::abs(d));
    }
    out.point_class[i] = static_cast<uint8_t>(c);
    ++out.counts[static_cast<int>(c)];
  }
  out.range_mm = std::max(2 * r.high_threshold_mm, 1e-3);
  if (!deviating.empty()) {
    const size_t q = deviating.size() * 99 / 100;
    std::nth_element(deviating.begin(), deviating.begin() + q, deviating.end());
    out.range_mm = std::max(out.range_mm, deviating[q]);
  }
  return out;
}

std::string EncodeDeviationPly(const DeviationCloud& c, const std::string& frame) {
  char range[64];
  std::snprintf(range, sizeof range, "%.6g", c.range_mm);
  std::string out =
      "ply\nformat binary_little_endian 1.0\n"
      "comment deltavol deviation map: every scan point, mm, " +
      frame +
      " frame\n"
      "comment signed_distance: mm to the CAD surface after registration, < 0 below it\n"
      "comment region: id of the point's delta (class 1) or excess (class 2) region, -1 none\n"
      "comment class: 0 fit, 1 damaged, 2 excess, 3 noise, 4 outlier\n"
      "comment colour: blue at -" +
      std::string(range) + " mm, grey at 0, red at +" + std::string(range) +
      " mm\n"
      "element vertex " +
      std::to_string(c.points.size()) +
      "\n"
      "property float x\nproperty float y\nproperty float z\n"
      "property float signed_distance\nproperty int region\nproperty uchar class\n"
      "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n";
  out.reserve(out.size() + c.points.size() * 23);
  for (size_t i = 0; i < c.points.size(); ++i) {
    const float xyz[3] = {static_cast<float>(c.points[i].x()), static_cast<float>(c.points[i].y()),
                          static_cast<float>(c.points[i].z())};
    PutLe(&out, xyz, sizeof xyz);
    PutLe(&out, &c.signed_distance[i], 4);
    PutLe(&out, &c.region[i], 4);
    PutLe(&out, &c.point_class[i], 1);
    const auto rgb = DeviationColour(c.signed_distance[i], c.range_mm);
    PutLe(&out, rgb.data(), 3);
  }
  return out;
}

}  // namespace deltavol::pipeline
