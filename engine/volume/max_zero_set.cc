#include "volume/max_zero_set.h"

#include <tbb/parallel_for.h>
#include <tbb/parallel_sort.h>

#include <Eigen/Dense>
#include <algorithm>
#include <array>

#include "common/union_find.h"

namespace deltavol::volume {
namespace {

// The six tetrahedra of a cube: corner bits (x = 1, y = 2, z = 4) along the six axis orders.
constexpr int kTets[6][4] = {{0, 1, 3, 7}, {0, 1, 5, 7}, {0, 2, 3, 7},
                             {0, 2, 6, 7}, {0, 4, 5, 7}, {0, 4, 6, 7}};
constexpr uint64_t kEdgeKey = ~uint64_t{0};

struct Key {
  // edge (lo N + hi, kEdgeKey - field); face (n0 N + n1, n2), the crease point a = b = 0
  uint64_t a = 0, b = 0;
  bool operator<(const Key& o) const { return a != o.a ? a < o.a : b < o.b; }
  bool operator==(const Key& o) const { return a == o.a && b == o.b; }
};

struct Vertex {
  Key key;
  Vec3 p;
  double other = 0;  // the other field's value here (polygon clipping)
};

struct Face {
  std::array<Vertex, 3> v;
  int32_t comp;  // the component of the tetrahedron's inside nodes, -1 when it has none
  uint8_t on_a;
};

// The exact zero set of max(a, b) inside one tetrahedron, a and b linear in it: the zero set of
// a clipped to b < 0, and the zero set of b clipped to a < 0. Their edges on a face of the
// tetrahedron depend on that face's nodes alone, so neighbours agree and the surface is closed,
// also where the inside {a < 0, b < 0} is thinner than a cell and holds no node (a dent's rim,
// whose tip node-sign marching dropped: docs/accuracy.md).
class TetMarcher {
 public:
  TetMarcher(const NodeGrid& g, std::span<const float> a, std::span<const float> b)
      : a_(a), b_(b), n_(static_cast<uint64_t>(g.size())) {}

  void March(const int64_t id[4], const Vec3 pos[4], int32_t comp, std::vector<Face>* out) const {
    for (int field = 0; field < 2; ++field) Piece(id, pos, comp, field, out);
  }

 private:
  void Piece(const int64_t id[4], const Vec3 pos[4], int32_t comp, int field,
             std::vector<Face>* out) const {
    const std::span<const float> F = field == 0 ? a_ : b_, O = field == 0 ? b_ : a_;
    int neg[4], ps[4], nn = 0, np = 0;
    for (int k = 0; k < 4; ++k) (F[id[k]] < 0 ? neg[nn++] : ps[np++]) = k;
    if (nn == 0 || nn == 4) return;
    int en[4][2], m = 0;  // polygon vertex k on the tetrahedron's edge en[k] (neg, pos)
    auto add = [&](int i, int j) { en[m][0] = i, en[m][1] = j, ++m; };
    if (nn == 1) {
      add(neg[0], ps[0]), add(neg[0], ps[1]), add(neg[0], ps[2]);
    } else if (nn == 3) {
      add(neg[0], ps[0]), add(neg[1], ps[0]), add(neg[2], ps[0]);
    } else {
      add(neg[0], ps[0]), add(neg[0], ps[1]), add(neg[1], ps[1]), add(neg[1], ps[0]);
    }
    Vertex poly[4];
    for (int k = 0; k < m; ++k) {
      const int64_t i = id[en[k][0]], j = id[en[k][1]];
      const double t = static_cast<double>(F[i]) / (static_cast<double>(F[i]) - F[j]);
      poly[k] = {{std::min(i, j) * n_ + std::max(i, j), kEdgeKey - field},
                 pos[en[k][0]] + t * (pos[en[k][1]] - pos[en[k][0]]),
                 O[i] + t * (static_cast<double>(O[j]) - O[i])};
    }
    // Clip to the other field < 0 (Sutherland-Hodgman); a cut lies on the face holding both
    // polygon edges' tetrahedron edges.
    Vertex ring[8];
    int r = 0;
    for (int k = 0; k < m; ++k) {
      const int k2 = (k + 1) % m;
      const Vertex &cur = poly[k], &nxt = poly[k2];
      if (cur.other < 0) ring[r++] = cur;
      if ((cur.other < 0) == (nxt.other < 0)) continue;
      const double s = cur.other / (cur.other - nxt.other);
      int f[3], nf = 0;
      for (int q : {en[k][0], en[k][1], en[k2][0], en[k2][1]}) {
        if (std::find(f, f + nf, q) == f + nf) f[nf++] = q;
      }
      int64_t fid[3] = {id[f[0]], id[f[1]], id[f[2]]};
      std::sort(fid, fid + 3);
      ring[r++] = {{static_cast<uint64_t>(fid[0]) * n_ + static_cast<uint64_t>(fid[1]),
                    static_cast<uint64_t>(fid[2])},
                   cur.p + s * (nxt.p - cur.p),
                   0.0};
    }
    if (r < 3) return;
    const Vec3 inside = pos[neg[0]];  // on the negative side of F's plane
    for (int k = 1; k + 1 < r; ++k) {
      Face face{{ring[0], ring[k], ring[k + 1]}, comp, static_cast<uint8_t>(field == 0)};
      const Vec3 nrm = (face.v[1].p - face.v[0].p).cross(face.v[2].p - face.v[0].p);
      if (nrm.dot(face.v[0].p - inside) < 0) std::swap(face.v[1], face.v[2]);
      out->push_back(face);
    }
  }

  std::span<const float> a_, b_;
  uint64_t n_;
};

// The faces of the zero set of max(a, b) around {a < 0, b < 0}, one list per z slab of cells
// (marching tetrahedra, in parallel over the slabs), each with the component of its inside nodes.
std::vector<std::vector<Face>> MarchCells(const NodeGrid& g, std::span<const float> a,
                                          std::span<const float> b,
                                          std::span<const int32_t> component) {
  const TetMarcher marcher(g, a, b);
  const int slabs = std::max(1, g.n[2] - 1);
  std::vector<std::vector<Face>> faces(slabs);
  tbb::parallel_for(0, slabs, [&](int z) {
    if (z + 1 >= g.n[2]) return;
    for (int y = 0; y + 1 < g.n[1]; ++y) {
      for (int x = 0; x + 1 < g.n[0]; ++x) {
        int64_t id[8];
        bool a_neg = false, b_neg = false, out = false;
        for (int k = 0; k < 8; ++k) {
          id[k] = g.Index(x + (k & 1), y + (k >> 1 & 1), z + (k >> 2 & 1));
          a_neg |= a[id[k]] < 0;
          b_neg |= b[id[k]] < 0;
          out |= std::max(a[id[k]], b[id[k]]) >= 0;
        }
        if (!a_neg || !b_neg || !out) continue;  // no part of {a < 0, b < 0} has a boundary here
        for (const auto& tet : kTets) {
          int64_t tid[4];
          Vec3 tpos[4];
          int32_t comp = -1;
          for (int k = 0; k < 4; ++k) {
            const int c = tet[k];
            tid[k] = id[c];
            tpos[k] = g.Node(x + (c & 1), y + (c >> 1 & 1), z + (c >> 2 & 1));
            if (comp < 0 && std::max(a[tid[k]], b[tid[k]]) < 0) comp = component[tid[k]];
          }
          marcher.March(tid, tpos, comp, &faces[z]);
        }
      }
    }
  });
  return faces;
}

// The faces with their corners welded: one vertex per key, the first corner that names it (in
// slab order) gives its position, so the result does not depend on the thread count.
struct Welded {
  std::vector<const Face*> faces;
  std::vector<int64_t> vid_of_slot;  // per corner (face * 3 + corner)
  std::vector<uint64_t> first_slot;  // per vertex
  const Vec3& Position(int64_t v) const { return faces[first_slot[v] / 3]->v[first_slot[v] % 3].p; }
};

Welded WeldCorners(const std::vector<std::vector<Face>>& faces) {
  Welded w;
  std::vector<const Face*>& face_ptr = w.faces;
  std::vector<int64_t>& vid_of_slot = w.vid_of_slot;
  std::vector<uint64_t>& first_slot = w.first_slot;
  for (const auto& slab : faces) {
    for (const Face& f : slab) face_ptr.push_back(&f);
  }
  const size_t total = face_ptr.size();
  struct Corner {
    Key key;
    uint64_t slot;  // face * 3 + corner
  };
  std::vector<Corner> corners(3 * total);
  tbb::parallel_for(tbb::blocked_range<size_t>(0, total, 4096), [&](const auto& r) {
    for (size_t f = r.begin(); f < r.end(); ++f) {
      for (int j = 0; j < 3; ++j) corners[3 * f + j] = {face_ptr[f]->v[j].key, 3 * f + j};
    }
  });
  tbb::parallel_sort(corners.begin(), corners.end(), [](const Corner& x, const Corner& y) {
    return x.key == y.key ? x.slot < y.slot : x.key < y.key;
  });
  vid_of_slot.resize(3 * total);
  first_slot.reserve(total);
  for (size_t k = 0; k < corners.size(); ++k) {
    if (k == 0 || !(corners[k].key == corners[k - 1].key)) first_slot.push_back(corners[k].slot);
    vid_of_slot[corners[k].slot] = static_cast<int64_t>(first_slot.size()) - 1;
  }
  corners = {};
  return w;
}

// The welded faces as shells: pieces joined by shared vertices take the component of their
// inside nodes (pieces with none, thinner than a cell everywhere, are dropped; two components
// joined by such a piece become one, under the lower id).
std::vector<ZeroSetShell> Shells(Welded w, int components) {
  const std::vector<const Face*>& face_ptr = w.faces;
  std::vector<int64_t>& vid_of_slot = w.vid_of_slot;
  const std::vector<uint64_t>& first_slot = w.first_slot;
  const size_t total = face_ptr.size();
  const int64_t nv = static_cast<int64_t>(first_slot.size());
  auto position = [&](int64_t v) -> const Vec3& { return w.Position(v); };
  UnionFind<int64_t> sets(static_cast<size_t>(nv));
  std::vector<std::array<int64_t, 3>> tri;
  std::vector<const Face*> src;
  tri.reserve(total);
  src.reserve(total);
  for (size_t f = 0; f < total; ++f) {
    const std::array<int64_t, 3> t = {vid_of_slot[3 * f], vid_of_slot[3 * f + 1],
                                      vid_of_slot[3 * f + 2]};
    if (t[0] == t[1] || t[1] == t[2] || t[0] == t[2]) continue;
    sets.Union(t[0], t[1]);
    sets.Union(t[0], t[2]);
    tri.push_back(t);
    src.push_back(face_ptr[f]);
  }
  vid_of_slot = {};
  std::vector<int32_t> comp_of_root(nv, -1);
  for (size_t k = 0; k < tri.size(); ++k) {
    const int32_t c = src[k]->comp;
    if (c < 0) continue;
    int32_t& slot = comp_of_root[sets.Find(tri[k][0])];
    slot = slot < 0 ? c : std::min(slot, c);
  }
  std::vector<ZeroSetShell> out(components);
  std::vector<int64_t> local(nv, -1);
  for (size_t k = 0; k < tri.size(); ++k) {
    const int32_t c = comp_of_root[sets.Find(tri[k][0])];
    if (c < 0) continue;
    ZeroSetShell& s = out[c];
    Tri f;
    for (int j = 0; j < 3; ++j) {
      int64_t& l = local[tri[k][j]];
      if (l < 0) {
        l = static_cast<int64_t>(s.mesh.vertices.size());
        s.mesh.vertices.push_back(position(tri[k][j]));
      }
      f[j] = static_cast<int32_t>(l);
    }
    s.mesh.faces.push_back(f);
    s.face_on_a.push_back(src[k]->on_a);
  }
  return out;
}

}  // namespace

std::vector<ZeroSetShell> ExtractMaxZeroSet(const NodeGrid& g, std::span<const float> a,
                                            std::span<const float> b,
                                            std::span<const int32_t> component, int components) {
  const std::vector<std::vector<Face>> faces = MarchCells(g, a, b, component);
  return Shells(WeldCorners(faces), components);
}

}  // namespace deltavol::volume
