// Normals of an indexed mesh.
//   FaceNormals:      #F unit normals (right-hand rule on the face's vertex order); zero for a
//                     zero-area face.
//   VertexNormals:    #V area-weighted unit normals (sum of adjacent face cross products).
//   PseudoNormals:    angle-weighted pseudo-normals of Baerentzen & Aanaes (2005): the sign of
//                     dot(q - c, n_feature) is the inside/outside sign of point q whose closest
//                     point c lies on that feature (face, edge or vertex) of a closed, consistently
//                     oriented mesh.
#pragma once

#include <array>
#include <vector>

#include "common/geometry.h"
#include "mesh/topology.h"

namespace deltavol::mesh {

std::vector<Vec3> FaceNormals(const TriangleMesh& mesh);

std::vector<Vec3> VertexNormals(const TriangleMesh& mesh, const MeshTopology& topo);

// #F corner normals: for each corner of each face, the angle-weighted unit normal of the faces
// around that vertex that turn from this face by at most crease_deg (its smooth fan; faces
// across a sharper edge do not blend in). Interpolated over a face with barycentric weights,
// they give the normals of the smooth surface a faceted CAD mesh stands for: continuous across
// the mild edges between the strips of a tessellated cylinder, the face's own normal on a flat
// face bounded by sharp edges.
std::vector<std::array<Vec3, 3>> CornerNormals(const TriangleMesh& mesh, const MeshTopology& topo,
                                               double crease_deg);

struct PseudoNormals {
  std::vector<Vec3> face;    // #F
  std::vector<Vec3> edge;    // #E, sum of the adjacent faces' normals, normalised
  std::vector<Vec3> vertex;  // #V, sum of incident angle * face normal, normalised
};

PseudoNormals ComputePseudoNormals(const TriangleMesh& mesh, const MeshTopology& topo);

}  // namespace deltavol::mesh
