// SparseGrid: the points of a whole scan bucketed in cubic cells, stored by cell (memory follows
// the points, not their box: a scan of millions of points over a large part, with outliers far
// away, never allocates empty cells). Cells are sorted by key (x, then y, then z); within a cell
// the points keep their input order, so every visit order is deterministic. The points are copied
// in cell order, so a neighbourhood is read from contiguous memory (a scan in acquisition order
// would be read at random). Thread-safe for queries. Units: mm, any frame.
#pragma once

#include <cstdint>
#include <span>
#include <utility>
#include <vector>

#include "common/geometry.h"
#include "common/status.h"

namespace deltavol::spatial {

class SparseGrid {
 public:
  // INVALID_ARGUMENT for cell <= 0 or non-finite points; RESOURCE_EXHAUSTED for 2^32 points or
  // more. Cell coordinates take 21 bits per axis: over a very large extent the cell grows to
  // extent / (2^21 - 2) (a larger cell only makes queries scan more points).
  static StatusOr<SparseGrid> Build(std::span<const Vec3> points, double cell);

  double cell() const { return cell_; }
  size_t size() const { return points_.size(); }
  // Point `slot` in cell order, and its index in the input.
  const Vec3& point(size_t slot) const { return points_[slot]; }
  uint32_t index(size_t slot) const { return index_[slot]; }
  // Occupied cells: their count, their coordinates, and the slots [begin, end) of their points.
  size_t cells() const { return keys_.size(); }
  void CellCoords(size_t c, int64_t xyz[3]) const {
    xyz[0] = static_cast<int64_t>(keys_[c] >> 42);
    xyz[1] = static_cast<int64_t>((keys_[c] >> 21) & kMask);
    xyz[2] = static_cast<int64_t>(keys_[c] & kMask);
  }
  size_t CellBegin(size_t c) const { return start_[c]; }
  size_t CellEnd(size_t c) const { return start_[c + 1]; }
  // The cell coordinates of a point anywhere (clamped to the grid's range).
  void CoordsOf(const Vec3& q, int64_t xyz[3]) const;

  // The slot ranges [begin, end) of the (2 reach + 1)^2 columns (x, y) of cells within `reach`
  // cells of (x, y, z) on each axis (cells z - reach .. z + reach of one column are one
  // contiguous run), x then y ascending, empty ones left out; returns how many. `out` holds
  // (2 reach + 1)^2 pairs.
  int Columns(const int64_t xyz[3], int reach, std::pair<uint32_t, uint32_t>* out) const;

  // Columns() for the occupied cells visited in ascending order (cell ids, gaps allowed): each
  // column's search starts where the same column offset's previous one ended and gallops
  // forward, since the wanted keys grow with the cell's. Amortised O(1) per column instead of a
  // binary search. One walker per thread (e.g. per blocked_range of cells).
  class ColumnWalker {
   public:
    ColumnWalker(const SparseGrid& grid, int reach) : grid_(&grid), reach_(reach) {}
    int Columns(size_t cell, std::pair<uint32_t, uint32_t>* out);

   private:
    const SparseGrid* grid_;
    int reach_;
    size_t cursor_[25] = {};
  };

  // Calls fn(slot) for the points of every cell within `reach` cells of (x, y, z) on each axis,
  // cells in key order (x, then y, then z), points in input order within a cell. reach <= 2.
  template <typename Fn>
  void ForEachInBlock(const int64_t xyz[3], int reach, Fn&& fn) const {
    std::pair<uint32_t, uint32_t> columns[25];
    const int n = Columns(xyz, reach, columns);
    for (int c = 0; c < n; ++c) {
      for (size_t s = columns[c].first; s < columns[c].second; ++s) fn(s);
    }
  }

  // The squared distance from q to its k-th nearest point (k >= 1; q itself counts when it is one
  // of the points) if that point lies within one cell of q (then every nearer point was seen:
  // exact); +infinity otherwise, or when fewer than k points are within reach.
  double KthNearestSquared(const Vec3& q, size_t k) const;

 private:
  static constexpr int64_t kMask = (int64_t{1} << 21) - 1;
  // Columns() starting each column's search at cursor[k] (k: the column's offset, x then y),
  // which it moves to the column's first cell; cursors only move forward (ColumnWalker).
  int ColumnsFrom(const int64_t xyz[3], int reach, size_t* cursor,
                  std::pair<uint32_t, uint32_t>* out) const;
  static uint64_t Pack(int64_t x, int64_t y, int64_t z) {
    return (static_cast<uint64_t>(x) << 42) | (static_cast<uint64_t>(y) << 21) |
           static_cast<uint64_t>(z);
  }
  Vec3 origin_ = Vec3::Zero();
  double cell_ = 1;
  std::vector<Vec3> points_;     // #P, in cell order
  std::vector<uint32_t> index_;  // #P, input index of each slot
  std::vector<uint64_t> keys_;   // #cells, ascending
  std::vector<uint32_t> start_;  // #cells + 1
  std::vector<uint32_t> slab_;   // max x + 2: the first cell of each slab of constant x
};

// The squared distance (mm^2) from each of up to `samples` points, taken at a fixed stride of the
// input, to its k-th nearest other point (k >= 1; a coincident copy counts as a neighbour at 0),
// at `quantile` in [0, 1]: the value at index min(#samples - 1, floor(quantile * #samples)) in
// ascending order. Exact (as a k-d tree would give), from a sparse grid whose cell starts at an
// estimate of the spacing and doubles while that value lies beyond one cell, so the cost is one
// sort of the points, not a tree over them. 0 for k or fewer points or a quantile outside
// [0, 1]. Parallel (TBB), deterministic.
double NeighbourSquaredDistanceQuantile(std::span<const Vec3> points, size_t k, double quantile,
                                        size_t samples);
// The same from a grid built over `points`: +infinity when the value lies beyond one cell.
double NeighbourSquaredDistanceQuantile(const SparseGrid& grid, std::span<const Vec3> points,
                                        size_t k, double quantile, size_t samples);

// A first guess of the spacing (mm) of points on a surface: their robust extent (2nd to 98th
// percentile of up to `samples` of them on each axis, so a few far outliers do not count; the
// box when that is 0) over sqrt(#points), the spacing of points spread over a square that
// wide. 0 for fewer than two points or coincident ones.
double SurfaceSpacingGuess(std::span<const Vec3> points, size_t samples);

}  // namespace deltavol::spatial
