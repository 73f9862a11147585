// Core geometric containers shared by every stage.
//
// Units: millimetres everywhere. Frames: a TriangleMesh is in the mesh (CAD) frame; a PointCloud
// is in the frame its file gave (the scan frame) until a stage maps it with T_mesh_scan.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <limits>
#include <span>
#include <vector>

#include "common/status.h"

namespace deltavol {

using Vec3 = Eigen::Vector3d;
using Tri = Eigen::Matrix<int32_t, 3, 1>;  // three vertex indices, counter-clockwise = outward

// Indexed triangle mesh (libigl's V/F, stored row-wise).
//   vertices: #V positions (mm)
//   faces:    #F triangles, indices into `vertices`
// A triangle soup (as read from STL) has 3 unshared vertices per face; see mesh/weld.h.
struct TriangleMesh {
  std::vector<Vec3> vertices;
  std::vector<Tri> faces;

  size_t num_vertices() const { return vertices.size(); }
  size_t num_faces() const { return faces.size(); }
};

// Unorganised point cloud: #P positions (mm), in the scan frame.
struct PointCloud {
  std::vector<Vec3> points;
  size_t size() const { return points.size(); }
};

// Axis-aligned bounding box; empty() when nothing was added.
struct Aabb {
  Vec3 min = Vec3::Constant(std::numeric_limits<double>::infinity());
  Vec3 max = Vec3::Constant(-std::numeric_limits<double>::infinity());

  bool empty() const { return !(min.x() <= max.x()); }
  void Extend(const Vec3& p) {
    min = min.cwiseMin(p);
    max = max.cwiseMax(p);
  }
  Vec3 extent() const { return empty() ? Vec3::Zero() : Vec3(max - min); }
  double diagonal() const { return empty() ? 0.0 : (max - min).norm(); }
};

// The common part of two boxes; empty when they are disjoint along any axis.
Aabb Intersection(const Aabb& a, const Aabb& b);

// Coordinates beyond this (1000 km) are a parse or unit error, not a part: squared distances of
// such values overflow and volumes come out NaN.
inline constexpr double kMaxCoordinateMm = 1e9;

// INVALID_ARGUMENT naming the first face whose vertex index is out of range, or the first
// non-finite vertex or one beyond kMaxCoordinateMm.
Status ValidateMesh(const TriangleMesh& mesh);
// INVALID_ARGUMENT naming the first non-finite point or one beyond kMaxCoordinateMm; `what`
// names the set ("scan point").
Status ValidatePoints(std::span<const Vec3> points, const char* what);

// Solid angle (sr) of triangle (a, b, c) seen from x (Van Oosterom and Strackee 1983): positive
// when x lies behind the face (counter-clockwise seen from the front), so it sums to 4 pi inside
// a closed outward mesh and to 0 outside.
double SolidAngle(const Vec3& a, const Vec3& b, const Vec3& c, const Vec3& x);

// Bounding box of a set of points (parallel).
Aabb ComputeAabb(std::span<const Vec3> points);

}  // namespace deltavol
