// Inside or outside the scanned part, behind a hole in the scan (volume/scan_shell.h): the
// generalized winding number of the scanned part's surface (Jacobson et al. 2013; for oriented
// points, Barill et al. 2018, "Fast winding numbers for soups and clouds").
//
// The scanned part's surface is the scan inside a box B and the CAD surface outside it (the box's
// faces lie on undamaged surface, where the two agree). Its winding number at x is
//   w(x) = [x inside the CAD] - W(CAD faces clipped to B, x) + W(scan points in B, x),
// the CAD's own winding number being its inside indicator. W of a triangle is its solid angle over
// 4 pi; of an oriented point p with normal n and area a, a n . (p - x) / (4 pi |p - x|^3) (a
// dipole). w is ~1 inside the scanned part and ~0 outside; across a hole it passes 1/2 on about
// the smallest surface spanning the hole, and it jumps by 1 across every scanned sheet, so the
// material side of a seen surface stays material however large the hole beside it. (Near the
// hole itself, w between 1/4 and 3/4, the scan construction extends the sheets around it
// instead, volume/hole_fill.h: the smallest spanning surface cuts across an unseen corner.)
//
// Evaluation: a bounding-volume tree over the elements (points and clipped faces), far clusters
// by their summed dipole (Barnes-Hut, first order: the cluster is at least `beta` times its radius
// away), near ones exactly. beta 3 agrees with the direct sum to ~0.03 in w (beta 2: ~0.08).
// Shapes: points, normals, areas #P (mesh frame, mm, unit normals pointing out of the part, mm^2).
// Thread-safe after Build.
#pragma once

#include <memory>
#include <span>

#include "common/geometry.h"
#include "common/status.h"

namespace deltavol::volume {

class PartWinding {
 public:
  // INVALID_ARGUMENT for spans of different sizes, an empty box or a non-finite area.
  static StatusOr<std::unique_ptr<PartWinding>> Build(const TriangleMesh& cad, const Aabb& box,
                                                      std::span<const Vec3> points,
                                                      std::span<const Vec3> normals,
                                                      std::span<const double> areas,
                                                      double beta = 3.0);
  ~PartWinding();
  PartWinding(const PartWinding&) = delete;
  PartWinding& operator=(const PartWinding&) = delete;

  // w(x); inside_cad: whether x lies inside the CAD solid (its signed distance < 0).
  double Value(const Vec3& x, bool inside_cad) const;
  // The same by direct summation over every element (for tests).
  double ValueExact(const Vec3& x, bool inside_cad) const;
  size_t points() const;
  size_t cad_pieces() const;  // triangles of the CAD's faces clipped to the box

 private:
  PartWinding();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace deltavol::volume
