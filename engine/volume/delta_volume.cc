#include "volume/delta_volume.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_reduce.h>

#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <functional>
#include <unordered_map>

#include "mesh/analysis.h"
#include "mesh/topology.h"
#include "spatial/ray_caster.h"

namespace deltavol::volume {
namespace {

struct Plane {
  Vec3 point, normal;
  bool ok = false;
};

// Least-squares plane through points (normal: smallest singular vector).
Plane FitPlane(const std::vector<Vec3>& pts) {
  Plane p;
  if (pts.size() < 3) return p;
  p.point = Vec3::Zero();
  for (const Vec3& q : pts) p.point += q;
  p.point /= static_cast<double>(pts.size());
  Eigen::Matrix3d C = Eigen::Matrix3d::Zero();
  for (const Vec3& q : pts) C += (q - p.point) * (q - p.point).transpose();
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(C, Eigen::ComputeFullU);
  if (svd.singularValues()(1) <= 1e-12 * svd.singularValues()(0)) return p;  // collinear
  p.normal = svd.matrixU().col(2);
  p.ok = true;
  return p;
}

// Fig. 14 for boundary node b: N_nb = the internal node of b's elements that moved most; the
// nodes of N_nb's elements other than N_nb give an initial plane (original positions) and an
// offset plane (offset positions); b is projected onto their intersection line. Returns false
// (b unchanged) when the planes are nearly parallel or the move would exceed half the local edge.
bool FlattenNode(int32_t b, const TriangleMesh& m0, const offset::OffsetResult& off,
                 const mesh::MeshTopology& topo, Vec3* moved) {
  int32_t nb = -1;
  for (int32_t f : topo.vertex_faces.row(b)) {
    for (int k = 0; k < 3; ++k) {
      const int32_t v = m0.faces[f][k];
      if (off.boundary[v]) continue;
      if (nb < 0 || std::abs(off.offsets[v]) > std::abs(off.offsets[nb]) ||
          (std::abs(off.offsets[v]) == std::abs(off.offsets[nb]) && v < nb)) {
        nb = v;
      }
    }
  }
  if (nb < 0) return false;
  std::vector<int32_t> ring;
  for (int32_t f : topo.vertex_faces.row(nb)) {
    for (int k = 0; k < 3; ++k) {
      const int32_t v = m0.faces[f][k];
      if (v != nb && std::find(ring.begin(), ring.end(), v) == ring.end()) ring.push_back(v);
    }
  }
  std::vector<Vec3> initial, shifted;
  for (int32_t v : ring) {
    initial.push_back(m0.vertices[v]);
    shifted.push_back(off.positions[v]);
  }
  const Plane p0 = FitPlane(initial), p1 = FitPlane(shifted);
  if (!p0.ok || !p1.ok) return false;
  const Vec3 dir = p0.normal.cross(p1.normal);
  const double s = dir.norm();
  if (s < std::sin(M_PI / 180.0)) return false;  // parallel within 1 degree: nothing to flatten
  // A point on both planes: solve for x = a n0 + c n1 with n_i . x = n_i . p_i.
  const double d0 = p0.normal.dot(p0.point), d1 = p1.normal.dot(p1.point);
  const double c01 = p0.normal.dot(p1.normal);
  const double det = 1 - c01 * c01;
  const Vec3 on_line = ((d0 - c01 * d1) / det) * p0.normal + ((d1 - c01 * d0) / det) * p1.normal;
  const Vec3 u = dir / s;
  const Vec3& x = m0.vertices[b];
  const Vec3 target = on_line + (x - on_line).dot(u) * u;
  double edge = 0;
  int n = 0;
  for (int32_t f : topo.vertex_faces.row(b)) {
    for (int k = 0; k < 3; ++k) {
      if (m0.faces[f][k] != b) {
        edge += (m0.vertices[m0.faces[f][k]] - x).norm();
        ++n;
      }
    }
  }
  if (n == 0 || (target - x).norm() > 0.5 * edge / n) return false;
  *moved = target;
  return true;
}

// The shell of the part of the segment where the damaged surface lies below the CAD surface:
// the offsets o(x), linear over each element, are cut at their zero level (clipping each element
// to o <= 0, Sutherland-Hodgman against one linear function), so a dent's rim that crosses an
// element is followed exactly instead of being spread over the element. Top: the clipped CAD
// surface (positions `top`); bottom: its nodes moved by o along their direction, reversed;
// nodes with o = 0 (cut points, boundary nodes) are shared by both, closing the shell.
template <typename OffsetFn, typename DirFn>
void ClipAtSurface(const TriangleMesh& m0, const std::vector<Vec3>& top, OffsetFn offset, DirFn dir,
                   DeltaVolume* dv) {
  const size_t nv = m0.vertices.size();
  std::vector<int32_t> top_id(nv, -1), bottom_id(nv, -1);
  std::unordered_map<uint64_t, int32_t> cut;  // edge (lo, hi) -> shared cut vertex
  std::vector<Vec3>& out = dv->shell.vertices;
  std::vector<Tri> top_faces, bottom_faces;
  auto node = [&](int32_t v) {
    if (top_id[v] < 0) {
      top_id[v] = static_cast<int32_t>(out.size());
      out.push_back(top[v]);
      const double o = offset(v);
      if (o < 0) {
        bottom_id[v] = static_cast<int32_t>(out.size());
        out.push_back(m0.vertices[v] + o * dir(v));
        dv->max_depth_mm = std::max(dv->max_depth_mm, -o);
      } else {
        bottom_id[v] = top_id[v];
      }
    }
  };
  auto cut_point = [&](int32_t a, int32_t b) {
    const uint64_t key = (static_cast<uint64_t>(std::min(a, b)) << 32) | std::max(a, b);
    auto [it, fresh] = cut.try_emplace(key, static_cast<int32_t>(out.size()));
    if (fresh) {
      const double oa = offset(a), ob = offset(b);
      const double t = oa / (oa - ob);  // o(a + t (b - a)) = 0
      out.push_back(top[a] + t * (top[b] - top[a]));
    }
    return it->second;
  };
  double area = 0;
  for (const Tri& f : m0.faces) {
    bool below = false;
    for (int32_t v : f) below |= offset(v) < 0;
    if (!below) continue;
    // Polygon (top ids, bottom ids) of the element where o <= 0.
    int32_t pt[4], pb[4];
    int n = 0;
    for (int k = 0; k < 3; ++k) {
      const int32_t a = f[k], b = f[(k + 1) % 3];
      const double oa = offset(a), ob = offset(b);
      if (oa <= 0) {
        node(a);
        pt[n] = top_id[a];
        pb[n++] = bottom_id[a];
      }
      if ((oa < 0 && ob > 0) || (oa > 0 && ob < 0)) {
        const int32_t c = cut_point(a, b);
        pt[n] = c;
        pb[n++] = c;
      }
    }
    for (int k = 1; k + 1 < n; ++k) {
      top_faces.emplace_back(pt[0], pt[k], pt[k + 1]);  // outward: the CAD orientation
      bottom_faces.emplace_back(pb[0], pb[k + 1], pb[k]);
      area += 0.5 * (out[pt[k]] - out[pt[0]]).cross(out[pt[k + 1]] - out[pt[0]]).norm();
    }
  }
  dv->shell.faces = std::move(top_faces);
  dv->shell.faces.insert(dv->shell.faces.end(), bottom_faces.begin(), bottom_faces.end());
  dv->area_mm2 = area;
}

}  // namespace

Vec3 VolumeCentroid(const TriangleMesh& shell) {
  if (shell.faces.empty()) return Vec3::Zero();
  // Tetrahedra against a vertex of the shell.
  const Vec3 o = shell.vertices[0];
  double vol6 = 0;
  Vec3 acc = Vec3::Zero();
  for (const Tri& f : shell.faces) {
    const Vec3 a = shell.vertices[f[0]] - o, b = shell.vertices[f[1]] - o,
               c = shell.vertices[f[2]] - o;
    const double v6 = a.dot(b.cross(c));
    vol6 += v6;
    acc += v6 * (a + b + c) / 4.0;
  }
  if (vol6 != 0) return o + acc / vol6;
  const Aabb box = ComputeAabb(shell.vertices);
  return 0.5 * (box.min + box.max);
}

DeltaVolume BuildDeltaVolume(const mesh::Submesh& segment, const offset::OffsetResult& off,
                             const VolumeSettings& settings) {
  const TriangleMesh& m0 = segment.mesh;
  const size_t nv = m0.vertices.size();
  const mesh::MeshTopology topo = mesh::BuildTopology(m0);
  DeltaVolume dv;

  // Top: the CAD surface, with flattened boundary nodes. Bottom: offset copies of internal nodes.
  std::vector<Vec3> top = m0.vertices;
  // With the cut at the surface the rim is followed inside the elements; moving boundary nodes
  // off the CAD surface as well can fold the clipped top, so Fig. 14 applies without the cut.
  if (settings.flatten_boundary && !settings.clip_at_surface) {
    for (size_t v = 0; v < nv; ++v) {
      if (!off.boundary[v]) continue;
      Vec3 moved;
      if (FlattenNode(static_cast<int32_t>(v), m0, off, topo, &moved)) {
        top[v] = moved;
        ++dv.flattened_nodes;
      }
    }
  }
  // A node's direction of offset (unit): recovered from its move (zero for unmoved nodes).
  auto dir = [&](size_t v) -> Vec3 {
    const double o = off.offsets[v];
    return o != 0 ? Vec3((off.positions[v] - m0.vertices[v]) / o) : Vec3::Zero();
  };
  auto offset = [&](size_t v) { return off.boundary[v] ? 0.0 : off.offsets[v]; };
  if (settings.clip_at_surface) {
    ClipAtSurface(m0, top, offset, dir, &dv);
  } else {
    // Every element; a node fitted above the CAD surface (noise near the rim) would put the
    // damaged surface through the CAD one: damage is missing material, so it stays on it.
    std::vector<int32_t> bottom_id(nv);
    dv.shell.vertices = top;
    for (size_t v = 0; v < nv; ++v) {
      const double o = std::min(offset(v), 0.0);
      if (off.boundary[v]) {
        bottom_id[v] = static_cast<int32_t>(v);  // shared with the top
      } else {
        bottom_id[v] = static_cast<int32_t>(dv.shell.vertices.size());
        dv.shell.vertices.push_back(m0.vertices[v] + o * dir(v));
      }
      dv.max_depth_mm = std::max(dv.max_depth_mm, -o);
    }
    dv.shell.faces = m0.faces;  // outward: the CAD orientation
    for (const Tri& f : m0.faces) {
      dv.shell.faces.emplace_back(bottom_id[f[0]], bottom_id[f[2]], bottom_id[f[1]]);
    }
    dv.area_mm2 = mesh::SurfaceArea(TriangleMesh{top, m0.faces});
  }

  dv.volume_mm3 = mesh::SignedVolume(dv.shell);
  dv.mean_depth_mm = dv.area_mm2 > 0 ? dv.volume_mm3 / dv.area_mm2 : 0;
  if (dv.shell.faces.empty()) return dv;  // nothing below the CAD surface
  dv.bbox = ComputeAabb(dv.shell.vertices);
  dv.centroid = VolumeCentroid(dv.shell);
  dv.closed = mesh::IsWatertight(dv.shell);
  if (settings.check_self_intersections) dv.self_intersections = CountSelfIntersections(dv.shell);
  return dv;
}

uint64_t CountSelfIntersections(const TriangleMesh& shell) {
  auto caster = spatial::RayCaster::Build(shell);
  if (!caster.ok()) return 0;
  const mesh::MeshTopology topo = mesh::BuildTopology(shell);
  const double eps = 1e-9 * std::max(ComputeAabb(shell.vertices).diagonal(), 1e-12);
  // The edges in parallel (the count is a sum of integers: the same for any thread count).
  return tbb::parallel_reduce(
      tbb::blocked_range<size_t>(0, topo.edges.size(), 1024), uint64_t{0},
      [&](const tbb::blocked_range<size_t>& r, uint64_t crossings) {
        for (size_t k = r.begin(); k < r.end(); ++k) {
          const auto& e = topo.edges[k];
          const Vec3& a = shell.vertices[e[0]];
          const Vec3& b = shell.vertices[e[1]];
          const double len = (b - a).norm();
          if (!(len > 2 * eps)) continue;
          const Vec3 dir = (b - a) / len;
          for (const auto& hit : (*caster)->AllHits(a, b - a, len)) {
            // Hits at the edge's own end points (float ray parameters are good to ~1e-6 of the
            // coordinates) are contacts at a shared position, not crossings.
            const double end_eps = std::max(eps, 1e-4 * len);
            if (hit.t <= end_eps || hit.t >= len - end_eps) continue;
            const Tri& f = shell.faces[hit.face];
            // An edge in (or nearly in) the face's plane does not cross it: float ray tests of
            // coplanar neighbours on a flat CAD face report spurious hits.
            const Vec3 n = (shell.vertices[f[1]] - shell.vertices[f[0]])
                               .cross(shell.vertices[f[2]] - shell.vertices[f[0]]);
            if (std::abs(n.normalized().dot(dir)) < 1e-3) continue;
            // Contacts at a shared corner are not crossings, also where the corner is shared by
            // position only: a node left on the CAD surface (offset 0) sits where its top twin
            // is.
            bool touches = false;
            for (int32_t v : f) {
              const Vec3& p = shell.vertices[v];
              touches |= v == e[0] || v == e[1] || (p - a).norm() <= eps || (p - b).norm() <= eps;
            }
            if (!touches) ++crossings;
          }
        }
        return crossings;
      },
      std::plus<uint64_t>());
}

}  // namespace deltavol::volume
