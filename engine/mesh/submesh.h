// A part of a mesh as a mesh of its own, with the maps back to the parent.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "common/geometry.h"

namespace deltavol::mesh {

struct Submesh {
  TriangleMesh mesh;                   // compact: only the vertices the faces use
  std::vector<int32_t> parent_vertex;  // #V local -> parent vertex id
  std::vector<int32_t> parent_face;    // #F local -> parent face id
};

// `faces` are parent face ids; local faces keep their order and orientation.
Submesh ExtractSubmesh(const TriangleMesh& parent, std::span<const int32_t> faces);

}  // namespace deltavol::mesh
