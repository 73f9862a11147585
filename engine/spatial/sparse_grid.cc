#include "spatial/sparse_grid.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>
#include <tbb/parallel_sort.h>

#include <algorithm>
#include <cmath>
#include <limits>

namespace deltavol::spatial {

namespace {

struct Entry {
  uint64_t key;
  uint32_t index;  // in the input
  bool operator<(const Entry& o) const { return key != o.key ? key < o.key : index < o.index; }
};

constexpr double kInf = std::numeric_limits<double>::infinity();

}  // namespace

StatusOr<SparseGrid> SparseGrid::Build(std::span<const Vec3> points, double cell) {
  if (!(cell > 0) || !std::isfinite(cell)) {
    return InvalidArgumentError("sparse grid: the cell size must be positive");
  }
  if (points.size() >= UINT32_MAX) return ResourceExhaustedError("sparse grid: too many points");
  const bool finite = tbb::parallel_reduce(
      tbb::blocked_range<size_t>(0, points.size()), true,
      [&](const tbb::blocked_range<size_t>& r, bool ok) {
        for (size_t i = r.begin(); i < r.end() && ok; ++i) ok = points[i].allFinite();
        return ok;
      },
      [](bool a, bool b) { return a && b; });
  if (!finite) return InvalidArgumentError("sparse grid: a point is not finite");
  const Aabb box = ComputeAabb(points);
  SparseGrid g;
  g.origin_ = points.empty() ? Vec3::Zero() : box.min;
  g.cell_ = points.empty() ? cell : std::max(cell, box.extent().maxCoeff() / double(kMask - 1));
  // Keys, then a counting sort by x (stable: input order within a slab of constant x), then
  // each slab sorted by key in parallel: linear in the points, and each sort stays in cache.
  std::vector<uint64_t> key(points.size());
  tbb::parallel_for(size_t(0), points.size(), [&](size_t i) {
    int64_t c[3];
    g.CoordsOf(points[i], c);
    key[i] = Pack(c[0], c[1], c[2]);
  });
  int64_t max_x = 0;
  for (uint64_t k : key) max_x = std::max(max_x, static_cast<int64_t>(k >> 42));
  g.slab_.assign(max_x + 2, 0);
  for (uint64_t k : key) ++g.slab_[(k >> 42) + 1];
  for (size_t x = 1; x < g.slab_.size(); ++x) g.slab_[x] += g.slab_[x - 1];
  std::vector<Entry> entries(points.size());
  {
    std::vector<uint32_t> fill(g.slab_.begin(), g.slab_.end() - 1);
    for (size_t i = 0; i < points.size(); ++i) {
      entries[fill[key[i] >> 42]++] = {key[i], static_cast<uint32_t>(i)};
    }
  }
  std::vector<uint64_t>().swap(key);
  g.points_.resize(points.size());
  g.index_.resize(points.size());
  tbb::parallel_for(size_t(0), g.slab_.size() - 1, [&](size_t x) {
    std::sort(entries.begin() + g.slab_[x], entries.begin() + g.slab_[x + 1]);
    for (size_t s = g.slab_[x]; s < g.slab_[x + 1]; ++s) {
      g.index_[s] = entries[s].index;
      g.points_[s] = points[entries[s].index];
    }
  });
  // Cells, and each slab's first cell (slab_ held its first slot until now).
  size_t x_next = 0;
  for (size_t s = 0; s < entries.size(); ++s) {
    if (s == 0 || entries[s].key != entries[s - 1].key) {
      const size_t x = entries[s].key >> 42;
      while (x_next <= x) g.slab_[x_next++] = static_cast<uint32_t>(g.keys_.size());
      g.keys_.push_back(entries[s].key);
      g.start_.push_back(static_cast<uint32_t>(s));
    }
  }
  while (x_next < g.slab_.size()) g.slab_[x_next++] = static_cast<uint32_t>(g.keys_.size());
  g.start_.push_back(static_cast<uint32_t>(entries.size()));
  return g;
}

void SparseGrid::CoordsOf(const Vec3& q, int64_t xyz[3]) const {
  for (int a = 0; a < 3; ++a) {
    const double u = std::floor((q[a] - origin_[a]) / cell_);
    xyz[a] = static_cast<int64_t>(std::clamp(u, 0.0, static_cast<double>(kMask)));
  }
}

int SparseGrid::ColumnsFrom(const int64_t xyz[3], int reach, size_t* cursor,
                            std::pair<uint32_t, uint32_t>* out) const {
  const int64_t z0 = std::max<int64_t>(0, xyz[2] - reach), z1 = std::min(kMask, xyz[2] + reach);
  int n = 0, k = 0;
  for (int64_t x = xyz[0] - reach; x <= xyz[0] + reach; ++x) {
    for (int64_t y = xyz[1] - reach; y <= xyz[1] + reach; ++y, ++k) {
      if (x < 0 || x + 1 >= static_cast<int64_t>(slab_.size()) || y < 0 || y > kMask) continue;
      // Gallop from the cursor (at least the slab's first cell) to the first key >= (x, y, z0);
      // the column's few cells follow.
      const uint64_t first = Pack(x, y, z0), last = Pack(x, y, z1);
      size_t c = std::max<size_t>(cursor[k], slab_[x]);
      if (c < keys_.size() && keys_[c] < first) {
        size_t step = 1;
        while (c + step < keys_.size() && keys_[c + step] < first) c += step, step *= 2;
        const size_t hi = std::min(keys_.size(), c + step + 1);
        c = std::lower_bound(keys_.begin() + c, keys_.begin() + hi, first) - keys_.begin();
      }
      cursor[k] = c;
      size_t e = c;
      while (e < keys_.size() && keys_[e] <= last) ++e;
      if (e > c) out[n++] = {start_[c], start_[e]};
    }
  }
  return n;
}

int SparseGrid::Columns(const int64_t xyz[3], int reach, std::pair<uint32_t, uint32_t>* out) const {
  size_t cursor[25] = {};
  return ColumnsFrom(xyz, reach, cursor, out);
}

int SparseGrid::ColumnWalker::Columns(size_t cell, std::pair<uint32_t, uint32_t>* out) {
  int64_t xyz[3];
  grid_->CellCoords(cell, xyz);
  return grid_->ColumnsFrom(xyz, reach_, cursor_, out);
}

double SparseGrid::KthNearestSquared(const Vec3& q, size_t k) const {
  if (k == 0) return 0;
  std::vector<double> best;  // the k smallest so far, ascending
  best.reserve(k + 1);
  int64_t c[3];
  CoordsOf(q, c);
  ForEachInBlock(c, 1, [&](size_t s) {
    const double d2 = (points_[s] - q).squaredNorm();
    if (best.size() == k && d2 >= best.back()) return;
    best.insert(std::upper_bound(best.begin(), best.end(), d2), d2);
    if (best.size() > k) best.pop_back();
  });
  if (best.size() < k || !(best.back() < cell_ * cell_)) return kInf;
  return best.back();
}

namespace {

struct Samples {
  size_t stride, n, q;  // every stride-th point, n of them, the quantile's index among them
};

Samples SampleAt(size_t points, double quantile, size_t samples) {
  Samples s;
  s.stride = std::max<size_t>(1, points / std::max<size_t>(samples, 1));
  s.n = (points + s.stride - 1) / s.stride;
  s.q = std::min(s.n - 1, static_cast<size_t>(quantile * static_cast<double>(s.n)));
  return s;
}

}  // namespace

double SurfaceSpacingGuess(std::span<const Vec3> points, size_t samples) {
  if (points.size() < 2) return 0;
  const Samples at = SampleAt(points.size(), 0.5, samples);
  double extent = 0;
  for (int a = 0; a < 3; ++a) {
    std::vector<double> v;  // (non-finite coordinates left out: no order for nth_element)
    for (size_t j = 0; j < at.n; ++j) {
      if (std::isfinite(points[j * at.stride][a])) v.push_back(points[j * at.stride][a]);
    }
    if (v.size() < 2) continue;
    const size_t lo = v.size() / 50, hi = v.size() - 1 - v.size() / 50;
    std::nth_element(v.begin(), v.begin() + lo, v.end());
    const double vlo = v[lo];
    std::nth_element(v.begin(), v.begin() + hi, v.end());
    extent = std::max(extent, v[hi] - vlo);
  }
  if (!(extent > 0) || !std::isfinite(extent)) {
    extent = ComputeAabb(points).extent().maxCoeff();
    if (!(extent > 0) || !std::isfinite(extent)) return 0;
  }
  return extent / std::sqrt(static_cast<double>(points.size()));
}

double NeighbourSquaredDistanceQuantile(const SparseGrid& grid, std::span<const Vec3> points,
                                        size_t k, double quantile, size_t samples) {
  if (k == 0 || points.size() <= k || !(quantile >= 0 && quantile <= 1)) return 0;
  const Samples at = SampleAt(points.size(), quantile, samples);
  std::vector<double> d(at.n);
  tbb::parallel_for(size_t(0), at.n, [&](size_t j) {
    d[j] = grid.KthNearestSquared(points[j * at.stride], k + 1);  // + the point itself
  });
  std::nth_element(d.begin(), d.begin() + at.q, d.end());
  return d[at.q];
}

double NeighbourSquaredDistanceQuantile(std::span<const Vec3> points, size_t k, double quantile,
                                        size_t samples) {
  if (k == 0 || points.size() <= k || !(quantile >= 0 && quantile <= 1)) return 0;
  const double full = ComputeAabb(points).extent().norm();
  if (!(full > 0) || !std::isfinite(full)) return 0;  // coincident (or non-finite) points
  double cell = 2.0 * std::sqrt(static_cast<double>(k)) * SurfaceSpacingGuess(points, samples);
  if (!(cell > 0)) cell = full;
  for (;;) {
    auto grid = SparseGrid::Build(points, cell);
    if (!grid.ok()) return 0;
    const double d2 = NeighbourSquaredDistanceQuantile(*grid, points, k, quantile, samples);
    if (std::isfinite(d2)) return d2;
    // Beyond one cell. Once the cell spans the whole box every point is within reach, so the
    // value is finite by then.
    if (grid->cell() > full) return 0;
    cell = 2 * grid->cell();
  }
}

}  // namespace deltavol::spatial
