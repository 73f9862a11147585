#include "volume/winding.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <numeric>
#include <vector>

namespace deltavol::volume {
namespace {

constexpr double kInv4Pi = 1.0 / (4.0 * 3.14159265358979323846);
constexpr size_t kLeaf = 8;

// An element of the surface: a scan point (tri < 0) or a clipped CAD piece, which counts
// negatively (w subtracts the CAD inside the box).
struct Element {
  Vec3 centre;
  Vec3 dipole;    // area x outward normal (negated for CAD pieces)
  double extent;  // how far the element reaches from its centre
  int32_t tri;    // index into the pieces, or -1
};

struct Node {
  Vec3 centre;
  Vec3 dipole;
  double radius;
  uint32_t begin, end;
  int32_t left = -1, right = -1;  // children, -1 for a leaf
};

// The part of triangle (a, b, c) inside the box, as a fan of triangles (Sutherland-Hodgman
// against the box's six planes), appended to *out with the triangle's orientation.
void ClipToBox(const Vec3& a, const Vec3& b, const Vec3& c, const Aabb& box,
               std::vector<std::array<Vec3, 3>>* out) {
  std::vector<Vec3> poly = {a, b, c}, next;
  for (int axis = 0; axis < 3 && !poly.empty(); ++axis) {
    for (int side = 0; side < 2 && !poly.empty(); ++side) {
      const double bound = side == 0 ? box.min[axis] : box.max[axis];
      const double sign = side == 0 ? 1.0 : -1.0;  // inside: sign * (p - bound) >= 0
      next.clear();
      for (size_t i = 0; i < poly.size(); ++i) {
        const Vec3& p = poly[i];
        const Vec3& q = poly[(i + 1) % poly.size()];
        const double dp = sign * (p[axis] - bound), dq = sign * (q[axis] - bound);
        if (dp >= 0) next.push_back(p);
        if ((dp >= 0) != (dq >= 0)) next.push_back(p + (q - p) * (dp / (dp - dq)));
      }
      poly.swap(next);
    }
  }
  for (size_t i = 1; i + 1 < poly.size(); ++i) {
    if ((poly[i] - poly[0]).cross(poly[i + 1] - poly[0]).squaredNorm() > 1e-24) {
      out->push_back({poly[0], poly[i], poly[i + 1]});
    }
  }
}

// Solid angle of a triangle seen from x over 4 pi: positive behind an outward-oriented face.
double TriangleWinding(const std::array<Vec3, 3>& t, const Vec3& x) {
  return SolidAngle(t[0], t[1], t[2], x) * kInv4Pi;
}

double DipoleWinding(const Vec3& centre, const Vec3& dipole, const Vec3& x) {
  const Vec3 r = centre - x;
  const double d2 = r.squaredNorm();
  if (!(d2 > 0)) return 0;
  return dipole.dot(r) * kInv4Pi / (d2 * std::sqrt(d2));
}

}  // namespace

struct PartWinding::Impl {
  std::vector<Element> elements;
  std::vector<std::array<Vec3, 3>> pieces;
  std::vector<Node> nodes;
  size_t points = 0;
  double beta = 2.0;

  double Exact(const Element& e, const Vec3& x) const {
    return e.tri < 0 ? DipoleWinding(e.centre, e.dipole, x) : -TriangleWinding(pieces[e.tri], x);
  }

  // Builds the node over elements [begin, end) and returns its index.
  int32_t BuildNode(uint32_t begin, uint32_t end) {
    Node node;
    node.begin = begin, node.end = end;
    node.dipole = Vec3::Zero();
    Vec3 weighted = Vec3::Zero(), mean = Vec3::Zero();
    double weight = 0;
    Aabb bounds;
    for (uint32_t i = begin; i < end; ++i) {
      const Element& e = elements[i];
      node.dipole += e.dipole;
      const double w = e.dipole.norm();
      weighted += w * e.centre;
      weight += w;
      mean += e.centre;
      bounds.Extend(e.centre);
    }
    node.centre = weight > 0 ? Vec3(weighted / weight) : Vec3(mean / double(end - begin));
    node.radius = 0;
    for (uint32_t i = begin; i < end; ++i) {
      node.radius =
          std::max(node.radius, (elements[i].centre - node.centre).norm() + elements[i].extent);
    }
    const int32_t id = static_cast<int32_t>(nodes.size());
    nodes.push_back(node);
    if (end - begin <= kLeaf) return id;
    int axis = 0;
    const Vec3 ext = bounds.extent();
    if (ext.y() > ext[axis]) axis = 1;
    if (ext.z() > ext[axis]) axis = 2;
    const uint32_t mid = begin + (end - begin) / 2;
    std::nth_element(
        elements.begin() + begin, elements.begin() + mid, elements.begin() + end,
        [axis](const Element& p, const Element& q) { return p.centre[axis] < q.centre[axis]; });
    const int32_t left = BuildNode(begin, mid);
    const int32_t right = BuildNode(mid, end);
    nodes[id].left = left, nodes[id].right = right;
    return id;
  }
};

PartWinding::PartWinding() : impl_(std::make_unique<Impl>()) {}
PartWinding::~PartWinding() = default;
size_t PartWinding::points() const { return impl_->points; }
size_t PartWinding::cad_pieces() const { return impl_->pieces.size(); }

StatusOr<std::unique_ptr<PartWinding>> PartWinding::Build(const TriangleMesh& cad, const Aabb& box,
                                                          std::span<const Vec3> points,
                                                          std::span<const Vec3> normals,
                                                          std::span<const double> areas,
                                                          double beta) {
  if (points.size() != normals.size() || points.size() != areas.size()) {
    return InvalidArgumentError("winding number: points, normals and areas differ in number");
  }
  if (box.empty()) return InvalidArgumentError("winding number: empty box");
  std::unique_ptr<PartWinding> out(new PartWinding());
  Impl& im = *out->impl_;
  im.beta = beta;
  for (size_t i = 0; i < points.size(); ++i) {
    if (!std::isfinite(areas[i]) || areas[i] < 0) {
      return InvalidArgumentError("winding number: point " + std::to_string(i) +
                                  " has a negative or non-finite area");
    }
    const Vec3& p = points[i];
    if ((p.array() < box.min.array()).any() || (p.array() > box.max.array()).any()) continue;
    im.elements.push_back({p, areas[i] * normals[i], 0.0, -1});
  }
  im.points = im.elements.size();
  for (const Tri& f : cad.faces) {
    const Vec3 &a = cad.vertices[f[0]], &b = cad.vertices[f[1]], &c = cad.vertices[f[2]];
    const Vec3 lo = a.cwiseMin(b).cwiseMin(c), hi = a.cwiseMax(b).cwiseMax(c);
    if ((hi.array() < box.min.array()).any() || (lo.array() > box.max.array()).any()) continue;
    ClipToBox(a, b, c, box, &im.pieces);
  }
  for (size_t t = 0; t < im.pieces.size(); ++t) {
    const auto& p = im.pieces[t];
    const Vec3 centre = (p[0] + p[1] + p[2]) / 3;
    const double extent =
        std::max({(p[0] - centre).norm(), (p[1] - centre).norm(), (p[2] - centre).norm()});
    im.elements.push_back(
        {centre, -0.5 * (p[1] - p[0]).cross(p[2] - p[0]), extent, static_cast<int32_t>(t)});
  }
  if (!im.elements.empty()) {
    im.nodes.reserve(2 * im.elements.size() / kLeaf + 2);
    im.BuildNode(0, static_cast<uint32_t>(im.elements.size()));
  }
  return out;
}

double PartWinding::Value(const Vec3& x, bool inside_cad) const {
  const Impl& im = *impl_;
  double w = inside_cad ? 1.0 : 0.0;
  if (im.nodes.empty()) return w;
  int32_t stack[128];
  int top = 0;
  stack[top++] = 0;
  const double beta2 = im.beta * im.beta;
  while (top > 0) {
    const Node& n = im.nodes[stack[--top]];
    if ((n.centre - x).squaredNorm() > beta2 * n.radius * n.radius) {
      w += DipoleWinding(n.centre, n.dipole, x);
    } else if (n.left < 0) {
      for (uint32_t i = n.begin; i < n.end; ++i) w += im.Exact(im.elements[i], x);
    } else {
      stack[top++] = n.left;
      stack[top++] = n.right;
    }
  }
  return w;
}

double PartWinding::ValueExact(const Vec3& x, bool inside_cad) const {
  double w = inside_cad ? 1.0 : 0.0;
  for (const Element& e : impl_->elements) w += impl_->Exact(e, x);
  return w;
}

}  // namespace deltavol::volume
