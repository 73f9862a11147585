// Primitive closed meshes with known geometry (indexed, outward-oriented, watertight), for the
// tests and benchmarks. The synthetic parts of synth.h are tessellated to a chord and edge length
// instead; these have fixed, small counts.
#pragma once

#include "common/geometry.h"

namespace deltavol::synth {

// Axis-aligned box [min, max] as 12 triangles (CAD-style: two per face).
TriangleMesh Box(const Vec3& min, const Vec3& max);

// Sphere of `radius` at `center`: an icosahedron subdivided `levels` times, vertices projected
// onto the sphere (20 * 4^levels triangles).
TriangleMesh IcoSphere(const Vec3& center, double radius, int levels);

// Closed cylinder along +z from z=0 to z=height, `segments` around, `rings` along the side.
TriangleMesh Cylinder(double radius, double height, int segments, int rings);

// Torus in the xy plane with major radius R and minor radius r, `major_segments` x
// `minor_segments` quads as 2 triangles each. With `rib` != 0 the minor radius is
// r (1 + rib cos(ribs u)) at the angle u around the axis (a ribbed torus: no two faces alike).
TriangleMesh Torus(double R, double r, int major_segments, int minor_segments, double rib = 0,
                   int ribs = 0);

}  // namespace deltavol::synth
