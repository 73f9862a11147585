#include "synth/tools.h"

#include <tbb/parallel_for.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <vector>

#include "common/union_find.h"

namespace deltavol::synth {
namespace {

// The ray's parameter range inside the box (slab test), within [0, t_max].
bool ClipToBox(const Aabb& box, const Vec3& o, const Vec3& d, double t_max, double* t0,
               double* t1) {
  double lo = 0, hi = t_max;
  for (int a = 0; a < 3; ++a) {
    if (std::abs(d[a]) < 1e-300) {
      if (o[a] < box.min[a] || o[a] > box.max[a]) return false;
      continue;
    }
    double ta = (box.min[a] - o[a]) / d[a], tb = (box.max[a] - o[a]) / d[a];
    if (ta > tb) std::swap(ta, tb);
    lo = std::max(lo, ta);
    hi = std::min(hi, tb);
  }
  *t0 = lo;
  *t1 = hi;
  return hi > lo;
}

}  // namespace

bool BallTool::Interval(const Vec3& o, const Vec3& d, double t_max, double* t0, double* t1) const {
  const Vec3 oc = o - c_;
  const double b = oc.dot(d), cc = oc.squaredNorm() - r_ * r_;
  const double disc = b * b - cc;
  if (disc <= 0) return false;
  const double s = std::sqrt(disc);
  *t0 = std::max(0.0, -b - s);
  *t1 = std::min(t_max, -b + s);
  return *t1 > *t0;
}

Aabb BallTool::Bounds(const Aabb& clip) const {
  Aabb b;
  b.min = c_ - Vec3::Constant(r_);
  b.max = c_ + Vec3::Constant(r_);
  return Intersection(b, clip);
}

PocketTool::PocketTool(const PocketShape& s, const Aabb& limit)
    : s_(s), tan_(std::tan(s.draft_deg * M_PI / 180)), cos_(std::cos(s.draft_deg * M_PI / 180)) {
  double top = 0;
  for (int k = 0; k < 8; ++k) {
    const Vec3 c((k & 1) ? limit.max.x() : limit.min.x(), (k & 2) ? limit.max.y() : limit.min.y(),
                 (k & 4) ? limit.max.z() : limit.min.z());
    top = std::max(top, (c - s.o).dot(s.w));
  }
  const double grow = (top + s.depth) * tan_;
  for (int k = 0; k < 8; ++k) {
    const double x = (k & 1 ? 1 : -1) * (s.a + grow), y = (k & 2 ? 1 : -1) * (s.b + grow);
    const double z = k & 4 ? top : -s.depth;
    box_.Extend(s.o + x * s.u + y * s.v + z * s.w);
  }
  box_ = Intersection(box_, limit);
}

double PocketTool::Phi(const Vec3& p) const {
  const Vec3 q = p - s_.o;
  const double x = std::abs(q.dot(s_.u)), y = std::abs(q.dot(s_.v)), z = q.dot(s_.w);
  const double grow = std::max(0.0, z + s_.depth) * tan_;
  const double ai = s_.a + grow - s_.rf, bi = s_.b + grow - s_.rf;
  const double ri = std::clamp(s_.r + grow - s_.rf, 0.0, std::min(ai, bi));
  const double qx = x - (ai - ri), qy = y - (bi - ri);
  const double d2 =
      (std::hypot(std::max(qx, 0.0), std::max(qy, 0.0)) + std::min(std::max(qx, qy), 0.0) - ri) *
      cos_;
  const double fz = (s_.rf - s_.depth) - z;  // > 0 below the inner floor
  const double inner =
      std::hypot(std::max(d2, 0.0), std::max(fz, 0.0)) + std::min(std::max(d2, fz), 0.0);
  return inner - s_.rf;
}

bool PocketTool::Interval(const Vec3& o, const Vec3& d, double t_max, double* t0,
                          double* t1) const {
  double lo, hi;
  if (!ClipToBox(box_, o, d, t_max, &lo, &hi)) return false;
  auto f = [&](double t) { return Phi(o + t * d); };
  // The tool is convex: Phi along the ray is unimodal; golden-section search for its minimum.
  const double g = 0.5 * (std::sqrt(5.0) - 1);
  double a = lo, b = hi, c = b - g * (b - a), e = a + g * (b - a);
  double fc = f(c), fe = f(e);
  for (int it = 0; it < 200 && b - a > 1e-9; ++it) {
    if (fc < fe) {
      b = e, e = c, fe = fc, c = b - g * (b - a), fc = f(c);
    } else {
      a = c, c = e, fc = fe, e = a + g * (b - a), fe = f(e);
    }
    if (std::min(fc, fe) < 0) break;  // inside found: the roots lie on either side
  }
  const double tm = fc < fe ? c : e;
  if (!(f(tm) < 0)) return false;
  auto root = [&](double in, double out) {  // f(in) < 0 <= f(out)
    for (int it = 0; it < 100 && std::abs(out - in) > 1e-10; ++it) {
      const double m = 0.5 * (in + out);
      (f(m) < 0 ? in : out) = m;
    }
    return 0.5 * (in + out);
  };
  *t0 = f(lo) < 0 ? lo : root(tm, lo);
  *t1 = f(hi) < 0 ? hi : root(tm, hi);
  return *t1 > *t0;
}

Vec3 PocketTool::Normal(const Vec3& p) const {
  const double e = 1e-5;
  Vec3 g;
  for (int a = 0; a < 3; ++a) {
    Vec3 dp = Vec3::Zero();
    dp[a] = e;
    g[a] = Phi(p + dp) - Phi(p - dp);
  }
  return g.norm() > 0 ? Vec3(g.normalized()) : s_.w;
}

Aabb PocketTool::Bounds(const Aabb& clip) const { return Intersection(box_, clip); }

ColumnSolid ToolSolidInMesh(const spatial::RayCaster& rc, const Tool& tool, const Vec3& axis,
                            int n) {
  const Vec3 ax = axis.normalized();
  const Vec3 e1 = ax.unitOrthogonal(), e2 = ax.cross(e1);
  Aabb part = ComputeAabb(rc.mesh().vertices);
  part.min -= Vec3::Constant(1);
  part.max += Vec3::Constant(1);
  const Aabb tb = tool.Bounds(part);
  if (tb.empty()) return {};
  double u0 = 1e300, u1 = -1e300, v0 = 1e300, v1 = -1e300, s0 = 1e300, s1 = -1e300;
  for (int k = 0; k < 8; ++k) {
    const Vec3 c((k & 1) ? tb.max.x() : tb.min.x(), (k & 2) ? tb.max.y() : tb.min.y(),
                 (k & 4) ? tb.max.z() : tb.min.z());
    u0 = std::min(u0, c.dot(e1)), u1 = std::max(u1, c.dot(e1));
    v0 = std::min(v0, c.dot(e2)), v1 = std::max(v1, c.dot(e2));
    const Vec3 m((k & 1) ? part.max.x() : part.min.x(), (k & 2) ? part.max.y() : part.min.y(),
                 (k & 4) ? part.max.z() : part.min.z());
    s0 = std::min(s0, m.dot(ax)), s1 = std::max(s1, m.dot(ax));
  }
  const double hu = (u1 - u0) / n, hv = (v1 - v0) / n, length = s1 - s0 + 2;
  ColumnRows rows(n);
  tbb::parallel_for(0, n, [&](int i) {
    double acc = 0;
    auto sample = [&](const Vec3& p) {
      rows.surface[i].push_back({p, hu * hv / std::max(0.05, std::abs(tool.Normal(p).dot(ax)))});
    };
    for (int j = 0; j < n; ++j) {
      // From outside the part's box, so the crossings' parity alone gives the solid.
      const Vec3 o = (u0 + (i + 0.5) * hu) * e1 + (v0 + (j + 0.5) * hv) * e2 + (s0 - 1) * ax;
      double t0, t1;
      if (!tool.Interval(o, ax, length, &t0, &t1)) continue;
      const auto hits = rc.AllHits(o, ax, length);
      bool inside = false;
      double prev = 0;
      for (const auto& h : hits) {
        if (inside) {
          const double a = std::max(prev, t0), b = std::min(h.t, t1);
          if (b > a) {
            rows.runs[i].push_back({j, a, b});
            if (t0 > prev) sample(o + a * ax);  // the column enters the solid's part in the tool
            if (t1 < h.t) sample(o + b * ax);
          }
          acc += std::max(0.0, b - a);
        }
        inside = !inside;
        prev = h.t;
      }
    }
    rows.length[i] = acc;
  });
  return std::move(rows).Assemble(hu * hv);
}

ColumnSolid ColumnRows::Assemble(double cell_area) && {
  ColumnSolid out;
  for (double l : length) out.volume_mm3 += l;
  out.volume_mm3 *= cell_area;
  out.pieces_mm3 = ColumnPieces(runs, cell_area);
  for (auto& row : surface) out.surface.insert(out.surface.end(), row.begin(), row.end());
  return out;
}

double ToolVolumeInMesh(const spatial::RayCaster& rc, const Tool& tool, const Vec3& axis, int n) {
  return ToolSolidInMesh(rc, tool, axis, n).volume_mm3;
}

std::vector<double> ColumnPieces(const std::vector<std::vector<ColumnRun>>& rows,
                                 double cell_area) {
  std::vector<size_t> first(rows.size() + 1, 0);
  for (size_t i = 0; i < rows.size(); ++i) first[i + 1] = first[i] + rows[i].size();
  UnionFind<size_t> sets(first.back());
  // Joins the runs of column-sorted ranges a (global index base ia) and b (ib) that overlap.
  auto join = [&](const ColumnRun* a, size_t na, size_t ia, const ColumnRun* b, size_t nb,
                  size_t ib) {
    for (size_t x = 0; x < na; ++x) {
      for (size_t y = 0; y < nb; ++y) {
        if (a[x].t0 < b[y].t1 && b[y].t0 < a[x].t1) sets.Union(ia + x, ib + y);
      }
    }
  };
  // Each row as groups of one column's runs: (column, begin, end).
  auto groups = [](const std::vector<ColumnRun>& row) {
    std::vector<std::array<size_t, 3>> g;
    for (size_t k = 0; k < row.size(); ++k) {
      if (g.empty() || row[g.back()[1]].j != row[k].j) g.push_back({size_t(row[k].j), k, k});
      g.back()[2] = k + 1;
    }
    return g;
  };
  std::vector<std::array<size_t, 3>> prev;
  for (size_t i = 0; i < rows.size(); ++i) {
    const auto cur = groups(rows[i]);
    const ColumnRun* r = rows[i].data();
    for (size_t k = 1; k < cur.size(); ++k) {  // along the row
      if (cur[k][0] != cur[k - 1][0] + 1) continue;
      join(r + cur[k - 1][1], cur[k - 1][2] - cur[k - 1][1], first[i] + cur[k - 1][1],
           r + cur[k][1], cur[k][2] - cur[k][1], first[i] + cur[k][1]);
    }
    if (i > 0) {  // across to the previous row, the same column
      const ColumnRun* q = rows[i - 1].data();
      for (size_t a = 0, b = 0; a < cur.size() && b < prev.size();) {
        if (cur[a][0] < prev[b][0]) {
          ++a;
        } else if (prev[b][0] < cur[a][0]) {
          ++b;
        } else {
          join(r + cur[a][1], cur[a][2] - cur[a][1], first[i] + cur[a][1], q + prev[b][1],
               prev[b][2] - prev[b][1], first[i - 1] + prev[b][1]);
          ++a, ++b;
        }
      }
    }
    prev = cur;
  }
  std::vector<double> volume(first.back(), 0);
  for (size_t i = 0; i < rows.size(); ++i) {
    for (size_t k = 0; k < rows[i].size(); ++k) {
      volume[sets.Find(first[i] + k)] += (rows[i][k].t1 - rows[i][k].t0) * cell_area;
    }
  }
  std::vector<double> pieces;
  for (size_t x = 0; x < volume.size(); ++x) {
    if (sets.IsRoot(x)) pieces.push_back(volume[x]);
  }
  std::sort(pieces.rbegin(), pieces.rend());
  return pieces;
}

}  // namespace deltavol::synth
