#include "spatial/point_kdtree.h"

#include <nanoflann.hpp>

namespace deltavol::spatial {
namespace {

struct Cloud {
  std::vector<Vec3> pts;
  size_t kdtree_get_point_count() const { return pts.size(); }
  double kdtree_get_pt(size_t i, size_t dim) const { return pts[i][dim]; }
  template <class BBox>
  bool kdtree_get_bbox(BBox&) const {
    return false;
  }
};

using Tree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<double, Cloud>, Cloud,
                                                 3, uint32_t>;

// Counts points within a squared radius and stops the search at `stop_at`.
struct CountingResultSet {
  double radius2;
  size_t stop_at;
  size_t count = 0;
  size_t size() const { return count; }
  bool full() const { return true; }
  double worstDist() const { return radius2; }
  bool addPoint(double dist, uint32_t) {
    if (dist < radius2) ++count;
    return count < stop_at;
  }
};

}  // namespace

struct PointKdTree::Impl {
  Cloud cloud;
  std::unique_ptr<Tree> tree;
};

PointKdTree::PointKdTree(std::span<const Vec3> points) : impl_(std::make_unique<Impl>()) {
  impl_->cloud.pts.assign(points.begin(), points.end());
  impl_->tree =
      std::make_unique<Tree>(3, impl_->cloud, nanoflann::KDTreeSingleIndexAdaptorParams(16));
  impl_->tree->buildIndex();
}

PointKdTree::~PointKdTree() = default;

size_t PointKdTree::size() const { return impl_->cloud.pts.size(); }

int32_t PointKdTree::Nearest(const Vec3& q, double* squared_distance) const {
  int32_t idx = -1;
  double d2 = std::numeric_limits<double>::infinity();
  Nearest(q, 1, &idx, &d2);
  if (squared_distance) *squared_distance = d2;
  return idx;
}

size_t PointKdTree::Nearest(const Vec3& q, size_t k, int32_t* indices,
                            double* squared_distances) const {
  if (size() == 0 || k == 0) return 0;
  std::vector<uint32_t> idx(k);
  nanoflann::KNNResultSet<double, uint32_t> rs(k);
  rs.init(idx.data(), squared_distances);
  impl_->tree->findNeighbors(rs, q.data(), nanoflann::SearchParams());
  const size_t n = rs.size();
  for (size_t i = 0; i < n; ++i) indices[i] = static_cast<int32_t>(idx[i]);
  return n;
}

size_t PointKdTree::CountWithin(const Vec3& q, double radius, size_t stop_at) const {
  if (size() == 0 || stop_at == 0) return 0;
  CountingResultSet rs{radius * radius, stop_at};
  impl_->tree->findNeighbors(rs, q.data(), nanoflann::SearchParams());
  return rs.count;
}

}  // namespace deltavol::spatial
