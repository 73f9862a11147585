#include "volume/hole_fill.h"

#include <algorithm>
#include <vector>

#include "spatial/point_grid.h"
#include "spatial/point_kdtree.h"
#include "volume/apss.h"

namespace deltavol::volume {
namespace {

// Representatives per query: ~2 mm around it at 0.45 mm cells, then wider while only one sheet
// shows (an unseen wall 4-5 mm tall: its seen part lies beyond the first ring).
constexpr size_t kNearest[] = {32, 128, 512};
constexpr size_t kMinSheet = 3;  // representatives for a sheet to count

// The sheet a normal belongs to: the first whose first normal agrees with it better than
// same_sheet_cos; `sheets` (a new one, for the caller to append) when none does.
template <typename FirstNormal>
size_t SheetOf(size_t sheets, const FirstNormal& first, const Vec3& n, double same_sheet_cos) {
  size_t s = 0;
  while (s < sheets && first(s).dot(n) < same_sheet_cos) ++s;
  return s;
}

struct Sheet {
  Vec3 normal = Vec3::Zero();  // its first (nearest) member's
  Vec3 mean_normal = Vec3::Zero();
  Vec3 centroid = Vec3::Zero();
  std::vector<size_t> members;  // positions in the query's nearest list
};

}  // namespace

struct HoleSides::Impl {
  std::vector<Vec3> p, n;
  double same_sheet = 0.9;
  std::unique_ptr<spatial::PointKdTree> tree;
};

HoleSides::HoleSides() : impl_(std::make_unique<Impl>()) {}
HoleSides::~HoleSides() = default;
size_t HoleSides::representatives() const { return impl_->p.size(); }

StatusOr<std::unique_ptr<HoleSides>> HoleSides::Build(std::span<const Vec3> points,
                                                      std::span<const Vec3> normals, double cell_mm,
                                                      double same_sheet_cos) {
  if (points.size() != normals.size()) {
    return InvalidArgumentError("hole fill: points and normals differ in number");
  }
  DELTAVOL_ASSIGN_OR_RETURN(auto grid, spatial::PointGrid::Build(points, cell_mm));
  std::unique_ptr<HoleSides> out(new HoleSides());
  Impl& im = *out->impl_;
  im.same_sheet = same_sheet_cos;
  const int* dims = grid.dims();
  std::vector<Vec3> first, sum_p, sum_n;
  std::vector<double> count;
  for (int z = 0; z < dims[2]; ++z) {
    for (int y = 0; y < dims[1]; ++y) {
      for (int x = 0; x < dims[0]; ++x) {
        // One representative per sheet in the cell, in the order the sheets first appear.
        first.clear(), sum_p.clear(), sum_n.clear(), count.clear();
        for (const uint32_t i : grid.CellPoints(x, y, z)) {
          const size_t s = SheetOf(
              first.size(), [&](size_t k) -> const Vec3& { return first[k]; }, normals[i],
              same_sheet_cos);
          if (s == first.size()) {
            first.push_back(normals[i]);
            sum_p.push_back(Vec3::Zero());
            sum_n.push_back(Vec3::Zero());
            count.push_back(0);
          }
          sum_p[s] += points[i];
          sum_n[s] += normals[i];
          count[s] += 1;
        }
        for (size_t s = 0; s < first.size(); ++s) {
          if (!(sum_n[s].norm() > 0)) continue;
          im.p.push_back(sum_p[s] / count[s]);
          im.n.push_back(sum_n[s].normalized());
        }
      }
    }
  }
  im.tree = std::make_unique<spatial::PointKdTree>(im.p);
  return out;
}

bool HoleSides::Value(const Vec3& x, double* value) const {
  const Impl& im = *impl_;
  thread_local std::vector<int32_t> ids;
  thread_local std::vector<double> d2;
  std::vector<Sheet> sheets;
  size_t k = 0;
  for (const size_t want : kNearest) {
    ids.resize(want);
    d2.resize(want);
    k = im.tree->Nearest(x, want, ids.data(), d2.data());
    if (k == 0) return false;
    // Sheets in order of their nearest member.
    sheets.clear();
    for (size_t q = 0; q < k; ++q) {
      const Vec3& nq = im.n[ids[q]];
      const size_t s = SheetOf(
          sheets.size(), [&](size_t j) -> const Vec3& { return sheets[j].normal; }, nq,
          im.same_sheet);
      if (s == sheets.size()) sheets.push_back({nq, Vec3::Zero(), Vec3::Zero(), {}});
      sheets[s].members.push_back(q);
    }
    size_t full = 0;
    for (const Sheet& s : sheets) full += s.members.size() >= kMinSheet;
    if (full >= 2 || k < want) break;
  }
  // A sheet's value at x: the sphere fitted to its members (weights falling to 0 at 1.01 x the
  // farthest query member), or its nearest member's plane where the fit degenerates.
  const double radius = 1.01 * std::sqrt(d2[k - 1]) + 1e-9, inv_r2 = 1 / (radius * radius);
  auto fit = [&](const Sheet& s) {
    SphereSums sums;
    for (size_t q : s.members) {
      const double t = 1 - d2[q] * inv_r2;
      sums.Add(im.p[ids[q]] - x, im.n[ids[q]], t * t * t);
    }
    double v = 0;
    if (sums.Value(radius, &v)) return v;
    const size_t q = s.members[0];
    return im.n[ids[q]].dot(x - im.p[ids[q]]);
  };
  std::vector<const Sheet*> kept;
  for (Sheet& s : sheets) {
    if (s.members.size() < kMinSheet) continue;
    for (size_t q : s.members) {
      s.centroid += im.p[ids[q]];
      s.mean_normal += im.n[ids[q]];
    }
    s.centroid /= static_cast<double>(s.members.size());
    s.mean_normal.normalize();
    kept.push_back(&s);
    if (kept.size() == 2) break;
  }
  if (kept.empty()) {  // scattered normals only: the nearest representative's plane
    *value = im.n[ids[0]].dot(x - im.p[ids[0]]);
    return true;
  }
  const double fa = fit(*kept[0]);
  if (kept.size() == 1) {
    *value = fa;
    return true;
  }
  const Sheet &a = *kept[0], &b = *kept[1];
  const double fb = fit(b);
  const double b_over_a = a.mean_normal.dot(b.centroid - a.centroid);
  const double a_over_b = b.mean_normal.dot(a.centroid - b.centroid);
  if (b_over_a > 0 && a_over_b > 0) {
    *value = std::min(fa, fb);
  } else if (b_over_a < 0 && a_over_b < 0) {
    *value = std::max(fa, fb);
  } else {
    *value = fa;
  }
  return true;
}

}  // namespace deltavol::volume
