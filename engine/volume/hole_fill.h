// The side of a point behind a hole in the scan (volume/scan_shell.h): where no scan point lies
// near a grid node and the band around it disagrees (a wall the scanner did not see, the corner
// where an unseen wall meets the floor), the node's side comes from the sheets of the surface
// around the hole, extrapolated across it.
//
// The oriented points are summarised per cell (one representative per sheet: the mean position
// and normal of the points whose normals agree), so a query sees ~2 mm around it with few points.
// A query takes the k nearest representatives, splits them into sheets by normal (the same
// agreement as the sphere fit), fits each sheet (volume/apss.h) and combines the two nearest:
//   concave pair (each sheet's points lie on the air side of the other's plane: a pocket's wall
//   and floor): the part is their union, so inside if either says inside (min);
//   convex pair (each on the other's material side: a rim, a thin wall): their intersection (max);
//   otherwise (a step between parallel sheets): the nearer sheet.
// A single sheet decides alone. This extends both surfaces to their crease instead of blending
// them into one sphere, which bulged an unseen corner outwards by up to a few voxels.
//
// Shapes: points and normals #P (mesh frame, mm; normals unit, oriented outwards). Thread-safe.
#pragma once

#include <memory>
#include <span>

#include "common/geometry.h"
#include "common/status.h"

namespace deltavol::volume {

class HoleSides {
 public:
  // cell_mm: the summary's cell (a few spacings); same_sheet_cos: normals agreeing better than
  // this belong to one sheet. RESOURCE_EXHAUSTED from the cell grid.
  static StatusOr<std::unique_ptr<HoleSides>> Build(std::span<const Vec3> points,
                                                    std::span<const Vec3> normals, double cell_mm,
                                                    double same_sheet_cos);
  ~HoleSides();
  HoleSides(const HoleSides&) = delete;
  HoleSides& operator=(const HoleSides&) = delete;

  // The extrapolated signed distance at x (> 0 outside the scanned part); false without any
  // representative.
  bool Value(const Vec3& x, double* value) const;
  size_t representatives() const;

 private:
  HoleSides();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace deltavol::volume
