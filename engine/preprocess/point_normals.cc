#include "preprocess/point_normals.h"

#include <cmath>
#include <queue>

#include <Eigen/Eigenvalues>
#include <tbb/parallel_for.h>

#include "spatial/point_grid.h"
#include "spatial/point_kdtree.h"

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
                                                  std::span<const float> cad_distance,
                                                  const NormalSettings& s) {
  if (points.size() != cad_normals.size() || points.size() != cad_distance.size()) {
    return InvalidArgumentError("normals: points and CAD normals differ in number");
  }
  if (!(s.radius_mm > 0)) return InvalidArgumentError("normals: radius must be positive");
  DELTAVOL_ASSIGN_OR_RETURN(auto grid, spatial::PointGrid::Build(points, s.radius_mm));
  const size_t n = points.size();
  OrientedNormals out;
  out.normals.assign(n, Vec3::Zero());
  out.valid.assign(n, 0);
  out.support_mm.assign(n, 0);
  std::vector<Vec3> guide(n, Vec3::Zero());  // plain PCA normals, for the orientation
  const spatial::PointKdTree tree(points);
  DELTAVOL_ASSIGN_OR_RETURN(auto guide_grid, spatial::PointGrid::Build(points, 2 * s.radius_mm));
  std::vector<uint8_t> reason(n, 0);  // 1 too few, 2 not flat
  tbb::parallel_for(tbb::blocked_range<size_t>(0, n, 512), [&](const auto& range) {
    for (size_t i = range.begin(); i < range.end(); ++i) {
      // Robust PCA (iteratively reweighted): a neighbour's weight falls with its distance from
      // the current plane, so a point near a crease (a pocket's rim, a dent's edge) takes the
      // plane of its own sheet instead of a bevel between the two.
      Vec3 centre = Vec3::Zero(), normal = Vec3::Zero();
      Vec3 ev = Vec3::Zero();
      uint32_t count = 0;
      // The neighbourhood: within the radius, or the knn nearest where that holds too few.
      thread_local std::vector<int32_t> ids;
      thread_local std::vector<double> d2;
      ids.clear();
      grid.ForEachWithin(points[i], s.radius_mm, [&](uint32_t j, double) {
        ids.push_back(static_cast<int32_t>(j));
      });
      out.support_mm[i] = static_cast<float>(s.radius_mm);
      if (ids.size() < s.min_neighbours && s.knn > ids.size()) {
        ids.resize(s.knn);
        d2.resize(s.knn);
        ids.resize(tree.Nearest(points[i], s.knn, ids.data(), d2.data()));
        if (!ids.empty()) out.support_mm[i] = static_cast<float>(std::sqrt(d2[ids.size() - 1]));
      }
      for (int pass = 0; pass < 1 + s.robust_passes; ++pass) {
        double sw = 0;
        Vec3 sum = Vec3::Zero();
        Eigen::Matrix3d outer = Eigen::Matrix3d::Zero();
        count = 0;
        for (int32_t j : ids) {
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
        }
        if (count < std::min<uint32_t>(s.min_neighbours, 6) || !(sw > 0)) break;
        centre = sum / sw;
        const Eigen::Matrix3d cov = outer / sw - centre * centre.transpose();
        Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig;
        eig.computeDirect(cov);
        ev = eig.eigenvalues();  // ascending
        normal = eig.eigenvectors().col(0).normalized();
      }
      if (count < std::min<uint32_t>(s.min_neighbours, 6)) {
        reason[i] = 1;
        continue;
      }
      if (!(ev[1] > 0) || ev[0] > s.max_flatness * ev[1]) {
        reason[i] = 2;
        continue;
      }
      out.normals[i] = normal;
      out.valid[i] = 1;
      // The orientation guide: plain PCA over twice the radius (or the guide_knn nearest points
      // where that holds fewer than half as many), wide enough to turn
      // gradually over a crease and to bridge a gap in the scan along it (a pocket's wall meets
      // its floor where neither station saw the corner).
      {
        thread_local std::vector<int32_t> gi;
        thread_local std::vector<double> gd;
        gi.clear();
        guide_grid.ForEachWithin(points[i], 2 * s.radius_mm, [&](uint32_t j, double) {
          gi.push_back(static_cast<int32_t>(j));
        });
        if (gi.size() < s.guide_knn / 2) {
          gi.resize(s.guide_knn);
          gd.resize(s.guide_knn);
          gi.resize(tree.Nearest(points[i], s.guide_knn, gi.data(), gd.data()));
        }
        Vec3 sum = Vec3::Zero();
        Eigen::Matrix3d outer = Eigen::Matrix3d::Zero();
        for (int32_t j : gi) {
          const Vec3 d = points[j] - points[i];
          sum += d;
          outer += d * d.transpose();
        }
        const Vec3 mean = sum / std::max<size_t>(gi.size(), 1);
        Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig;
        eig.computeDirect(outer / std::max<size_t>(gi.size(), 1) - mean * mean.transpose());
        guide[i] = eig.eigenvectors().col(0).normalized();
      }
    }
  });
  // Orientation: seeds from the CAD, then Prim's maximum spanning tree over |n_i . n_j|.
  std::vector<uint8_t> oriented(n, 0);
  std::priority_queue<Candidate> heap;
  // Neighbours for the orientation graph: the PCA's (radius, or knn where sparse).
  auto for_neighbours = [&](uint32_t i, const auto& fn) {
    if (out.support_mm[i] > s.radius_mm) {
      int32_t ids[64];
      double d2[64];
      const size_t k = tree.Nearest(points[i], std::min<uint32_t>(s.knn, 64), ids, d2);
      for (size_t q = 0; q < k; ++q) fn(static_cast<uint32_t>(ids[q]));
    } else {
      grid.ForEachWithin(points[i], s.radius_mm, [&](uint32_t j, double) { fn(j); });
    }
  };
  auto push_neighbours = [&](uint32_t i) {
    for_neighbours(i, [&](uint32_t j) {
      if (j != i && out.valid[j] && !oriented[j]) {
        heap.push({std::abs(guide[i].dot(guide[j])), i, j});
      }
    });
  };
  for (size_t i = 0; i < n; ++i) {
    if (!out.valid[i]) {
      (reason[i] == 1 ? out.too_few_neighbours : out.not_flat) += 1;
      continue;
    }
    // A seed's confidence falls with its depth below the CAD surface: deep down, the closest
    // CAD face may lie on the far side of a thin wall (a pocket's end wall 1 mm from the part's
    // side face faces away from it), so seeds near the surface orient first and deep ones only
    // what the propagation has not reached.
    const double c = guide[i].dot(cad_normals[i]);
    if (std::abs(c) >= s.seed_cos) {
      if (c < 0) guide[i] = -guide[i];
      const double confidence = std::abs(c) * std::exp(-std::abs(cad_distance[i]) / s.seed_depth_mm);
      heap.push({confidence, static_cast<uint32_t>(i), static_cast<uint32_t>(i)});
      ++out.seeds;
    }
  }
  for (bool grew = true; grew;) {
    grew = false;
    while (!heap.empty()) {
      const Candidate c = heap.top();
      heap.pop();
      if (oriented[c.to]) continue;
      // from == to: a seed, already turned to the CAD's side.
      if (c.from != c.to && guide[c.from].dot(guide[c.to]) < 0) guide[c.to] = -guide[c.to];
      oriented[c.to] = 1;
      grew = true;
      push_neighbours(c.to);
    }
    // A sparse point lists dense neighbours that do not list it (knn against a radius): it
    // joins from its own list.
    for (size_t i = 0; i < n; ++i) {
      if (!out.valid[i] || oriented[i] || !(out.support_mm[i] > s.radius_mm)) continue;
      for_neighbours(static_cast<uint32_t>(i), [&](uint32_t j) {
        if (j != i && oriented[j]) {
          heap.push({std::abs(guide[i].dot(guide[j])), j, static_cast<uint32_t>(i)});
        }
      });
    }
    grew = grew || !heap.empty();
  }
  for (size_t i = 0; i < n; ++i) {
    // The robust normal takes the side of the plain PCA normal, which turns gradually over a
    // crease (so the propagation above can follow it) where the robust one jumps by 90 degrees.
    if (oriented[i] && out.normals[i].dot(guide[i]) < 0) out.normals[i] = -out.normals[i];
    if (out.valid[i] && !oriented[i]) {
      out.valid[i] = 0;
      out.normals[i] = Vec3::Zero();
      ++out.unreached;
    }
  }
  return out;
}

}  // namespace deltavol::preprocess
