#include "synth/synth.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <functional>
#include <memory>
#include <random>
#include <span>
#include <utility>

#include "common/json_writer.h"
#include "mesh/analysis.h"
#include "mesh/refine.h"
#include "mesh/topology.h"
#include "spatial/point_kdtree.h"
#include "spatial/ray_caster.h"

namespace deltavol::synth {
namespace {

int SegmentsForChord(double radius, double chord, int at_least) {
  const double c = std::clamp(1 - chord / radius, -1.0, 1.0);
  const int n = static_cast<int>(std::ceil(M_PI / std::acos(c)));
  return std::max({n, at_least, 8});
}

int Divisions(double length, double max_edge) {
  return max_edge > 0 ? std::max(1, static_cast<int>(std::ceil(length / max_edge))) : 1;
}

// Grid of quads between corner rows, two triangles each, outward given CCW corner order.
void AddGrid(TriangleMesh* m, const Vec3& o, const Vec3& u, const Vec3& v, int nu, int nv) {
  const int base = static_cast<int>(m->vertices.size());
  for (int j = 0; j <= nv; ++j) {
    for (int i = 0; i <= nu; ++i)
      m->vertices.push_back(o + u * (double(i) / nu) + v * (double(j) / nv));
  }
  auto id = [&](int i, int j) { return base + j * (nu + 1) + i; };
  for (int j = 0; j < nv; ++j) {
    for (int i = 0; i < nu; ++i) {
      m->faces.emplace_back(id(i, j), id(i + 1, j), id(i + 1, j + 1));
      m->faces.emplace_back(id(i, j), id(i + 1, j + 1), id(i, j + 1));
    }
  }
}

// Box [0,x]x[0,y]x[0,z]; faces as grids (soup of 6 grids, welded later by the reader).
TriangleMesh MakeBox(const Vec3& s, double max_edge) {
  TriangleMesh m;
  const Vec3 X(s.x(), 0, 0), Y(0, s.y(), 0), Z(0, 0, s.z()), O(0, 0, 0);
  const int nx = Divisions(s.x(), max_edge), ny = Divisions(s.y(), max_edge),
            nz = Divisions(s.z(), max_edge);
  AddGrid(&m, O, Y, X, ny, nx);  // z = 0, normal -z
  AddGrid(&m, Z, X, Y, nx, ny);  // z = top, +z
  AddGrid(&m, O, X, Z, nx, nz);  // y = 0, -y
  AddGrid(&m, Y, Z, X, nz, nx);  // y = top, +y
  AddGrid(&m, O, Z, Y, nz, ny);  // x = 0, -x
  AddGrid(&m, X, Y, Z, ny, nz);  // x = top, +x
  return m;
}

// Indexed UV sphere centred at the origin.
TriangleMesh MakeSphere(double r, double chord, double max_edge) {
  const int n =
      SegmentsForChord(r, chord, max_edge > 0 ? int(std::ceil(2 * M_PI * r / max_edge)) : 0);
  const int rings = std::max(4, n / 2);
  TriangleMesh m;
  m.vertices.emplace_back(0, 0, r);
  for (int i = 1; i < rings; ++i) {
    const double th = M_PI * i / rings;
    for (int j = 0; j < n; ++j) {
      const double ph = 2 * M_PI * j / n;
      m.vertices.emplace_back(r * std::sin(th) * std::cos(ph), r * std::sin(th) * std::sin(ph),
                              r * std::cos(th));
    }
  }
  m.vertices.emplace_back(0, 0, -r);
  const int south = static_cast<int>(m.vertices.size()) - 1;
  auto id = [&](int i, int j) { return 1 + (i - 1) * n + (j % n); };
  for (int j = 0; j < n; ++j) m.faces.emplace_back(0, id(1, j), id(1, j + 1));
  for (int i = 1; i + 1 < rings; ++i) {
    for (int j = 0; j < n; ++j) {
      m.faces.emplace_back(id(i, j), id(i + 1, j), id(i + 1, j + 1));
      m.faces.emplace_back(id(i, j), id(i + 1, j + 1), id(i, j + 1));
    }
  }
  for (int j = 0; j < n; ++j) m.faces.emplace_back(south, id(rings - 1, j + 1), id(rings - 1, j));
  return m;
}

// Closed cylinder of radius r from z = 0 to h.
TriangleMesh MakeCylinder(double r, double h, double chord, double max_edge) {
  const int n =
      SegmentsForChord(r, chord, max_edge > 0 ? int(std::ceil(2 * M_PI * r / max_edge)) : 0);
  const int nz = Divisions(h, max_edge), nr = Divisions(r, max_edge);
  TriangleMesh m;
  // Side rings k = 0..nz; cap rings c = 1..nr-1 inside each cap; centres.
  auto ring = [&](double z, double rad) {
    const int base = static_cast<int>(m.vertices.size());
    for (int j = 0; j < n; ++j) {
      const double a = 2 * M_PI * j / n;
      m.vertices.emplace_back(rad * std::cos(a), rad * std::sin(a), z);
    }
    return base;
  };
  std::vector<int> side(nz + 1);
  for (int k = 0; k <= nz; ++k) side[k] = ring(h * k / nz, r);
  auto at = [&](int base, int j) { return base + (j % n); };
  for (int k = 0; k < nz; ++k) {
    for (int j = 0; j < n; ++j) {
      m.faces.emplace_back(at(side[k], j), at(side[k], j + 1), at(side[k + 1], j + 1));
      m.faces.emplace_back(at(side[k], j), at(side[k + 1], j + 1), at(side[k + 1], j));
    }
  }
  for (int cap = 0; cap < 2; ++cap) {
    const double z = cap == 0 ? 0 : h;
    std::vector<int> rings_ids = {side[cap == 0 ? 0 : nz]};
    for (int c = nr - 1; c >= 1; --c) rings_ids.push_back(ring(z, r * c / nr));
    const int centre = static_cast<int>(m.vertices.size());
    m.vertices.emplace_back(0, 0, z);
    auto tri = [&](int a, int b, int c) {
      if (cap == 0)
        m.faces.emplace_back(a, c, b);  // bottom faces -z
      else
        m.faces.emplace_back(a, b, c);
    };
    for (size_t q = 0; q + 1 < rings_ids.size(); ++q) {
      for (int j = 0; j < n; ++j) {
        tri(at(rings_ids[q], j), at(rings_ids[q], j + 1), at(rings_ids[q + 1], j + 1));
        tri(at(rings_ids[q], j), at(rings_ids[q + 1], j + 1), at(rings_ids[q + 1], j));
      }
    }
    for (int j = 0; j < n; ++j) tri(at(rings_ids.back(), j), at(rings_ids.back(), j + 1), centre);
  }
  return m;
}

// Tube from z = 0 to h: outer radius ro, bore ri; side walls and end annuli as separate grids of
// long triangles (CAD-like; welded later by the reader).
TriangleMesh MakeTube(double ro, double ri, double h, double chord, double max_edge) {
  const int n =
      SegmentsForChord(ro, chord, max_edge > 0 ? int(std::ceil(2 * M_PI * ro / max_edge)) : 0);
  const int nz = Divisions(h, max_edge), nr = Divisions(ro - ri, max_edge);
  TriangleMesh m;
  auto point = [&](double rad, int j, double z) {
    const double a = 2 * M_PI * j / n;
    return Vec3(rad * std::cos(a), rad * std::sin(a), z);
  };
  // A band of quads (j around, k across) between f(j, k); flip: reverse the winding.
  auto band = [&](int across, const std::function<Vec3(int, int)>& f, bool flip) {
    const int base = static_cast<int>(m.vertices.size());
    for (int k = 0; k <= across; ++k) {
      for (int j = 0; j < n; ++j) m.vertices.push_back(f(j, k));
    }
    auto id = [&](int j, int k) { return base + k * n + (j % n); };
    for (int k = 0; k < across; ++k) {
      for (int j = 0; j < n; ++j) {
        const int a = id(j, k), b = id(j + 1, k), c = id(j + 1, k + 1), d = id(j, k + 1);
        if (flip) {
          m.faces.emplace_back(a, c, b), m.faces.emplace_back(a, d, c);
        } else {
          m.faces.emplace_back(a, b, c), m.faces.emplace_back(a, c, d);
        }
      }
    }
  };
  band(
      nz, [&](int j, int k) { return point(ro, j, h * k / nz); }, false);  // outer, outwards
  band(
      nz, [&](int j, int k) { return point(ri, j, h * k / nz); }, true);  // bore, inwards
  band(
      nr, [&](int j, int k) { return point(ri + (ro - ri) * k / nr, j, h); }, true);  // +z
  band(
      nr, [&](int j, int k) { return point(ri + (ro - ri) * k / nr, j, 0.0); }, false);  // -z
  return m;
}

// Box [0,x]x[0,y]x[0,z] whose top front edge (y = 0, z = z) is a fillet of radius f (axis
// along x, centre (y, z) = (f, z - f)): the profile in (y, z), convex, extruded along x; the end
// caps are fans from the profile's centre (long triangles, as CAD exports them). Indexed; long
// edges are refined by the caller when max_edge > 0.
TriangleMesh MakeFilletBox(const Vec3& s, double f, double chord, double max_edge) {
  std::vector<Eigen::Vector2d> prof;  // counter-clockwise seen from +x
  auto line = [&](const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
    const int n = Divisions((b - a).norm(), max_edge);
    for (int i = 0; i < n; ++i) prof.push_back(a + (b - a) * (double(i) / n));
  };
  const double Y = s.y(), Z = s.z();
  line({0, 0}, {Y, 0});
  line({Y, 0}, {Y, Z});
  line({Y, Z}, {f, Z});
  const int arc = std::max(
      2,
      SegmentsForChord(f, chord, max_edge > 0 ? int(std::ceil(0.5 * M_PI * f / max_edge)) * 4 : 0) /
          4);
  for (int i = 0; i < arc; ++i) {  // from (f, Z) at 90 degrees to (0, Z - f) at 180
    const double a = M_PI / 2 * (1 + double(i) / arc);
    prof.emplace_back(f + f * std::cos(a), Z - f + f * std::sin(a));
  }
  line({0, Z - f}, {0, 0});
  const int np = static_cast<int>(prof.size()), nx = Divisions(s.x(), max_edge);
  TriangleMesh m;
  for (int k = 0; k <= nx; ++k) {
    for (const auto& q : prof) m.vertices.emplace_back(s.x() * k / nx, q.x(), q.y());
  }
  auto id = [&](int k, int j) { return k * np + (j % np); };
  for (int k = 0; k < nx; ++k) {
    for (int j = 0; j < np; ++j) {  // outward: the profile runs counter-clockwise in (y, z)
      m.faces.emplace_back(id(k, j), id(k + 1, j + 1), id(k + 1, j));
      m.faces.emplace_back(id(k, j), id(k, j + 1), id(k + 1, j + 1));
    }
  }
  Eigen::Vector2d c(0, 0);
  for (const auto& q : prof) c += q / np;
  for (int cap = 0; cap < 2; ++cap) {
    const int centre = static_cast<int>(m.vertices.size());
    m.vertices.emplace_back(cap == 0 ? 0.0 : s.x(), c.x(), c.y());
    for (int j = 0; j < np; ++j) {
      if (cap == 0)
        m.faces.emplace_back(centre, id(0, j + 1), id(0, j));  // faces -x
      else
        m.faces.emplace_back(centre, id(nx, j), id(nx, j + 1));
    }
  }
  return m;
}

// Area of the intersection of two disks of radii a, b whose centres are d apart.
double DiskIntersection(double a, double b, double d) {
  if (a <= 0 || b <= 0 || d >= a + b) return 0;
  if (d <= std::abs(a - b)) return M_PI * std::min(a, b) * std::min(a, b);
  const double x = (d * d + a * a - b * b) / (2 * d * a), y = (d * d + b * b - a * a) / (2 * d * b);
  return a * a * std::acos(std::clamp(x, -1.0, 1.0)) + b * b * std::acos(std::clamp(y, -1.0, 1.0)) -
         0.5 * std::sqrt(std::max(0.0, (-d + a + b) * (d + a - b) * (d - a + b) * (d + a + b)));
}

// Volume of ball (c, R) inside the cylinder x^2 + y^2 <= rc^2 (no caps reached): Simpson over z
// of the exact disk-disk intersection area.
double BallInCylinder(const Vec3& c, double R, double rc) {
  const int n = 20000;  // even
  const double z0 = c.z() - R, dz = 2 * R / n, dc = std::hypot(c.x(), c.y());
  double sum = 0;
  for (int i = 0; i <= n; ++i) {
    const double z = z0 + i * dz;
    const double rho = std::sqrt(std::max(0.0, R * R - (z - c.z()) * (z - c.z())));
    const double w = (i == 0 || i == n) ? 1 : (i % 2 ? 4 : 2);
    sum += w * DiskIntersection(rho, rc, dc);
  }
  return sum * dz / 3;
}

// Lens: ball (R) whose centre is d from the centre of a sphere (rp).
double BallInSphere(double R, double rp, double d) {
  if (d >= R + rp) return 0;
  return M_PI * (rp + R - d) * (rp + R - d) *
         (d * d + 2 * d * R - 3 * R * R + 2 * d * rp + 6 * R * rp - 3 * rp * rp) / (12 * d);
}

// Ball ∩ solid(ref) by columns along `axis` (midpoint rule, N x N over the disk): its volume
// and connected pieces.
ColumnSolid BallInMesh(const spatial::RayCaster& rc, const Vec3& c, double R, const Vec3& axis,
                       int N) {
  const Vec3 n = axis.normalized();
  const Vec3 e1 = n.unitOrthogonal(), e2 = n.cross(e1);
  const double h = 2 * R / N;
  const Aabb box = ComputeAabb(rc.mesh().vertices);
  const double reach = (c - 0.5 * (box.min + box.max)).norm() + box.diagonal();
  ColumnRows rows(N);
  tbb::parallel_for(0, N, [&](int i) {
    double acc = 0;
    for (int j = 0; j < N; ++j) {
      const double u = -R + (i + 0.5) * h, v = -R + (j + 0.5) * h;
      const double w2 = R * R - u * u - v * v;
      if (w2 <= 0) continue;
      const double w = std::sqrt(w2);
      // Ray along +n through the column from outside the part's bounding box, so the solid's
      // intervals follow from the crossings' parity alone (a ray cast backwards from inside
      // the part miscounted where it left through a CAD edge: docs/accuracy.md).
      const double start = -R - 1.0 - reach;
      const Vec3 o = c + u * e1 + v * e2 + start * n;
      const auto hits = rc.AllHits(o, n, 2 * (R + 1.0 + reach));
      bool inside = false;
      double prev = 0;
      double len = 0;
      const double lo = -start - w, hi = -start + w;  // ball interval in ray parameter
      auto add = [&](double a, double b) {
        const double s = std::max(a, lo), e = std::min(b, hi);
        if (e > s) {
          len += e - s;
          rows.runs[i].push_back({j, s, e});
          // Where the ball bounds the run: its surface inside the part (cosine w / R).
          const double area = h * h / std::max(0.05, w / R);
          if (lo > a) rows.surface[i].push_back({o + s * n, area});
          if (hi < b) rows.surface[i].push_back({o + e * n, area});
        }
      };
      for (const auto& hit : hits) {
        if (inside) add(prev, hit.t);
        inside = !inside;
        prev = hit.t;
      }
      if (inside) add(prev, 2 * (R + 1.0 + reach));
      acc += len;
    }
    rows.length[i] = acc;
  });
  return std::move(rows).Assemble(h * h);
}

struct Ball {
  Vec3 c;
  double r;
};

// Pieces of removed material that count as regions: at least this share of their tool's removed
// volume (smaller ones are slivers of a column or two where the tool grazes the surface).
constexpr double kPieceShare = 0.01;

std::vector<double> CountedPieces(const ColumnSolid& removed) {
  std::vector<double> out;
  for (double v : removed.pieces_mm3) {
    if (v >= kPieceShare * removed.volume_mm3) out.push_back(v);
  }
  return out;
}

// Each damage's surface (the tool's surface inside the part) and the part of it that no scan
// hit on a damaged surface lies within `radius` of: what no station saw (a hit on intact
// surface nearby does not count: a thin skin left over a cavity is not its floor). `hits`: the
// scan's hits on removed tools, no outliers, CAD frame. Frees the samples.
void SeenSurface(std::span<const Vec3> hits, double radius, SynthCase* c) {
  const spatial::PointKdTree tree(hits);
  auto measure = [&](std::vector<SurfaceSample>* samples, double* surface, double* unseen) {
    const auto [all, hidden] = tbb::parallel_deterministic_reduce(  // the same sums every run
        tbb::blocked_range<size_t>(0, samples->size(), 4096), std::pair<double, double>(0, 0),
        [&](const tbb::blocked_range<size_t>& r, std::pair<double, double> acc) {
          for (size_t k = r.begin(); k != r.end(); ++k) {
            const SurfaceSample& x = (*samples)[k];
            acc.first += x.area_mm2;
            if (tree.CountWithin(x.p, radius, 1) == 0) acc.second += x.area_mm2;
          }
          return acc;
        },
        [](std::pair<double, double> a, std::pair<double, double> b) {
          return std::pair<double, double>(a.first + b.first, a.second + b.second);
        });
    *surface = all, *unseen = hidden;
    std::vector<SurfaceSample>().swap(*samples);
  };
  for (Dent& d : c->dents) measure(&d.surface, &d.surface_mm2, &d.unseen_surface_mm2);
  for (Pocket& p : c->pockets) measure(&p.surface, &p.surface_mm2, &p.unseen_surface_mm2);
}

// The caller's part, checked closed, scaled so that its largest box extent is `size` and moved
// so that its box starts at the origin.
StatusOr<TriangleMesh> ScaledPart(const TriangleMesh& m, double size) {
  if (m.faces.empty()) return InvalidArgumentError("synth: --part mesh needs a mesh (--mesh FILE)");
  for (const Vec3& v : m.vertices) {
    if (!v.allFinite())
      return InvalidArgumentError("synth: the part mesh has non-finite coordinates");
  }
  const mesh::MeshTopology topo = mesh::BuildTopology(m);
  if (!mesh::IsWatertight(topo)) {
    return InvalidArgumentError("synth: the part mesh is not closed and consistently oriented (" +
                                mesh::WatertightDefects(topo) + "): the truth needs an inside");
  }
  if (const auto [a, b] = mesh::OverlappingShells(m, topo); a >= 0) {
    return InvalidArgumentError("synth: the part mesh has overlapping shells (components " +
                                std::to_string(a) + " and " + std::to_string(b) +
                                "): the truth needs one inside");
  }
  const Aabb box = ComputeAabb(m.vertices);
  const double ext = box.extent().maxCoeff();
  if (!(ext > 0)) return InvalidArgumentError("synth: the part mesh is flat");
  TriangleMesh out = m;
  for (Vec3& v : out.vertices) v = (v - box.min) * (size / ext);
  if (mesh::SignedVolume(out) < 0) {  // inside out: outward faces for the scan's normals
    for (Tri& t : out.faces) std::swap(t[1], t[2]);
  }
  return out;
}

// First surface point of solid(ref) minus the removed tools plus the added ones along the ray,
// with its outward normal. `tools`: removed (dents, pockets) then added (bumps) from index
// `first_bump` on.
bool FirstHit(const spatial::RayCaster& rc, const std::vector<const Tool*>& tools,
              size_t first_bump, const Vec3& o, const Vec3& d, Vec3* p, Vec3* normal,
              int* surface) {
  const auto hits = rc.AllHits(o, d);
  if (hits.empty()) return false;
  struct Event {
    double t;
    int kind;  // -1 mesh crossing, k >= 0 tool k boundary
    int face;
  };
  std::vector<Event> ev;
  for (const auto& h : hits) ev.push_back({h.t, -1, h.face});
  const double t_max = hits.back().t + 1;
  std::vector<uint8_t> in_tool(tools.size(), 0);
  for (size_t k = 0; k < tools.size(); ++k) {
    double t0, t1;
    if (!tools[k]->Interval(o, d, t_max, &t0, &t1)) continue;
    if (t0 > 0)
      ev.push_back({t0, int(k), -1});
    else
      in_tool[k] = 1;
    ev.push_back({t1, int(k), -1});
  }
  std::sort(ev.begin(), ev.end(), [](const Event& a, const Event& b) { return a.t < b.t; });
  bool in_ref = false;
  auto solid = [&] {
    for (size_t k = first_bump; k < tools.size(); ++k) {
      if (in_tool[k]) return true;
    }
    if (!in_ref) return false;
    for (size_t k = 0; k < first_bump; ++k) {
      if (in_tool[k]) return false;
    }
    return true;
  };
  const TriangleMesh& m = rc.mesh();
  for (const Event& e : ev) {
    if (e.kind < 0)
      in_ref = !in_ref;
    else
      in_tool[e.kind] = !in_tool[e.kind];
    if (!solid()) continue;
    *p = o + e.t * d;
    *surface = e.kind;
    if (e.kind < 0) {
      const Tri& t = m.faces[e.face];
      *normal = (m.vertices[t[1]] - m.vertices[t[0]])
                    .cross(m.vertices[t[2]] - m.vertices[t[0]])
                    .normalized();
    } else if (static_cast<size_t>(e.kind) < first_bump) {
      *normal = -tools[e.kind]->Normal(*p);  // the removed tool's wall faces into it
    } else {
      *normal = tools[e.kind]->Normal(*p);
    }
    return true;
  }
  return false;
}

// The dents or bumps of a case as a JSON array; sums their two volumes.
void WriteBalls(JsonWriter& w, const char* key, const char* depth_key,
                const std::vector<Dent>& balls, double* total, double* total_ref) {
  w.Key(key);
  w.BeginArray();
  for (const Dent& d : balls) {
    w.BeginObject();
    w.DoubleArray("ball_center", d.center.data(), 3);
    w.DoubleArray("surface_normal", d.normal.data(), 3);
    w.Field("ball_radius_mm", d.radius);
    w.Field(depth_key, d.depth);
    w.Field("volume_mm3", d.volume_mm3);
    w.Field("volume_vs_ref_mm3", d.volume_vs_ref_mm3);
    if (!d.pieces_mm3.empty()) {  // dents (bumps add material)
      w.DoubleArray("pieces_mm3", d.pieces_mm3.data(), d.pieces_mm3.size());
      w.Field("surface_mm2", d.surface_mm2);
      w.Field("unseen_surface_mm2", d.unseen_surface_mm2);
    }
    w.EndObject();
    *total += d.volume_mm3;
    *total_ref += d.volume_vs_ref_mm3;
  }
  w.EndArray();
}

}  // namespace

StatusOr<double> BallVolumeInMesh(const TriangleMesh& ref, const Vec3& centre, double radius,
                                  const Vec3& axis, int n) {
  if (!(radius > 0) || n < 1 || !(axis.norm() > 0)) {
    return InvalidArgumentError("ball volume: radius, axis and n must be positive");
  }
  DELTAVOL_ASSIGN_OR_RETURN(auto caster, spatial::RayCaster::Build(ref));
  return BallInMesh(*caster, centre, radius, axis, n).volume_mm3;
}

StatusOr<Part> PartFromName(const std::string& name) {
  if (name == "sphere") return Part::kSphere;
  if (name == "cylinder") return Part::kCylinder;
  if (name == "box") return Part::kBox;
  if (name == "tube") return Part::kTube;
  if (name == "plate") return Part::kPlate;
  if (name == "fillet") return Part::kFillet;
  if (name == "mesh") return Part::kMesh;
  return InvalidArgumentError("unknown part '" + name +
                              "' (expected sphere, cylinder, box, tube, plate, fillet or mesh)");
}

const char* PartName(Part p) {
  switch (p) {
    case Part::kSphere:
      return "sphere";
    case Part::kCylinder:
      return "cylinder";
    case Part::kBox:
      return "box";
    case Part::kTube:
      return "tube";
    case Part::kPlate:
      return "plate";
    case Part::kFillet:
      return "fillet";
    case Part::kMesh:
      return "mesh";
  }
  return "?";
}

namespace {

// One synthetic case, generated in steps that draw from one random stream in a fixed order:
// the part, the pockets (or notches), the dents, the bumps, the missing patches, the scan, the
// outliers and the pose.
struct Generator {
  explicit Generator(const SynthSettings& settings)
      : s(settings), ball(s.damage == Damage::kBall), S(s.size_mm), rng(s.seed) {}

  // The pocket (or notch) in its own frame, from the settings, and half the damage's extent on
  // the surface (its footprint stays on one face).
  Status Shape() {
    shape.depth = s.dent_depth_mm;
    shape.draft_deg = s.draft_deg;
    shape.rf = s.floor_radius_mm;
    if (s.damage == Damage::kNotch) {
      shape.a = s.notch_width_mm / 2, shape.b = s.wall_mm / 2 + 3, shape.r = 0;
      if (s.part != Part::kTube) return InvalidArgumentError("synth: a notch needs --part tube");
    } else if (s.pocket_round) {
      shape.a = shape.b = shape.r = s.pocket_length_mm / 2;
    } else {
      shape.a = s.pocket_length_mm / 2, shape.b = s.pocket_width_mm / 2;
      shape.r = std::min({s.corner_radius_mm, shape.a, shape.b});
    }
    if (!ball && (!(shape.a > shape.rf && shape.b > shape.rf) || !(shape.r >= 0) ||
                  !(s.draft_deg >= 0 && s.draft_deg < 30) || !(s.floor_radius_mm >= 0) ||
                  !(s.floor_radius_mm < shape.depth))) {
      return InvalidArgumentError(
          "synth: a pocket needs sizes above its floor radius, a floor "
          "radius below its depth and a draft in [0, 30) degrees");
    }
    foot =
        ball
            ? std::sqrt(s.dent_radius_mm * s.dent_radius_mm -
                        (s.dent_radius_mm - s.dent_depth_mm) * (s.dent_radius_mm - s.dent_depth_mm))
            : std::max(shape.a, shape.b) + shape.depth * std::tan(s.draft_deg * M_PI / 180);
    return OkStatus();
  }

  // The part, and a sampler of damage sites (point, outward normal) where the damage stays on
  // one face: parts of revolution.
  Status RoundPart() {
    switch (s.part) {
      case Part::kSphere: {
        const double r = S / 2;
        out.ref = MakeSphere(r, s.chord_mm, s.max_edge_mm);
        out.true_volume_mm3 = 4.0 / 3.0 * M_PI * r * r * r;
        site = [&, r] {
          const double z = 2 * u(rng) - 1, a = 2 * M_PI * u(rng);
          const Vec3 n(std::sqrt(1 - z * z) * std::cos(a), std::sqrt(1 - z * z) * std::sin(a), z);
          return std::make_pair(Vec3(r * n), n);
        };
        break;
      }
      case Part::kCylinder: {
        const double r = S / 2, h = 1.25 * S;
        if (2 * foot + 2 >= h) return InvalidArgumentError("synth: dent larger than the cylinder");
        out.ref = MakeCylinder(r, h, s.chord_mm, s.max_edge_mm);
        out.true_volume_mm3 = M_PI * r * r * h;
        site = [&, r, h] {
          const double a = 2 * M_PI * u(rng), z = foot + 1 + u(rng) * (h - 2 * foot - 2);
          const Vec3 n(std::cos(a), std::sin(a), 0);
          return std::make_pair(Vec3(r * n.x(), r * n.y(), z), n);
        };
        break;
      }
      case Part::kTube: {
        const double ro = S / 2, ri = S / 2 - s.wall_mm, h = 0.5 * S;
        if (!(ri > 1))
          return InvalidArgumentError("synth: the tube's wall is thicker than its radius");
        out.ref = MakeTube(ro, ri, h, s.chord_mm, s.max_edge_mm);
        out.true_volume_mm3 = M_PI * (ro * ro - ri * ri) * h;
        site = [&, ro, ri, h] {
          const double a = 2 * M_PI * u(rng);
          const Vec3 radial(std::cos(a), std::sin(a), 0);
          if (ball) {  // on the outer side
            const double z = foot + 1 + u(rng) * std::max(0.0, h - 2 * foot - 2);
            return std::make_pair(Vec3(ro * radial.x(), ro * radial.y(), z), radial);
          }
          // On the end face: through the wall (notch), beside the bore, or mid-wall.
          const double rho = s.damage == Damage::kNotch ? 0.5 * (ro + ri)
                             : s.near_bore              ? ri + 0.5 + shape.b
                                                        : 0.5 * (ro + ri);
          return std::make_pair(Vec3(rho * radial.x(), rho * radial.y(), h), Vec3(0, 0, 1));
        };
        break;
      }
      default:
        break;
    }
    return OkStatus();
  }

  // ... flat-faced parts and meshes.
  Status FlatPart() {
    switch (s.part) {
      case Part::kPlate: {
        const Vec3 size(S, 0.6 * S, s.thickness_mm);
        if (2 * foot + 2 >= size.y())
          return InvalidArgumentError("synth: damage larger than the plate");
        out.ref = MakeBox(size, s.max_edge_mm);
        out.true_volume_mm3 = size.prod();
        site = [&, size] {
          const double x = foot + 1 + u(rng) * (size.x() - 2 * foot - 2);
          const double y = foot + 1 + u(rng) * (size.y() - 2 * foot - 2);
          return std::make_pair(Vec3(x, y, size.z()), Vec3(0, 0, 1));
        };
        break;
      }
      case Part::kFillet: {
        const Vec3 size(S, 0.8 * S, 0.6 * S);
        const double f = s.fillet_mm;
        if (!(f > 0 && f < size.z() && f < size.y())) {
          return InvalidArgumentError(
              "synth: the fillet radius must be > 0 and below the box's sides");
        }
        if (2 * foot + 2 >= size.x())
          return InvalidArgumentError("synth: dent larger than the box");
        out.ref = MakeFilletBox(size, f, s.chord_mm, s.max_edge_mm);
        if (s.max_edge_mm > 0) {
          DELTAVOL_ASSIGN_OR_RETURN(out.ref, mesh::RefineLongEdges(out.ref, s.max_edge_mm));
        }
        out.true_volume_mm3 = size.x() * (size.y() * size.z() - (1 - M_PI / 4) * f * f);
        site = [&, size, f] {  // on the fillet, 10-80 degrees from the top face
          const double x = foot + 1 + u(rng) * (size.x() - 2 * foot - 2);
          const double a = M_PI / 2 + (10 + 70 * u(rng)) * M_PI / 180;
          const Vec3 n(0, std::cos(a), std::sin(a));
          return std::make_pair(Vec3(Vec3(x, f, size.z() - f) + f * n), n);
        };
        break;
      }
      case Part::kMesh:
        return MeshPart();
      case Part::kBox: {
        const Vec3 size(S, 0.8 * S, 0.6 * S);
        if (2 * foot + 2 >= size.y())
          return InvalidArgumentError("synth: dent larger than the box face");
        out.ref = MakeBox(size, s.max_edge_mm);
        out.true_volume_mm3 = size.prod();
        site = [&, size] {  // the top face, or its front edge (y = 0, z = top)
          const double x = foot + 1 + u(rng) * (size.x() - 2 * foot - 2);
          if (s.dent_on_edge) {
            return std::make_pair(Vec3(x, 0, size.z()), Vec3(0, -1, 1).normalized());
          }
          const double y = foot + 1 + u(rng) * (size.y() - 2 * foot - 2);
          return std::make_pair(Vec3(x, y, size.z()), Vec3(0, 0, 1));
        };
        break;
      }
      default:
        break;
    }
    return OkStatus();
  }

  // A mesh part scaled to the size; damage sites uniform on its surface, with the face's normal.
  Status MeshPart() {
    DELTAVOL_ASSIGN_OR_RETURN(out.ref, ScaledPart(s.mesh, S));
    out.true_volume_mm3 = mesh::SignedVolume(out.ref);
    std::vector<double> cum;  // face areas, cumulative
    double acc = 0;
    for (const Tri& t : out.ref.faces) {
      const Vec3 &a = out.ref.vertices[t[0]], &b = out.ref.vertices[t[1]],
                 &c = out.ref.vertices[t[2]];
      cum.push_back(acc += 0.5 * (b - a).cross(c - a).norm());
    }
    site = [&, cum = std::move(cum)] {  // uniform on the surface, the face's normal
      const size_t f = std::min<size_t>(
          std::upper_bound(cum.begin(), cum.end(), u(rng) * cum.back()) - cum.begin(),
          cum.size() - 1);
      const Tri& t = out.ref.faces[f];
      const Vec3 &a = out.ref.vertices[t[0]], &b = out.ref.vertices[t[1]],
                 &c = out.ref.vertices[t[2]];
      double x = u(rng), y = u(rng);
      if (x + y > 1) x = 1 - x, y = 1 - y;
      return std::make_pair(Vec3(a + x * (b - a) + y * (c - a)),
                            Vec3((b - a).cross(c - a).normalized()));
    };
    return OkStatus();
  }

  // Pockets and notches, separated so that their footprints do not touch.
  Status PlacePockets() {
    Aabb part_box = ComputeAabb(out.ref.vertices);
    part_box.min -= Vec3::Constant(1);
    part_box.max += Vec3::Constant(1);
    for (int k = 0, tries = 0; !ball && k < s.dents; ++tries) {
      if (tries > 10000)
        return InvalidArgumentError("synth: cannot place that many separate pockets");
      const auto [p, n] = site();
      bool far = true;
      for (const Pocket& q : out.pockets) far &= (q.shape.o - p).norm() > 2 * foot + 1;
      if (!far) continue;
      Pocket pk;
      pk.kind = s.damage == Damage::kNotch ? "notch" : "pocket";
      pk.shape = shape;
      pk.shape.o = p;
      pk.shape.w = n;
      // The pocket's length along the part's axis (or x on a face looking up), or across the rim
      // for a tube's end face (its width then runs tangentially).
      if (s.part == Part::kTube && !ball) {
        pk.shape.v = Vec3(p.x(), p.y(), 0).normalized();
        pk.shape.u = n.cross(pk.shape.v);
      } else {
        const Vec3 pref = std::abs(n.z()) < 0.9 ? Vec3(0, 0, 1) : Vec3(1, 0, 0);
        pk.shape.u = (pref - pref.dot(n) * n).normalized();
        pk.shape.v = n.cross(pk.shape.u);
      }
      auto tool = std::make_unique<PocketTool>(pk.shape, part_box);
      // Columns oblique to every wall (a wall parallel to them makes the midpoint rule first
      // order).
      const Vec3 axis = (n + 0.31 * pk.shape.u + 0.17 * pk.shape.v).normalized();
      ColumnSolid removed = ToolSolidInMesh(*caster, *tool, axis, 800);
      pk.volume_vs_ref_mm3 = removed.volume_mm3;
      pk.pieces_mm3 = CountedPieces(removed);
      pk.surface = std::move(removed.surface);  // up to ~1M samples
      pk.volume_mm3 = pk.volume_vs_ref_mm3;     // the reference is exact on flat faces
      if ((s.part == Part::kBox || s.part == Part::kPlate) && s.draft_deg == 0 &&
          s.floor_radius_mm == 0) {
        pk.volume_mm3 = (4 * shape.a * shape.b - (4 - M_PI) * shape.r * shape.r) * shape.depth;
      }
      out.pockets.push_back(pk);
      tools.push_back(std::move(tool));
      ++k;
    }

    return OkStatus();
  }

  // Dents, separated so that their footprints do not touch.
  Status PlaceDents() {
    for (int k = 0, tries = 0; ball && k < s.dents; ++tries) {
      if (tries > 10000)
        return InvalidArgumentError("synth: cannot place that many separate dents");
      const auto [p, n] = site();
      bool far = true;
      for (const Dent& d : out.dents)
        far &= (d.center - d.normal * (d.radius - d.depth) - p).norm() > 2 * foot + 1;
      if (!far) continue;
      Dent d;
      d.radius = s.dent_radius_mm;
      d.depth = s.dent_depth_mm;
      d.normal = n;
      d.center = p + n * (d.radius - d.depth);
      ColumnSolid removed = BallInMesh(*caster, d.center, d.radius, n, 500);
      d.volume_vs_ref_mm3 = removed.volume_mm3;
      d.pieces_mm3 = CountedPieces(removed);
      d.surface = std::move(removed.surface);
      switch (s.part) {
        case Part::kSphere:
          d.volume_mm3 = BallInSphere(d.radius, S / 2, d.center.norm());
          break;
        case Part::kCylinder:
          d.volume_mm3 = BallInCylinder(d.center, d.radius, S / 2);
          break;
        case Part::kBox:
          // On a face: the spherical cap. Across an edge: the box mesh is exact, so the column
          // integration is the truth.
          d.volume_mm3 = s.dent_on_edge ? d.volume_vs_ref_mm3
                                        : M_PI * d.depth * d.depth * (3 * d.radius - d.depth) / 3;
          break;
        case Part::kTube:    // curved: the reference's tessellation is the truth used
        case Part::kFillet:  // the same
        case Part::kMesh:    // the mesh is the part
        case Part::kPlate:   // flat faces, exact mesh (a pit may reach the other face)
          d.volume_mm3 = d.volume_vs_ref_mm3;
          break;
      }
      out.dents.push_back(d);
      balls.push_back({d.center, d.radius});
      ++k;
    }

    return OkStatus();
  }

  // Bumps: balls centred below the surface so that they protrude bump_height_mm.
  Status PlaceBumps() {
    first_bump = balls.size();
    if (s.bumps > 0 && !(s.bump_height_mm > 0 && s.bump_height_mm < s.bump_radius_mm)) {
      return InvalidArgumentError("synth: need 0 < bump height < bump radius");
    }
    const double bump_foot =
        std::sqrt(s.bump_radius_mm * s.bump_radius_mm -
                  (s.bump_radius_mm - s.bump_height_mm) * (s.bump_radius_mm - s.bump_height_mm));
    for (int k = 0, tries = 0; k < s.bumps; ++tries) {
      if (tries > 10000)
        return InvalidArgumentError("synth: cannot place that many separate bumps");
      const auto [p, n] = site();
      bool far = true;
      for (const Ball& b : balls) far &= (b.c - p).norm() > b.r + bump_foot + 1;
      for (const Pocket& q : out.pockets) far &= (q.shape.o - p).norm() > foot + bump_foot + 1;
      if (!far) continue;
      Dent d;
      d.radius = s.bump_radius_mm;
      d.depth = s.bump_height_mm;
      d.normal = n;
      d.center = p - n * (d.radius - d.depth);
      const double whole = 4.0 / 3.0 * M_PI * d.radius * d.radius * d.radius;
      switch (s.part) {
        case Part::kSphere:
          d.volume_mm3 = whole - BallInSphere(d.radius, S / 2, d.center.norm());
          break;
        case Part::kCylinder:
          d.volume_mm3 = whole - BallInCylinder(d.center, d.radius, S / 2);
          break;
        case Part::kBox:
          d.volume_mm3 = M_PI * d.depth * d.depth * (3 * d.radius - d.depth) / 3;
          break;
        case Part::kTube:
        case Part::kFillet:
        case Part::kMesh:
        case Part::kPlate:
          d.volume_mm3 = -1;  // set below, from the reference
          break;
      }
      d.volume_vs_ref_mm3 = whole - BallInMesh(*caster, d.center, d.radius, n, 500).volume_mm3;
      if (d.volume_mm3 < 0) d.volume_mm3 = d.volume_vs_ref_mm3;
      out.bumps.push_back(d);
      balls.push_back({d.center, d.radius});
      ++k;
    }

    return OkStatus();
  }

  // Missing patches: spheres on the surface, away from the damage.
  void PlaceHoles() {
    for (int k = 0, tries = 0; k < s.missing_patches && tries < 1000; ++tries) {
      const auto [p, n] = site();
      bool far = true;
      for (const Ball& b : balls) far &= (b.c - p).norm() > b.r + 0.15 * S + 1;
      for (const Pocket& q : out.pockets) far &= (q.shape.o - p).norm() > foot + 0.15 * S + 1;
      if (!far) continue;
      holes.push_back({p, 0.1 * S});
      ++k;
    }
  }

  // Scanner stations on a sphere around the part (Fibonacci directions), rays on a grid: the
  // points (one list per station and row), and the surface the stations saw of the removed tools.
  std::vector<Vec3> Scan(const std::vector<const Tool*>& scan_tools, size_t first_added) {
    const Aabb box = ComputeAabb(out.ref.vertices);
    const Vec3 centre = 0.5 * (box.min + box.max);
    const double reach = 0.5 * box.diagonal() + 1;
    const double dist = 2.5 * box.diagonal();
    const int grid = static_cast<int>(std::ceil(2 * reach / s.spacing_mm));
    const double max_cos = std::cos(s.max_incidence_deg * M_PI / 180);
    std::vector<std::vector<Vec3>> per_row(static_cast<size_t>(s.stations) * grid);
    std::vector<std::vector<Vec3>> on_damage(per_row.size());  // the hits on a removed tool
    for (int st = 0; st < s.stations; ++st) {
      const double z = 1 - (st + 0.5) * 2.0 / s.stations, a = st * M_PI * (3 - std::sqrt(5.0));
      const Vec3 dir(std::sqrt(1 - z * z) * std::cos(a), std::sqrt(1 - z * z) * std::sin(a), z);
      const Vec3 eye = centre + dist * dir, fwd = -dir;
      const Vec3 e1 = fwd.unitOrthogonal(), e2 = fwd.cross(e1);
      tbb::parallel_for(0, grid, [&](int i) {
        std::mt19937 row_rng((s.noise_seed ? s.noise_seed : s.seed) * 7919u + st * 104729u + i);
        std::normal_distribution<double> noise(0, s.noise_mm);
        auto& row = per_row[static_cast<size_t>(st) * grid + i];
        for (int j = 0; j < grid; ++j) {
          const Vec3 target = centre + e1 * (-reach + (i + 0.5) * s.spacing_mm) +
                              e2 * (-reach + (j + 0.5) * s.spacing_mm);
          const Vec3 d = (target - eye).normalized();
          Vec3 p, n;
          int surface = -1;
          if (!FirstHit(*caster, scan_tools, first_added, eye, d, &p, &n, &surface)) continue;
          if (std::abs(n.dot(d)) < max_cos) continue;  // grazing: lost
          bool hidden = false;
          for (const Ball& h : holes) hidden |= (p - h.c).norm() < h.r;
          if (hidden) continue;
          row.push_back(p + noise(row_rng) * d);
          if (surface >= 0 && static_cast<size_t>(surface) < first_added) {
            on_damage[static_cast<size_t>(st) * grid + i].push_back(row.back());
          }
        }
      });
    }
    std::vector<Vec3> pts;
    for (const auto& row : per_row) pts.insert(pts.end(), row.begin(), row.end());
    {
      std::vector<Vec3> damage_hits;
      for (const auto& row : on_damage)
        damage_hits.insert(damage_hits.end(), row.begin(), row.end());
      SeenSurface(damage_hits, kUnseenFactor * s.spacing_mm, &out);
    }
    return pts;
  }

  // Outliers: uniform in the bounding box grown by 10 %; then a random rigid pose:
  // p_scan = R p + t.
  void OutliersAndPose(std::vector<Vec3> pts) {
    const Aabb box = ComputeAabb(out.ref.vertices);
    const uint64_t n_out = static_cast<uint64_t>(s.outlier_share * pts.size());
    const Vec3 lo = box.min - 0.1 * box.extent(), ext = 1.2 * box.extent();
    for (uint64_t k = 0; k < n_out; ++k)
      pts.push_back(lo + Vec3(u(rng), u(rng), u(rng)).cwiseProduct(ext));
    out.outliers_added = n_out;
    std::shuffle(pts.begin(), pts.end(), rng);

    // Random rigid pose: p_scan = R p + t.
    Vec3 axis(u(rng) - 0.5, u(rng) - 0.5, u(rng) - 0.5);
    axis = axis.norm() > 1e-9 ? axis.normalized() : Vec3(0, 0, 1);
    const double angle = s.max_angle_deg * M_PI / 180 * (0.5 + 0.5 * u(rng));
    Vec3 tdir(u(rng) - 0.5, u(rng) - 0.5, u(rng) - 0.5);
    tdir = tdir.norm() > 1e-9 ? tdir.normalized() : Vec3(1, 0, 0);
    const Eigen::Matrix3d R = Eigen::AngleAxisd(angle, axis).toRotationMatrix();
    const Vec3 t = tdir * s.max_translation_mm * (0.5 + 0.5 * u(rng));
    out.scan.points.resize(pts.size());
    for (size_t i = 0; i < pts.size(); ++i) out.scan.points[i] = R * pts[i] + t;
    out.T_mesh_scan.topLeftCorner<3, 3>() = R.transpose();
    out.T_mesh_scan.topRightCorner<3, 1>() = -R.transpose() * t;
  }

  const SynthSettings& s;
  const bool ball;
  const double S;
  std::mt19937 rng;
  std::uniform_real_distribution<double> u{0, 1};
  PocketShape shape;
  double foot = 0;
  SynthCase out;
  std::function<std::pair<Vec3, Vec3>()> site;
  std::unique_ptr<spatial::RayCaster> caster;
  std::vector<std::unique_ptr<Tool>> tools;
  std::vector<Ball> balls, holes;
  size_t first_bump = 0;
};

}  // namespace

StatusOr<SynthCase> Generate(const SynthSettings& s) {
  const bool ball = s.damage == Damage::kBall;
  if (!(s.size_mm > 0) || !(s.chord_mm > 0) || !(s.max_edge_mm >= 0) || s.dents < 0 ||
      !(s.dent_radius_mm > 0) || !(s.dent_depth_mm > 0) ||
      (ball && s.dent_depth_mm >= s.dent_radius_mm) || !(s.noise_mm >= 0) ||
      !(s.outlier_share >= 0 && s.outlier_share < 1) || s.stations < 1 || !(s.spacing_mm > 0) ||
      s.missing_patches < 0) {
    return InvalidArgumentError("synth: invalid settings (sizes > 0, 0 < depth < radius, ...)");
  }
  Generator g(s);
  DELTAVOL_RETURN_IF_ERROR(g.Shape());
  DELTAVOL_RETURN_IF_ERROR(g.RoundPart());
  DELTAVOL_RETURN_IF_ERROR(g.FlatPart());
  DELTAVOL_ASSIGN_OR_RETURN(g.caster, spatial::RayCaster::Build(g.out.ref));
  DELTAVOL_RETURN_IF_ERROR(g.PlacePockets());
  DELTAVOL_RETURN_IF_ERROR(g.PlaceDents());
  DELTAVOL_RETURN_IF_ERROR(g.PlaceBumps());
  g.PlaceHoles();
  // Every tool of the scan: pockets and dents (removed), then bumps (added).
  for (const Ball& b : g.balls) g.tools.push_back(std::make_unique<BallTool>(b.c, b.r));
  std::vector<const Tool*> scan_tools;
  for (const auto& t : g.tools) scan_tools.push_back(t.get());
  const size_t first_added = g.out.pockets.size() + g.first_bump;
  g.OutliersAndPose(g.Scan(scan_tools, first_added));
  return std::move(g.out);
}

std::string GroundTruthJson(const SynthSettings& s, const SynthCase& c) {
  JsonWriter w;
  w.BeginObject();
  w.Field("generator", "deltavol synth");
  w.Field("part", PartName(s.part));
  w.Field("seed", static_cast<uint64_t>(s.seed));
  w.Field("size_mm", s.size_mm);
  w.Field("chord_mm", s.chord_mm);
  w.Field("max_edge_mm", s.max_edge_mm);
  w.Field("noise_mm", s.noise_mm);
  w.Field("outlier_share", s.outlier_share);
  w.Field("stations", static_cast<int64_t>(s.stations));
  w.Field("spacing_mm", s.spacing_mm);
  w.Field("ref_triangles", static_cast<uint64_t>(c.ref.faces.size()));
  w.Field("ref_volume_mm3", mesh::SignedVolume(c.ref));
  w.Field("true_volume_mm3", c.true_volume_mm3);
  w.Field("scan_points", static_cast<uint64_t>(c.scan.points.size()));
  w.Field("outliers_added", c.outliers_added);
  int64_t pieces = 0;
  double unseen = 0;
  for (const Dent& d : c.dents) pieces += d.pieces_mm3.size(), unseen += d.unseen_surface_mm2;
  for (const Pocket& p : c.pockets) pieces += p.pieces_mm3.size(), unseen += p.unseen_surface_mm2;
  w.Field("regions", pieces);
  w.Field("unseen_surface_mm2", unseen);
  w.Field("unseen_radius_mm", kUnseenFactor * s.spacing_mm);
  double total = 0, total_ref = 0, excess = 0, excess_ref = 0;
  WriteBalls(w, "dents", "depth_mm", c.dents, &total, &total_ref);
  w.Key("pockets");
  w.BeginArray();
  for (const Pocket& p : c.pockets) {
    w.BeginObject();
    w.Field("kind", p.kind);
    w.DoubleArray("surface_point", p.shape.o.data(), 3);
    w.DoubleArray("surface_normal", p.shape.w.data(), 3);
    w.DoubleArray("length_direction", p.shape.u.data(), 3);
    w.Field("half_length_mm", p.shape.a);
    w.Field("half_width_mm", p.shape.b);
    w.Field("corner_radius_mm", p.shape.r);
    w.Field("depth_mm", p.shape.depth);
    w.Field("draft_deg", p.shape.draft_deg);
    w.Field("floor_radius_mm", p.shape.rf);
    w.Field("volume_mm3", p.volume_mm3);
    w.Field("volume_vs_ref_mm3", p.volume_vs_ref_mm3);
    w.DoubleArray("pieces_mm3", p.pieces_mm3.data(), p.pieces_mm3.size());
    w.Field("surface_mm2", p.surface_mm2);
    w.Field("unseen_surface_mm2", p.unseen_surface_mm2);
    w.EndObject();
    total += p.volume_mm3;
    total_ref += p.volume_vs_ref_mm3;
  }
  w.EndArray();
  w.Field("delta_volume_mm3", total);
  w.Field("delta_volume_vs_ref_mm3", total_ref);
  WriteBalls(w, "bumps", "height_mm", c.bumps, &excess, &excess_ref);
  w.Field("excess_regions", static_cast<int64_t>(c.bumps.size()));
  w.Field("excess_volume_mm3", excess);
  w.Field("excess_volume_vs_ref_mm3", excess_ref);
  const Eigen::Matrix<double, 4, 4, Eigen::RowMajor> T = c.T_mesh_scan;
  w.MatrixRows("T_mesh_scan", T.data(), 4, 4);
  w.Field("note", "scan = R * ref_frame + t; T_mesh_scan maps scan points back into the ref frame");
  w.EndObject();
  return w.str() + "\n";
}

}  // namespace deltavol::synth
