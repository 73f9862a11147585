// Synthetic cases with known answers (`deltavol synth`): a CAD-like reference mesh, a simulated
// scan of the damaged part in a random rigid pose, and the true delta volume computed without the
// pipeline. Ground truth (docs/synth.md):
//   - delta_volume_mm3: the removed material of the analytic part, in closed form (spherical cap
//     on a box face; sphere-sphere lens on a sphere) or by 1-D quadrature of exact
//     circle-circle intersection areas (ball in a cylinder);
//   - delta_volume_vs_ref_mm3: the same relative to the tessellated reference mesh, integrated
//     over columns along the dent's normal with exact ray/mesh crossings (Embree) against the
//     exact ball interval; this is what the pipeline should reproduce;
//   - regions: the connected pieces of removed material; unseen_surface_mm2: the damaged surface
//     no station saw.
// Frames: ref.stl in the CAD frame; scan.ply in the scan frame, p_scan = R p_cad + t;
// T_mesh_scan maps scan points back into the CAD frame.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "common/geometry.h"
#include "common/status.h"
#include "synth/tools.h"

namespace deltavol::synth {

// kTube: a cylinder with a coaxial bore (a rim); kPlate: size x 0.6 size x thickness (a blade);
// kFillet: the box with its top front edge rounded (damage centred on the fillet reaches the
// faces beside it); kMesh: a closed mesh given by the caller (a real CAD part), damage at random
// surface points.
enum class Part { kSphere, kCylinder, kBox, kTube, kPlate, kFillet, kMesh };
// kBall: dents (or chips across an edge) made by a ball; kPocket: machined pockets (rounded
// rectangles or round, vertical or drafted walls, flat or ball-end floors); kNotch: a slot
// milled down through a tube's rim.
enum class Damage { kBall, kPocket, kNotch };

// A damaged surface point is unseen when no scan hit lies within this x spacing_mm of it (the
// pipeline's scan construction uses the same factor of its own spacing).
inline constexpr double kUnseenFactor = 3.0;

struct SynthSettings {
  Part part = Part::kSphere;
  double size_mm = 40;  // sphere diameter; cylinder diameter (height 1.25x); box x (y 0.8x, z 0.6x)
  double chord_mm = 0.01;  // tessellation chord tolerance of curved surfaces
  double max_edge_mm = 0;  // 0: CAD-like (long triangles); > 0: no edge longer than this
  int dents = 1;
  bool dent_on_edge = false;   // box: dents centred on the top front edge (a chip across it)
  double dent_radius_mm = 6;   // radius of the ball that makes the dent
  double dent_depth_mm = 1.5;  // depth of the dent at its centre (pockets, notches: their depth)
  Damage damage = Damage::kBall;
  double pocket_length_mm = 22;  // rounded rectangle (round: the diameter)
  double pocket_width_mm = 16;
  double corner_radius_mm = 3;
  bool pocket_round = false;
  double draft_deg = 0;        // walls open outwards by this angle
  double floor_radius_mm = 0;  // ball-end mill: fillet between the walls and the floor
  bool near_bore = false;      // tube: the pocket on the end face, 0.5 mm from the bore
  double notch_width_mm = 6;
  double wall_mm = 3;       // tube: wall thickness
  double thickness_mm = 2;  // plate
  double fillet_mm = 4;     // fillet: radius of the rounded edge
  // kMesh: the part, indexed and closed (any frame and unit: it is scaled so that its largest
  // box extent is size_mm and moved to the positive octant).
  TriangleMesh mesh;
  int bumps = 0;  // excess material: balls protruding from the surface
  double bump_radius_mm = 6;
  double bump_height_mm = 1.0;
  double noise_mm = 0.02;  // Gaussian, along the ray
  double outlier_share = 0.03;
  int stations = 6;
  double spacing_mm = 0.2;        // ray spacing at the part
  double max_incidence_deg = 75;  // hits more grazing than this are lost
  int missing_patches = 0;        // random surface patches with no points (never on a dent)
  double max_angle_deg = 10;      // random pose: rotation angle up to this
  double max_translation_mm = 5;
  uint32_t seed = 1;
  // The scan noise's own seed (0: from `seed`): the same part, damage, pose and rays with another
  // draw of the noise (uncertainty tests).
  uint32_t noise_seed = 0;
};

struct Dent {
  Vec3 center;        // of the ball, CAD frame
  Vec3 normal;        // outward surface normal at the dent's centre
  double radius = 0;  // ball radius
  double depth = 0;
  double volume_mm3 = 0;  // analytic, vs the true part
  double volume_vs_ref_mm3 = 0;
  // Dents: the connected pieces of ball ∩ reference of at least 1 % of its volume (largest
  // first; one unless the ball cuts through a thin part), each a region. Bumps: empty.
  std::vector<double> pieces_mm3;
  // Dents: the ball's surface inside the reference (the damaged surface), and the part of it
  // with no scan hit within kUnseenFactor x spacing (no station saw it).
  double surface_mm2 = 0, unseen_surface_mm2 = 0;
  std::vector<SurfaceSample> surface;  // while generating
};

struct Pocket {
  PocketShape shape;
  const char* kind = "pocket";     // "pocket" or "notch"
  double volume_mm3 = 0;           // vs the true part: closed form on flat faces, else as below
  double volume_vs_ref_mm3 = 0;    // pocket ∩ reference mesh (ToolVolumeInMesh)
  std::vector<double> pieces_mm3;  // its connected pieces (as a dent's), largest first
  double surface_mm2 = 0, unseen_surface_mm2 = 0;  // as a dent's
  std::vector<SurfaceSample> surface;              // while generating
};

struct SynthCase {
  TriangleMesh ref;
  PointCloud scan;  // scan frame
  std::vector<Dent> dents;
  std::vector<Pocket> pockets;
  std::vector<Dent> bumps;  // depth = height; volumes are of the ball outside the part
  Eigen::Matrix4d T_mesh_scan = Eigen::Matrix4d::Identity();
  double true_volume_mm3 = 0;  // analytic volume of the undamaged part
  uint64_t outliers_added = 0;
};

StatusOr<SynthCase> Generate(const SynthSettings& settings);

// gt.json for a generated case.
std::string GroundTruthJson(const SynthSettings& settings, const SynthCase& c);

// Volume (mm^3) of the ball (centre, radius; mm) inside the solid bounded by the closed mesh
// `ref`: columns along `axis`, N x N midpoint rule over the ball's disc, inside intervals from
// ray crossings (how gt.json's *_vs_ref volumes are computed). INTERNAL if Embree fails.
StatusOr<double> BallVolumeInMesh(const TriangleMesh& ref, const Vec3& centre, double radius,
                                  const Vec3& axis, int n = 500);

StatusOr<Part> PartFromName(const std::string& name);
const char* PartName(Part p);

}  // namespace deltavol::synth
