// Small helpers shared by the tests, and the primitive meshes of synth/shapes.h.
#pragma once

#include <functional>
#include <random>
#include <string>

#include "common/geometry.h"
#include "synth/shapes.h"

namespace deltavol::testing {

// The primitives (synth/shapes.h), under the names the tests use.
using synth::Box;
using synth::Cylinder;
using synth::IcoSphere;
using synth::Torus;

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
