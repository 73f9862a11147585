#include "mesh/refine.h"

#include <algorithm>
#include <cmath>

#include "mesh/topology.h"
#include "mesh/weld.h"

namespace deltavol::mesh {

double MaxEdgeLength(const TriangleMesh& m) {
  double e = 0;
  for (const Tri& f : m.faces) {
    for (int k = 0; k < 3; ++k)
      e = std::max(e, (m.vertices[f[k]] - m.vertices[f[(k + 1) % 3]]).norm());
  }
  return e;
}

namespace {

bool Meets(const Aabb& a, const Aabb& b) {
  return (a.min.array() <= b.max.array()).all() && (b.min.array() <= a.max.array()).all();
}

// Whether the box of these corners meets one of `keep` (always, when keep is empty).
bool Kept(std::span<const Aabb> keep, std::initializer_list<Vec3> corners) {
  if (keep.empty()) return true;
  Aabb box;
  for (const Vec3& c : corners) box.Extend(c);
  for (const Aabb& k : keep) {
    if (Meets(box, k)) return true;
  }
  return false;
}

// Drops the faces that meet no box of `keep` (vertices stay until the end).
void DropOutside(std::span<const Aabb> keep, TriangleMesh* m) {
  if (keep.empty()) return;
  size_t w = 0;
  for (const Tri& f : m->faces) {
    if (Kept(keep, {m->vertices[f[0]], m->vertices[f[1]], m->vertices[f[2]]})) m->faces[w++] = f;
  }
  m->faces.resize(w);
}

// Removes the vertices no face uses (order kept).
void DropUnusedVertices(TriangleMesh* m) {
  std::vector<int32_t> id(m->vertices.size(), -1);
  for (const Tri& f : m->faces) {
    for (int k = 0; k < 3; ++k) id[f[k]] = 0;
  }
  int32_t n = 0;
  for (size_t v = 0; v < id.size(); ++v) {
    if (id[v] == 0) id[v] = n, m->vertices[n++] = m->vertices[v];
  }
  m->vertices.resize(n);
  for (Tri& f : m->faces) {
    for (int k = 0; k < 3; ++k) f[k] = id[f[k]];
  }
}

// One pass: every edge with split[e] gets its midpoint (appended after the existing vertices)
// and each face is re-triangulated by the number of its split edges (1: two triangles, 2:
// three, 3: four), so neighbours stay conforming and orientation is kept.
// *origin (optional): for each new face, the index of the face it came from.
void SplitMarkedEdges(const MeshTopology& topo, const std::vector<uint8_t>& split, TriangleMesh* m,
                      std::vector<int32_t>* origin = nullptr) {
  std::vector<int32_t> mid(topo.edges.size(), -1);
  for (size_t e = 0; e < topo.edges.size(); ++e) {
    if (!split[e]) continue;
    mid[e] = static_cast<int32_t>(m->vertices.size());
    m->vertices.push_back(0.5 * (m->vertices[topo.edges[e][0]] + m->vertices[topo.edges[e][1]]));
  }
  std::vector<Tri> faces;
  faces.reserve(m->faces.size() * 2);
  if (origin) origin->clear();
  for (size_t f = 0; f < m->faces.size(); ++f) {
    const Tri t = m->faces[f];
    int32_t s[3];  // midpoint of edge k = (t[k], t[k+1]), or -1
    int n = 0;
    for (int k = 0; k < 3; ++k) {
      s[k] = mid[topo.face_edges[f][k]];
      n += s[k] >= 0;
    }
    if (n == 0) {
      faces.push_back(t);
    } else if (n == 3) {
      faces.emplace_back(t[0], s[0], s[2]);
      faces.emplace_back(s[0], t[1], s[1]);
      faces.emplace_back(s[2], s[1], t[2]);
      faces.emplace_back(s[0], s[1], s[2]);
    } else if (n == 1) {
      const int k = s[0] >= 0 ? 0 : (s[1] >= 0 ? 1 : 2);  // split edge (t[k], t[k+1])
      faces.emplace_back(t[k], s[k], t[(k + 2) % 3]);
      faces.emplace_back(s[k], t[(k + 1) % 3], t[(k + 2) % 3]);
    } else {
      const int k = s[0] < 0 ? 0 : (s[1] < 0 ? 1 : 2);  // the unsplit edge (t[k], t[k+1])
      const int32_t a = t[k], b = t[(k + 1) % 3], c = t[(k + 2) % 3];
      const int32_t mbc = s[(k + 1) % 3], mca = s[(k + 2) % 3];
      faces.emplace_back(mbc, c, mca);
      // Quad a, b, mbc, mca: split along its shorter diagonal.
      if ((m->vertices[a] - m->vertices[mbc]).norm() <=
          (m->vertices[b] - m->vertices[mca]).norm()) {
        faces.emplace_back(a, b, mbc);
        faces.emplace_back(a, mbc, mca);
      } else {
        faces.emplace_back(a, b, mca);
        faces.emplace_back(b, mbc, mca);
      }
    }
    if (origin) origin->resize(faces.size(), static_cast<int32_t>(f));  // the faces of f
  }
  m->faces = std::move(faces);
}

Status TooManyFaces(size_t max_faces, double max_edge) {
  return ResourceExhaustedError("refine: more than " + std::to_string(max_faces) +
                                " triangles needed for edges of " + std::to_string(max_edge) +
                                " mm");
}

// 2^k: the number of pieces midpoint splits cut an edge of length `len` into.
int Halvings(double len, double max_edge) {
  int n = 1;
  while (len > max_edge && n < (1 << 20)) {
    len /= 2;
    n *= 2;
  }
  return n;
}

// Planar convex quads made of two triangles whose shared edge is the longest of both (the
// strips of a CAD tessellation) become a grid of n x m cells, when opposite sides take the same
// number of midpoint splits, each cell split along its shorter diagonal. Splitting the quad's
// long diagonal instead leaves its midpoints near the strip's sides: slivers that no flip
// removes. The grid's side points are the sides' midpoint splits, so neighbours refined by
// splits meet them (as separate vertices at the same places: weld afterwards).
// RESOURCE_EXHAUSTED before allocating if the grids alone would pass max_faces. With `keep`,
// only the cells that meet a box are made (rows that miss every box are skipped whole), and
// their points are created on first use.
// A strip quad: two coplanar faces f, g whose common edge is the longest of both, with its
// corners in the faces' winding (a, d, b, c).
struct StripQuad {
  int32_t f = -1, g = -1;
  int32_t q[4];
  Vec3 P[4];
};

// The quad of edge e, if it is one (not in `used`).
bool QuadOfEdge(const TriangleMesh& in, const MeshTopology& topo, size_t e,
                const std::vector<uint8_t>& used, StripQuad* quad) {
  constexpr double kCoplanar = 1e-9;
  auto longest = [&](int32_t f) {
    int best = 0;
    double bl = -1;
    for (int k = 0; k < 3; ++k) {
      const double l =
          (in.vertices[in.faces[f][k]] - in.vertices[in.faces[f][(k + 1) % 3]]).squaredNorm();
      if (l > bl) bl = l, best = k;
    }
    return topo.face_edges[f][best];
  };
  const auto row = topo.edge_faces.row(static_cast<int32_t>(e));
  if (row.size() != 2 || used[row[0]] || used[row[1]]) return false;
  const int32_t f = row[0], g = row[1];
  if (longest(f) != static_cast<int32_t>(e) || longest(g) != static_cast<int32_t>(e)) return false;
  int k = 0;
  while (k < 3 && !(topo.face_edges[f][k] == static_cast<int32_t>(e))) ++k;
  const int32_t a = in.faces[f][k], b = in.faces[f][(k + 1) % 3], c = in.faces[f][(k + 2) % 3];
  int32_t d = -1;
  for (int j = 0; j < 3; ++j) {
    if (in.faces[g][j] != a && in.faces[g][j] != b) d = in.faces[g][j];
  }
  if (d < 0) return false;
  const Vec3 &A = in.vertices[a], &B = in.vertices[b], &C = in.vertices[c], &D = in.vertices[d];
  const Vec3 nf = (B - A).cross(C - A), ng = (A - B).cross(D - B);
  if (nf.norm() == 0 || ng.norm() == 0 || nf.normalized().dot(ng.normalized()) < 1 - kCoplanar) {
    return false;
  }
  *quad = {f, g, {a, d, b, c}, {A, D, B, C}};
  return true;
}

// The n x m grid of a quad into `out` (the cells `keep` keeps; two triangles each, split along
// the shorter diagonal), counting its faces in *planned.
Status GridQuad(const StripQuad& quad, int n, int m, double max_edge, size_t max_faces,
                std::span<const Aabb> keep, size_t* planned, TriangleMesh* out) {
  const int32_t* q = quad.q;
  const Vec3* P = quad.P;
  auto at = [&](int i, int j) -> Vec3 {
    const double u = static_cast<double>(i) / n, v = static_cast<double>(j) / m;
    return (1 - u) * (1 - v) * P[0] + u * (1 - v) * P[1] + u * v * P[2] + (1 - u) * v * P[3];
  };
  // The vertices of grid rows `lower_row` and lower_row + 1, made on first use (two rows at a
  // time, so memory follows a row, not the grid).
  std::vector<int32_t> lower(n + 1, -1), upper(n + 1, -1);
  int lower_row = -2;
  auto point = [&](int i, int j) {
    int32_t& x = (j == lower_row ? lower : upper)[i];
    if (x >= 0) return x;
    if ((i == 0 || i == n) && (j == 0 || j == m)) {
      x = q[i == 0 ? (j == 0 ? 0 : 3) : (j == 0 ? 1 : 2)];
    } else {
      x = static_cast<int32_t>(out->vertices.size());
      out->vertices.push_back(at(i, j));
    }
    return x;
  };
  for (int j = 0; j < m; ++j) {
    // A row's cells lie in the box of its four corners (a planar convex quad's row is one).
    if (!Kept(keep, {at(0, j), at(n, j), at(0, j + 1), at(n, j + 1)})) continue;
    if (lower_row == j - 1) {
      lower.swap(upper);
    } else {
      std::fill(lower.begin(), lower.end(), -1);
    }
    std::fill(upper.begin(), upper.end(), -1);
    lower_row = j;
    for (int i = 0; i < n; ++i) {
      if (!Kept(keep, {at(i, j), at(i + 1, j), at(i, j + 1), at(i + 1, j + 1)})) continue;
      if (!keep.empty() && (*planned += 2) > max_faces) return TooManyFaces(max_faces, max_edge);
      const int32_t q00 = point(i, j), q10 = point(i + 1, j);
      const int32_t q01 = point(i, j + 1), q11 = point(i + 1, j + 1);
      const std::vector<Vec3>& V = out->vertices;
      if ((V[q00] - V[q11]).norm() <= (V[q10] - V[q01]).norm()) {
        out->faces.emplace_back(q00, q10, q11);
        out->faces.emplace_back(q00, q11, q01);
      } else {
        out->faces.emplace_back(q00, q10, q01);
        out->faces.emplace_back(q10, q11, q01);
      }
    }
  }
  return OkStatus();
}

StatusOr<TriangleMesh> GridStrips(const TriangleMesh& in, double max_edge, size_t max_faces,
                                  std::span<const Aabb> keep) {
  const MeshTopology topo = BuildTopology(in);
  TriangleMesh out;
  out.vertices = in.vertices;
  std::vector<uint8_t> used(in.faces.size(), 0);
  size_t planned = 0;
  for (size_t e = 0; e < topo.edges.size(); ++e) {
    StripQuad quad;
    if (!QuadOfEdge(in, topo, e, used, &quad)) continue;
    const Vec3* P = quad.P;
    const int n = Halvings((P[1] - P[0]).norm(), max_edge);
    const int m = Halvings((P[3] - P[0]).norm(), max_edge);
    if (n != Halvings((P[2] - P[3]).norm(), max_edge) ||
        m != Halvings((P[2] - P[1]).norm(), max_edge) || n * m == 1) {
      continue;
    }
    // Without a crop every cell is made: refuse before allocating. With one, cells are counted
    // as they are made (and the cells looked at are bounded too).
    const size_t cells = static_cast<size_t>(n) * static_cast<size_t>(m);
    if (keep.empty() && (planned += 2 * cells) > max_faces)
      return TooManyFaces(max_faces, max_edge);
    if (!keep.empty() && cells > 64 * max_faces) return TooManyFaces(max_faces, max_edge);  // time
    DELTAVOL_RETURN_IF_ERROR(GridQuad(quad, n, m, max_edge, max_faces, keep, &planned, &out));
    used[quad.f] = used[quad.g] = 1;
  }
  for (size_t f = 0; f < in.faces.size(); ++f) {
    if (!used[f]) out.faces.push_back(in.faces[f]);
  }
  DropOutside(keep, &out);
  return out;
}

}  // namespace

StatusOr<TriangleMesh> RefineLongEdges(const TriangleMesh& in, double max_edge, size_t max_faces,
                                       std::span<const Aabb> keep) {
  if (!(max_edge > 0)) return InvalidArgumentError("refine: max_edge must be > 0");
  DELTAVOL_ASSIGN_OR_RETURN(TriangleMesh m, GridStrips(in, max_edge, max_faces, keep));
  const bool gridded = m.vertices.size() != in.vertices.size();
  for (int pass = 0; pass < 64; ++pass) {
    const MeshTopology topo = BuildTopology(m);
    std::vector<uint8_t> split(topo.edges.size(), 0);
    size_t splits = 0;
    for (size_t e = 0; e < topo.edges.size(); ++e) {
      const Vec3& a = m.vertices[topo.edges[e][0]];
      const Vec3& b = m.vertices[topo.edges[e][1]];
      split[e] = (a - b).norm() > max_edge;
      splits += split[e];
    }
    if (splits == 0) {
      if (!keep.empty()) DropUnusedVertices(&m);
      if (!gridded) return m;
      // Grid points and split midpoints on the same sides: one vertex each.
      WeldSettings ws;
      ws.relative_tolerance = 1e-9;
      DELTAVOL_ASSIGN_OR_RETURN(WeldResult w, WeldMesh(m, ws));
      return std::move(w.mesh);
    }
    SplitMarkedEdges(topo, split, &m);
    DropOutside(keep, &m);
    if (m.faces.size() > max_faces) {
      return TooManyFaces(max_faces, max_edge);
    }
  }
  if (!keep.empty()) DropUnusedVertices(&m);
  return m;
}

Submesh SplitPinchEdges(const Submesh& in, size_t* splits) {
  Submesh out = in;
  size_t total = 0;
  // A split's midpoint is internal, so one pass removes every pinch edge; a second pass is a
  // guard for meshes that are not manifold around the split edges.
  for (int pass = 0; pass < 2; ++pass) {
    const MeshTopology topo = BuildTopology(out.mesh);
    std::vector<uint8_t> split(topo.edges.size(), 0);
    size_t n = 0;
    for (size_t e = 0; e < topo.edges.size(); ++e) {
      split[e] = topo.edge_faces.row(static_cast<int32_t>(e)).size() == 2 &&
                 topo.boundary_vertex[topo.edges[e][0]] && topo.boundary_vertex[topo.edges[e][1]];
      n += split[e];
    }
    if (n == 0) break;
    std::vector<int32_t> origin;
    SplitMarkedEdges(topo, split, &out.mesh, &origin);
    out.parent_vertex.resize(out.mesh.vertices.size(), -1);
    std::vector<int32_t> parent(origin.size(), -1);
    for (size_t f = 0; f < origin.size(); ++f) {
      if (static_cast<size_t>(origin[f]) < out.parent_face.size()) {
        parent[f] = out.parent_face[origin[f]];
      }
    }
    out.parent_face = std::move(parent);
    total += n;
  }
  if (splits) *splits = total;
  return out;
}

}  // namespace deltavol::mesh
