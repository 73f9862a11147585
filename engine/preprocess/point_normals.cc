#include "preprocess/point_normals.h"

#include <cmath>
#include <queue>

#include <Eigen/Eigenvalues>
#include <tbb/parallel_for.h>

#include "spatial/point_grid.h"

namespace deltavol::preprocess {
namespace {

struct Candidate {
  double agreement;  // |n_from . n_to|
  uint32_t from, to;
  bool operator<(const Candidate& o) const {  // max-heap on agreement, ties by index
    if (agreement != o.agreement) return agreement < o.agreement;
    if (to != o.to) return to > o.to;
    return from > o.from;
  }
};

}  // namespace

StatusOr<OrientedNormals> EstimateOrientedNormals(std::span<const Vec3> points,
                                                  std::span<const Vec3> cad_normals,
                                                  const NormalSettings& s) {
  if (points.size() != cad_normals.size()) {
    return InvalidArgumentError("normals: points and CAD normals differ in number");
  }
  if (!(s.radius_mm > 0)) return InvalidArgumentError("normals: radius must be positive");
  DELTAVOL_ASSIGN_OR_RETURN(auto grid, spatial::PointGrid::Build(points, s.radius_mm));
  const size_t n = points.size();
  OrientedNormals out;
  out.normals.assign(n, Vec3::Zero());
  out.valid.assign(n, 0);
  std::vector<uint8_t> reason(n, 0);  // 1 too few, 2 not flat
  tbb::parallel_for(tbb::blocked_range<size_t>(0, n, 512), [&](const auto& range) {
    for (size_t i = range.begin(); i < range.end(); ++i) {
      // Robust PCA (iteratively reweighted): a neighbour's weight falls with its distance from
      // the current plane, so a point near a crease (a pocket's rim, a dent's edge) takes the
      // plane of its own sheet instead of a bevel between the two.
      Vec3 centre = Vec3::Zero(), normal = Vec3::Zero();
      Vec3 ev = Vec3::Zero();
      uint32_t count = 0;
      for (int pass = 0; pass < 1 + s.robust_passes; ++pass) {
        double sw = 0;
        Vec3 sum = Vec3::Zero();
        Eigen::Matrix3d outer = Eigen::Matrix3d::Zero();
        count = 0;
        grid.ForEachWithin(points[i], s.radius_mm, [&](uint32_t j, double) {
          const Vec3 d = points[j] - points[i];  // relative: no cancellation far from the origin
          double w = 1;
          if (pass > 0) {
            const double off = normal.dot(d - centre) / s.robust_scale_mm;
            w = std::exp(-off * off);
          }
          sw += w;
          sum += w * d;
          outer += w * d * d.transpose();
          ++count;
        });
        if (count < s.min_neighbours || !(sw > 0)) break;
        centre = sum / sw;
        const Eigen::Matrix3d cov = outer / sw - centre * centre.transpose();
        Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig;
        eig.computeDirect(cov);
        ev = eig.eigenvalues();  // ascending
        normal = eig.eigenvectors().col(0).normalized();
      }
      if (count < s.min_neighbours) {
        reason[i] = 1;
        continue;
      }
      if (!(ev[1] > 0) || ev[0] > s.max_flatness * ev[1]) {
        reason[i] = 2;
        continue;
      }
      out.normals[i] = normal;
      out.valid[i] = 1;
    }
  });
  // Orientation: seeds from the CAD, then Prim's maximum spanning tree over |n_i . n_j|.
  std::vector<uint8_t> oriented(n, 0);
  std::priority_queue<Candidate> heap;
  auto push_neighbours = [&](uint32_t i) {
    grid.ForEachWithin(points[i], s.radius_mm, [&](uint32_t j, double) {
      if (j != i && out.valid[j] && !oriented[j]) {
        heap.push({std::abs(out.normals[i].dot(out.normals[j])), i, j});
      }
    });
  };
  for (size_t i = 0; i < n; ++i) {
    if (!out.valid[i]) {
      (reason[i] == 1 ? out.too_few_neighbours : out.not_flat) += 1;
      continue;
    }
    const double c = out.normals[i].dot(cad_normals[i]);
    if (std::abs(c) >= s.seed_cos) {
      if (c < 0) out.normals[i] = -out.normals[i];
      oriented[i] = 1;
      ++out.seeds;
    }
  }
  for (size_t i = 0; i < n; ++i) {
    if (oriented[i]) push_neighbours(static_cast<uint32_t>(i));
  }
  while (!heap.empty()) {
    const Candidate c = heap.top();
    heap.pop();
    if (oriented[c.to]) continue;
    if (out.normals[c.from].dot(out.normals[c.to]) < 0) out.normals[c.to] = -out.normals[c.to];
    oriented[c.to] = 1;
    push_neighbours(c.to);
  }
  for (size_t i = 0; i < n; ++i) {
    if (out.valid[i] && !oriented[i]) {
      out.valid[i] = 0;
      out.normals[i] = Vec3::Zero();
      ++out.unreached;
    }
  }
  return out;
}

}  // namespace deltavol::preprocess
