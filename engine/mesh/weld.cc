#include "mesh/weld.h"

#include <tbb/parallel_for.h>
#include <tbb/parallel_sort.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <numeric>
#include <unordered_map>

namespace deltavol::mesh {
namespace {

struct CellKey {
  int64_t x, y, z;
  bool operator==(const CellKey& o) const { return x == o.x && y == o.y && z == o.z; }
};

struct CellHash {
  size_t operator()(const CellKey& k) const {
    uint64_t h = static_cast<uint64_t>(k.x) * 0x9E3779B97F4A7C15ull;
    h ^= static_cast<uint64_t>(k.y) * 0xC2B2AE3D27D4EB4Full + (h << 6) + (h >> 2);
    h ^= static_cast<uint64_t>(k.z) * 0x165667B19E3779F9ull + (h << 6) + (h >> 2);
    return static_cast<size_t>(h);
  }
};

// canonical[i]: smallest index with bit-identical position to vertex i (parallel sort of the
// positions themselves, with their index: a sort through an index array reads them at random).
std::vector<int32_t> ExactDuplicates(const std::vector<Vec3>& v) {
  struct Entry {
    double x, y, z;
    int32_t i;
    bool operator<(const Entry& o) const {
      if (x != o.x) return x < o.x;
      if (y != o.y) return y < o.y;
      if (z != o.z) return z < o.z;
      return i < o.i;
    }
    bool SamePlace(const Entry& o) const { return x == o.x && y == o.y && z == o.z; }
  };
  std::vector<Entry> e(v.size());
  tbb::parallel_for(size_t(0), v.size(), [&](size_t i) {
    e[i] = {v[i].x(), v[i].y(), v[i].z(), static_cast<int32_t>(i)};
  });
  tbb::parallel_sort(e.begin(), e.end());
  std::vector<int32_t> canonical(v.size());
  for (size_t i = 0; i < e.size();) {
    size_t j = i;
    while (j < e.size() && e[j].SamePlace(e[i])) canonical[e[j++].i] = e[i].i;
    i = j;
  }
  return canonical;
}

// Merges positions within `tol` of an earlier representative, scanning in index order.
// Cells are 2*tol wide, so a point within tol of another lies in its own cell or in the
// neighbour on the near side along each axis: at most 8 cells to visit.
void ToleranceMerge(const std::vector<Vec3>& v, double tol, std::vector<int32_t>* rep) {
  const double cell = 2 * tol;
  const Aabb box = ComputeAabb(v);
  std::unordered_map<CellKey, int32_t, CellHash> head;  // cell -> first representative
  std::vector<int32_t> next(v.size(), -1);              // linked list of representatives
  head.reserve(v.size());
  const double tol2 = tol * tol;
  for (size_t i = 0; i < v.size(); ++i) {
    if ((*rep)[i] != static_cast<int32_t>(i)) continue;  // exact duplicate, already mapped
    const Vec3 q = (v[i] - box.min) / cell;
    const int64_t c[3] = {static_cast<int64_t>(std::floor(q.x())),
                          static_cast<int64_t>(std::floor(q.y())),
                          static_cast<int64_t>(std::floor(q.z()))};
    int64_t side[3];
    for (int k = 0; k < 3; ++k) side[k] = (q[k] - static_cast<double>(c[k])) < 0.5 ? -1 : 1;
    int32_t found = -1;
    for (int m = 0; m < 8 && found < 0; ++m) {
      const CellKey key{c[0] + ((m & 1) ? side[0] : 0), c[1] + ((m & 2) ? side[1] : 0),
                        c[2] + ((m & 4) ? side[2] : 0)};
      auto it = head.find(key);
      if (it == head.end()) continue;
      for (int32_t r = it->second; r >= 0; r = next[r]) {
        if ((v[r] - v[i]).squaredNorm() <= tol2 && (found < 0 || r < found)) found = r;
      }
    }
    if (found >= 0) {
      (*rep)[i] = found;
      continue;
    }
    auto [it, inserted] = head.try_emplace(CellKey{c[0], c[1], c[2]}, static_cast<int32_t>(i));
    if (!inserted) {
      next[i] = it->second;
      it->second = static_cast<int32_t>(i);
    }
  }
}

}  // namespace

StatusOr<WeldResult> WeldMesh(const TriangleMesh& input, const WeldSettings& settings) {
  if (!(settings.relative_tolerance >= 0)) {
    return InvalidArgumentError("weld relative_tolerance must be >= 0");
  }
  DELTAVOL_RETURN_IF_ERROR(ValidateMesh(input));
  WeldResult out;
  out.input_vertices = input.vertices.size();
  out.input_faces = input.faces.size();
  const double diag = ComputeAabb(input.vertices).diagonal();
  out.tolerance_mm = settings.relative_tolerance * diag;

  std::vector<int32_t> rep = ExactDuplicates(input.vertices);
  if (out.tolerance_mm > 0) ToleranceMerge(input.vertices, out.tolerance_mm, &rep);
  // Representatives map to themselves; resolve exact duplicates of merged points.
  for (size_t i = 0; i < rep.size(); ++i) rep[i] = rep[rep[i]];

  // Faces on representatives; drop degenerate and duplicate ones.
  std::vector<Tri> faces;
  faces.reserve(input.faces.size());
  for (const Tri& f : input.faces) {
    const Tri g(rep[f[0]], rep[f[1]], rep[f[2]]);
    if (g[0] == g[1] || g[1] == g[2] || g[0] == g[2]) {
      ++out.degenerate_faces_removed;
      continue;
    }
    faces.push_back(g);
  }
  // Duplicates: faces with the same sorted corners (sorted once, with the face id).
  std::vector<std::array<int32_t, 4>> keyed(faces.size());
  tbb::parallel_for(size_t(0), faces.size(), [&](size_t f) {
    std::array<int32_t, 3> k = {faces[f][0], faces[f][1], faces[f][2]};
    std::sort(k.begin(), k.end());
    keyed[f] = {k[0], k[1], k[2], static_cast<int32_t>(f)};
  });
  tbb::parallel_sort(keyed.begin(), keyed.end());
  std::vector<uint8_t> keep(faces.size(), 1);
  for (size_t i = 1; i < keyed.size(); ++i) {
    if (keyed[i][0] == keyed[i - 1][0] && keyed[i][1] == keyed[i - 1][1] &&
        keyed[i][2] == keyed[i - 1][2]) {
      keep[keyed[i][3]] = 0;
      ++out.duplicate_faces_removed;
    }
  }

  // Compact: new vertex ids in order of first use by a kept face's representative index.
  std::vector<int32_t> new_id(input.vertices.size(), -1);
  std::vector<uint8_t> used(input.vertices.size(), 0);
  for (size_t f = 0; f < faces.size(); ++f) {
    if (!keep[f]) continue;
    for (int k = 0; k < 3; ++k) used[faces[f][k]] = 1;
  }
  uint64_t reps = 0;
  for (size_t i = 0; i < rep.size(); ++i) {
    if (rep[i] != static_cast<int32_t>(i)) continue;
    ++reps;
    if (!used[i]) continue;
    new_id[i] = static_cast<int32_t>(out.mesh.vertices.size());
    out.mesh.vertices.push_back(input.vertices[i]);
    out.source_vertex.push_back(static_cast<int32_t>(i));
  }
  out.merged_vertices = out.input_vertices - reps;
  out.unreferenced_vertices = reps - out.mesh.vertices.size();
  out.mesh.faces.reserve(faces.size() - out.duplicate_faces_removed);
  const double area_eps = 1e-14 * diag * diag;
  for (size_t f = 0; f < faces.size(); ++f) {
    if (!keep[f]) continue;
    const Tri g(new_id[faces[f][0]], new_id[faces[f][1]], new_id[faces[f][2]]);
    const Vec3& a = out.mesh.vertices[g[0]];
    const double area2 = (out.mesh.vertices[g[1]] - a).cross(out.mesh.vertices[g[2]] - a).norm();
    if (area2 <= area_eps) ++out.zero_area_faces;
    out.mesh.faces.push_back(g);
  }
  return out;
}

}  // namespace deltavol::mesh
