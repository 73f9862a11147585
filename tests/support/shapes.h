// Test-only mesh generators with known geometry (indexed, outward-oriented, watertight unless
// stated otherwise), and small helpers shared by the tests.
#pragma once

#include <functional>
#include <random>
#include <string>

#include "common/geometry.h"

namespace deltavol::testing {

// Axis-aligned box [min, max] as 12 triangles (CAD-style: two per face).
TriangleMesh Box(const Vec3& min, const Vec3& max);

// Sphere of `radius` at `center`: an icosahedron subdivided `levels` times, vertices projected
// onto the sphere (20 * 4^levels triangles).
TriangleMesh IcoSphere(const Vec3& center, double radius, int levels);

// Closed cylinder along +z from z=0 to z=height, `segments` around, `rings` along the side.
TriangleMesh Cylinder(double radius, double height, int segments, int rings);

// Torus in the xy plane with major radius R and minor radius r.
TriangleMesh Torus(double R, double r, int major_segments, int minor_segments);

// Unindexed copy: 3 fresh vertices per face (what an STL file holds).
TriangleMesh ToSoup(const TriangleMesh& mesh);

// Random triangles in a cube of side `extent` (not connected; for brute-force checks).
TriangleMesh RandomTriangles(int count, double extent, std::mt19937& rng);

// Concatenation of two meshes.
TriangleMesh Merge(const TriangleMesh& a, const TriangleMesh& b);

// A fresh path under the test temp directory.
std::string TempPath(const std::string& name);

// Runs `fn` inside a task arena of `threads` threads.
void WithThreads(int threads, const std::function<void()>& fn);

}  // namespace deltavol::testing
