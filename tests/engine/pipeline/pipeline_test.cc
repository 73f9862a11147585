// End-to-end: generated cases with known delta volumes through the whole pipeline.
#include "pipeline/pipeline.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "mesh/analysis.h"
#include "mesh/topology.h"
#include "mesh/weld.h"
#include "support/shapes.h"
#include "synth/synth.h"

namespace deltavol {
namespace {

struct Case {
  synth::SynthSettings settings;
  synth::SynthCase data;
  TriangleMesh welded;
};

// A generated case and its welded reference mesh.
Case Generated(const synth::SynthSettings& settings) {
  Case c;
  c.settings = settings;
  auto g = synth::Generate(c.settings);
  EXPECT_TRUE(g.ok()) << g.status().ToString();
  c.data = std::move(g).value();
  c.welded = mesh::WeldMesh(c.data.ref)->mesh;
  return c;
}

// The tests' usual part: 36 mm, scanned at 0.22 mm.
synth::SynthSettings Usual(synth::Part part, uint32_t seed, double max_edge = 0.5) {
  synth::SynthSettings s;
  s.part = part;
  s.seed = seed;
  s.max_edge_mm = max_edge;
  s.size_mm = 36;
  s.spacing_mm = 0.22;
  return s;
}

Case Make(synth::Part part, int dents, uint32_t seed, double max_edge = 0.5) {
  synth::SynthSettings s = Usual(part, seed, max_edge);
  s.dents = dents;
  return Generated(s);
}

double TrueVolume(const Case& c) {
  double v = 0;
  for (const auto& d : c.data.dents) v += d.volume_vs_ref_mm3;
  for (const auto& p : c.data.pockets) v += p.volume_vs_ref_mm3;
  return v;
}

void ExpectShellsClosed(const pipeline::PipelineResult& r) {
  for (const auto& reg : r.regions) {
    EXPECT_TRUE(reg.volume.closed) << "region " << reg.id;
    EXPECT_TRUE(mesh::IsWatertight(mesh::BuildTopology(reg.volume.shell)));
    EXPECT_GT(reg.volume.volume_mm3, 0);
    EXPECT_EQ(reg.volume.self_intersections, 0u) << "region " << reg.id;
    EXPECT_TRUE(reg.volume.valid());
  }
}

class DentedPart : public ::testing::TestWithParam<synth::Part> {};

TEST_P(DentedPart, VolumeWithinOnePercent) {
  const Case c = Make(GetParam(), 1, 11);
  auto r = pipeline::Run(c.welded, c.data.scan, {});
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_EQ(r->regions.size(), 1u);
  const double truth = TrueVolume(c);
  EXPECT_NEAR(r->total_volume_mm3, truth, 0.01 * truth)
      << synth::PartName(GetParam()) << ": " << r->total_volume_mm3 << " vs " << truth;
  ExpectShellsClosed(*r);
  EXPECT_NEAR(r->regions[0].volume.max_depth_mm, c.data.dents[0].depth, 0.1);
  // Registration fits the undamaged surface to within the noise.
  EXPECT_TRUE(r->registration.converged);
  EXPECT_LT(r->registration.rms_mm, 0.03);
  if (GetParam() == synth::Part::kBox) {
    // No continuous symmetry: the pose itself is recovered (mean error over the scan), and the
    // region is where the dent is in the CAD frame.
    double err = 0;
    const auto& T = r->registration.T_mesh_scan;
    const auto& G = c.data.T_mesh_scan;
    for (const Vec3& p : c.data.scan.points) {
      err += ((T.topLeftCorner<3, 3>() * p + T.topRightCorner<3, 1>()) -
              (G.topLeftCorner<3, 3>() * p + G.topRightCorner<3, 1>()))
                 .norm();
    }
    EXPECT_LT(err / c.data.scan.points.size(), 0.02);
    const auto& d = c.data.dents[0];
    EXPECT_LT((r->regions[0].volume.centroid - (d.center - d.normal * (d.radius - d.depth))).norm(),
              1.0);
  }
}

INSTANTIATE_TEST_SUITE_P(Parts, DentedPart,
                         ::testing::Values(synth::Part::kSphere, synth::Part::kCylinder,
                                           synth::Part::kBox),
                         [](const auto& info) { return std::string(synth::PartName(info.param)); });

TEST(Pipeline, CoarseCadBoxIsRefined) {
  // Two triangles per face: the paper's offset has no internal node to move (volume ~0); the
  // segment is refined and segmented again, and the volume comes out right.
  const Case c = Make(synth::Part::kBox, 1, 11, /*max_edge=*/0);
  ASSERT_EQ(c.welded.faces.size(), 12u);
  auto r = pipeline::Run(c.welded, c.data.scan, {});
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_EQ(r->regions.size(), 1u);
  EXPECT_GE(r->refined_regions, 1u);
  const double truth = TrueVolume(c);
  EXPECT_NEAR(r->total_volume_mm3, truth, 0.01 * truth);
  ExpectShellsClosed(*r);
  pipeline::PipelineSettings paper;
  paper.refine.enabled = false;
  auto p = pipeline::Run(c.welded, c.data.scan, paper);
  ASSERT_TRUE(p.ok());
  EXPECT_LT(std::abs(p->total_volume_mm3), 0.1 * truth);  // the paper's limit, reproduced
}

TEST(Pipeline, ABumpIsExcessNeverDelta) {
  synth::SynthSettings bumped = Usual(synth::Part::kSphere, 12);
  bumped.bumps = 1;
  const Case c = Generated(bumped);
  auto r = pipeline::Run(c.welded, c.data.scan, {});
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_EQ(r->regions.size(), 1u);         // the dent
  ASSERT_EQ(r->excess_regions.size(), 1u);  // the bump
  const double dent = TrueVolume(c), bump = c.data.bumps[0].volume_vs_ref_mm3;
  EXPECT_NEAR(r->total_volume_mm3, dent, 0.01 * dent);
  EXPECT_NEAR(r->total_excess_volume_mm3, bump, 0.01 * bump);
  EXPECT_TRUE(r->excess_regions[0].volume.closed);
  EXPECT_GT(r->excess_regions[0].volume.volume_mm3, 0);
  // delta.stl holds the delta regions only.
  EXPECT_EQ(pipeline::MergeShells(*r).faces.size(), r->regions[0].volume.shell.faces.size());
  pipeline::PipelineSettings off;
  off.excess.enabled = false;
  auto n = pipeline::Run(c.welded, c.data.scan, off);
  ASSERT_TRUE(n.ok());
  EXPECT_TRUE(n->excess_regions.empty());
}

// The paper's Fig. 21a limit: a chip across a sharp edge of a box. Vertex normals fan out at the
// edge and Algorithm 1's shell folds (the check must flag it); the default offsets the segment
// along one common direction and must be valid, with 1 thread and with N. Accuracy on the
// generated table: +0.1 to +0.4 % (docs/accuracy.md); asserted within 2 % here.
TEST(Pipeline, AChipAcrossASharpEdgeIsValidAndAccurate) {
  for (uint32_t seed : {13u, 14u}) {
    synth::SynthSettings chip = Usual(synth::Part::kBox, seed);
    chip.dent_on_edge = true;
    const Case c = Generated(chip);
    pipeline::PipelineSettings one, many;
    one.threads = 1;
    many.threads = 2;
    auto r = pipeline::Run(c.welded, c.data.scan, one);
    auto n = pipeline::Run(c.welded, c.data.scan, many);
    ASSERT_TRUE(r.ok() && n.ok());
    ASSERT_EQ(r->regions.size(), 1u) << "seed " << seed;
    ExpectShellsClosed(*r);
    EXPECT_EQ(r->regions[0].volume.self_intersections, 0u);
    EXPECT_NEAR(r->total_volume_mm3, TrueVolume(c), 0.02 * TrueVolume(c)) << "seed " << seed;
    EXPECT_EQ(r->regions[0].volume.shell.vertices, n->regions[0].volume.shell.vertices);

    pipeline::PipelineSettings paper;
    paper.offset.method = offset::OffsetSettings::Method::kPaper;
    paper.construction.mode = pipeline::PipelineSettings::Construction::Mode::kOffset;
    auto p = pipeline::Run(c.welded, c.data.scan, paper);
    ASSERT_TRUE(p.ok());
    ASSERT_EQ(p->regions.size(), 1u);
    EXPECT_GT(p->regions[0].volume.self_intersections, 0u);
    EXPECT_FALSE(p->regions[0].volume.valid());
    bool warned = false;
    for (const auto& w : p->warnings) warned |= w.find("check failed") != std::string::npos;
    EXPECT_TRUE(warned);
    // With the automatic construction the folded offset shell is replaced by the scan's.
    paper.construction.mode = pipeline::PipelineSettings::Construction::Mode::kAuto;
    auto a = pipeline::Run(c.welded, c.data.scan, paper);
    ASSERT_TRUE(a.ok());
    ASSERT_EQ(a->regions.size(), 1u);
    EXPECT_EQ(a->regions[0].construction, "scan");
    EXPECT_EQ(a->regions[0].construction_reason, "offset shell invalid");
    EXPECT_TRUE(a->regions[0].volume.valid());
    EXPECT_NEAR(a->total_volume_mm3, TrueVolume(c), 0.01 * TrueVolume(c));
  }
}

// A chip across the edge of a CAD box (2 triangles per face), deltavol synth's defaults, seed
// 116: found on held-out seeds, where the refined segment used to fall apart into noise-sized
// pieces (-68.6 %; refine.edge_factor 3 left ~2 points per refined face).
TEST(Pipeline, AChipOnACoarseCadBoxStaysOneRegion) {
  synth::SynthSettings chip;  // deltavol synth's defaults
  chip.part = synth::Part::kBox;
  chip.dent_on_edge = true;
  chip.seed = 116;
  const Case c = Generated(chip);
  ASSERT_EQ(c.welded.faces.size(), 12u);
  auto r = pipeline::Run(c.welded, c.data.scan, {});
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_EQ(r->regions.size(), 1u);
  EXPECT_GE(r->refined_regions, 1u);
  EXPECT_NEAR(r->total_volume_mm3, TrueVolume(c), 0.01 * TrueVolume(c));
  ExpectShellsClosed(*r);
}

// A CAD-like cylinder (its side a ring of 52 mm strips, the caps fans): the segment is the whole
// closed part, refined; the refined strips are thin along every edge between two strips, and
// offset along the refined faces' own vertex normals they folded (every shell failed the check,
// 0.2-1 % low). With the reference mesh's corner normals interpolated: valid, within 1 %.
TEST(Pipeline, ACadCylinderDentIsValidAndAccurateWithOneAndManyThreads) {
  synth::SynthSettings cyl;  // deltavol synth's defaults: CAD-like tessellation
  cyl.part = synth::Part::kCylinder;
  cyl.seed = 41;
  const Case c = Generated(cyl);
  double volume[2] = {0, 0};
  for (int threads : {1, 2}) {
    pipeline::PipelineSettings s;
    s.threads = threads;
    auto r = pipeline::Run(c.welded, c.data.scan, s);
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    ASSERT_EQ(r->regions.size(), 1u);
    EXPECT_GE(r->refined_regions, 1u);
    EXPECT_NEAR(r->total_volume_mm3, TrueVolume(c), 0.01 * TrueVolume(c));
    ExpectShellsClosed(*r);
    volume[threads - 1] = r->total_volume_mm3;
  }
  EXPECT_EQ(volume[0], volume[1]);
}

// A dent inside long CAD triangles that still leave nodes to move (a CAD-like sphere's facets):
// refine.long_edges refines the segment; without it the fit on the coarse facets is far worse.
TEST(Pipeline, ADentInsideLongCadTrianglesIsRefined) {
  // A CAD-tessellated sphere (long triangles): the usual dent is refined, valid and accurate;
  // small dents (3 mm ball, 0.5 mm deep) inside triangles of their own size are where the
  // refinement counts: without it the offset fit's mean error is more than twice as large
  // (measured 2.2 / 3.1 / 2.6 % against 0.8 / 1.1 / 1.3 %).
  synth::SynthSettings sph;
  sph.part = synth::Part::kSphere;
  sph.seed = 47;
  const Case c = Generated(sph);
  const double truth = TrueVolume(c);
  auto r = pipeline::Run(c.welded, c.data.scan, {});
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_EQ(r->regions.size(), 1u);
  EXPECT_GE(r->refined_regions, 1u);
  ExpectShellsClosed(*r);
  EXPECT_LT(std::abs(r->total_volume_mm3 - truth) / truth, 0.005);
  // The offset construction in both, so the comparison is the refinement's (auto may build an
  // unrefined region from the scan).
  pipeline::PipelineSettings on, off;
  on.construction.mode = off.construction.mode =
      pipeline::PipelineSettings::Construction::Mode::kOffset;
  off.refine.long_edges = false;
  double refined_error = 0, coarse_error = 0;
  for (uint32_t seed : {41u, 45u, 48u}) {
    synth::SynthSettings small = sph;
    small.seed = seed;
    small.dent_radius_mm = 3;
    small.dent_depth_mm = 0.5;
    const Case d = Generated(small);
    const double t = TrueVolume(d);
    auto refined = pipeline::Run(d.welded, d.data.scan, on);
    auto coarse = pipeline::Run(d.welded, d.data.scan, off);
    ASSERT_TRUE(refined.ok() && coarse.ok());
    EXPECT_GE(refined->refined_regions, 1u);
    EXPECT_EQ(coarse->refined_regions, 0u);
    ExpectShellsClosed(*refined);
    EXPECT_LT(std::abs(refined->total_volume_mm3 - t) / t, 0.02) << "seed " << seed;
    refined_error += std::abs(refined->total_volume_mm3 - t) / t / 3;
    coarse_error += std::abs(coarse->total_volume_mm3 - t) / t / 3;
  }
  EXPECT_GT(coarse_error, 2 * refined_error);
}

// A machined pocket (vertical walls) is no height field over the CAD face: the offset fit misses
// its walls (more than 5 % of the deep points beyond 10 sigma of it), the automatic construction
// builds it from the scan, one valid region: -0.13 % (forced offset: -0.34 %; it was -3 % while
// the walls seen at grazing angles were removed as outliers). 1 thread and 2 give the same shell.
// A 12 x 9 mm pocket (corner radius 2) in a box's top face, ray-cast from 10 stations.
synth::SynthSettings BoxPocket(double depth_mm, double draft_deg) {
  synth::SynthSettings p;
  p.part = synth::Part::kBox;
  p.damage = synth::Damage::kPocket;
  p.pocket_length_mm = 12, p.pocket_width_mm = 9, p.corner_radius_mm = 2;
  p.dent_depth_mm = depth_mm;
  p.draft_deg = draft_deg;
  p.stations = 10;
  p.seed = 21;
  return p;
}

TEST(Pipeline, APocketIsBuiltFromTheScan) {
  const Case c = Generated(BoxPocket(3, 0));
  const double truth = TrueVolume(c);
  pipeline::PipelineSettings one, two;
  one.threads = 1, two.threads = 2;
  auto r = pipeline::Run(c.welded, c.data.scan, one);
  auto n = pipeline::Run(c.welded, c.data.scan, two);
  ASSERT_TRUE(r.ok() && n.ok()) << r.status().ToString();
  ASSERT_EQ(r->regions.size(), 1u);
  EXPECT_EQ(r->regions[0].construction, "scan");
  // Its vertical walls hold about 30 % of its damaged points: to the scan without an offset fit.
  EXPECT_EQ(r->regions[0].construction_reason.rfind("scan walls steeper than 75 degrees", 0), 0u)
      << r->regions[0].construction_reason;
  EXPECT_FALSE(r->regions[0].offset_fitted);
  EXPECT_GT(r->regions[0].steep_point_share, 0.25);
  EXPECT_TRUE(r->regions[0].volume.valid());
  EXPECT_NEAR(r->total_volume_mm3, truth, 0.005 * truth) << "scan construction";
  bool warned = false;
  for (const auto& w : r->warnings)
    warned |= w.find("filled in, not measured") != std::string::npos;
  EXPECT_EQ(warned, r->regions[0].unseen_area_mm2 > 0.01 * r->regions[0].scan_area_mm2);
  EXPECT_EQ(r->regions[0].volume.shell.vertices, n->regions[0].volume.shell.vertices);
  pipeline::PipelineSettings offset_only;
  offset_only.construction.mode = pipeline::PipelineSettings::Construction::Mode::kOffset;
  auto o = pipeline::Run(c.welded, c.data.scan, offset_only);
  ASSERT_TRUE(o.ok());
  EXPECT_GT(std::abs(o->total_volume_mm3 - truth), std::abs(r->total_volume_mm3 - truth));
  // Without the rule the offset fit runs first, misfits, and the scan builds the same shell.
  pipeline::PipelineSettings fit_first;
  fit_first.construction.max_steep_point_share = 1;
  auto f = pipeline::Run(c.welded, c.data.scan, fit_first);
  ASSERT_TRUE(f.ok()) << f.status().ToString();
  ASSERT_EQ(f->regions.size(), 1u);
  EXPECT_EQ(f->regions[0].construction_reason, "offset misfit");
  EXPECT_TRUE(f->regions[0].offset_fitted);
  EXPECT_GT(f->regions[0].misfit_fraction, 0.01);
  EXPECT_NEAR(f->total_volume_mm3, r->total_volume_mm3, 0.002 * truth);
}

// Two pockets on one 12-triangle plate face: one segmentation region, sent to the scan
// construction without a fit; each pocket gets its own candidate and grid (as the refined regions
// of a fit would), so there are two regions, both at the truth.
TEST(Pipeline, TwoPocketsOnOneCoarseFaceAreTwoScanRegions) {
  synth::SynthSettings p;
  p.part = synth::Part::kPlate;
  p.size_mm = 60;
  p.thickness_mm = 8;
  p.damage = synth::Damage::kPocket;
  p.dents = 2;
  p.pocket_length_mm = 10, p.pocket_width_mm = 8, p.corner_radius_mm = 2;
  p.dent_depth_mm = 3;
  p.spacing_mm = 0.25;
  p.stations = 10;
  p.seed = 3;
  const Case c = Generated(p);
  ASSERT_EQ(c.data.pockets.size(), 2u);
  ASSERT_LE(c.welded.faces.size(), 12u);
  auto r = pipeline::Run(c.welded, c.data.scan, {});
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_EQ(r->regions.size(), 2u);
  for (const auto& reg : r->regions) {
    EXPECT_EQ(reg.construction, "scan");
    EXPECT_EQ(reg.construction_reason.rfind("scan walls steeper than 75 degrees", 0), 0u)
        << reg.construction_reason;
    EXPECT_NEAR(reg.volume.volume_mm3, c.data.pockets[0].volume_vs_ref_mm3,
                0.01 * c.data.pockets[0].volume_vs_ref_mm3);
  }
  EXPECT_NEAR(r->total_volume_mm3, TrueVolume(c), 0.005 * TrueVolume(c));
}

// A region sent to the scan construction without a fit, whose scan construction then fails
// (here: more oriented points needed than the scan has): it is fitted late and reported from its
// offset fit, with the reason and a warning; never lost, never a silent success.
TEST(Pipeline, ARegionSentToTheScanFirstIsFittedWhenTheScanConstructionFails) {
  const Case c = Generated(BoxPocket(3, 0));
  pipeline::PipelineSettings s;
  s.scan.min_points = 100'000'000;
  auto r = pipeline::Run(c.welded, c.data.scan, s);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_EQ(r->regions.size(), 1u);
  const auto& reg = r->regions[0];
  EXPECT_EQ(reg.construction, "offset");
  EXPECT_EQ(reg.construction_reason.rfind("scan walls steeper than 75 degrees", 0), 0u)
      << reg.construction_reason;
  EXPECT_NE(reg.construction_reason.find("scan construction failed"), std::string::npos);
  EXPECT_TRUE(reg.offset_fitted);
  EXPECT_GT(reg.misfit_fraction, 0.01);
  EXPECT_GT(reg.volume.volume_mm3, 0.5 * TrueVolume(c));
  bool warned = false;
  for (const auto& w : r->warnings) {
    warned |= w.find("is reported from its offset fit") != std::string::npos;
  }
  EXPECT_TRUE(warned);
  // Asked for explicitly, the scan construction's failure is the job's.
  s.construction.mode = pipeline::PipelineSettings::Construction::Mode::kScan;
  EXPECT_EQ(pipeline::Run(c.welded, c.data.scan, s).status().code(),
            StatusCode::kFailedPrecondition);
}

// Noise dips below the thresholds, one point at a time, far from the damage on the same long CAD
// triangles (40 put 0.2 mm deep, and the scan's own): the region's segment spans the whole face,
// but its damage box (and the scan construction's grid) is the pocket's, and so is the volume.
TEST(Pipeline, IsolatedNoiseDipsDoNotStretchTheScanConstruction) {
  const Case c = Generated(BoxPocket(3, 0));
  const auto& pocket = c.data.pockets.at(0).shape;
  const Vec3 n = pocket.w.normalized();  // outward, at the surface point o
  const Aabb box = ComputeAabb(c.data.ref.vertices);
  std::mt19937 rng(4);
  std::uniform_real_distribution<double> u(0, 1);
  PointCloud dipped = c.data.scan;
  const Eigen::Matrix4d scan_from_mesh = c.data.T_mesh_scan.inverse();
  int added = 0;
  while (added < 40) {
    Vec3 p(box.min.x() + u(rng) * (box.max.x() - box.min.x()),
           box.min.y() + u(rng) * (box.max.y() - box.min.y()),
           box.min.z() + u(rng) * (box.max.z() - box.min.z()));
    p -= n * n.dot(p - pocket.o);  // onto the pocket's face plane
    const Vec3 lo = box.min + Vec3::Constant(1), hi = box.max - Vec3::Constant(1);
    bool inside = true;
    for (int a = 0; a < 3; ++a) {
      if (std::abs(n[a]) < 0.5) inside = inside && p[a] > lo[a] && p[a] < hi[a];
    }
    if (!inside || (p - pocket.o).norm() < 12) continue;
    p -= 0.2 * n;  // 0.2 mm into the material: 10 noise sigmas
    dipped.points.push_back(scan_from_mesh.topLeftCorner<3, 3>() * p +
                            scan_from_mesh.topRightCorner<3, 1>());
    ++added;
  }
  // Unrefined, so that the region is the face's two triangles and holds every dip.
  pipeline::PipelineSettings coarse;
  coarse.refine.enabled = false;
  auto clean = pipeline::Run(c.welded, c.data.scan, coarse);
  auto r = pipeline::Run(c.welded, dipped, coarse);
  ASSERT_TRUE(clean.ok() && r.ok()) << r.status().ToString();
  ASSERT_EQ(r->regions.size(), 1u);
  ASSERT_EQ(clean->regions.size(), 1u);
  EXPECT_EQ(r->regions[0].construction, "scan");
  // The grid's points: the pocket's neighbourhood (about 5 %), not the whole part (without the
  // rule: every point, stretched by the dips and by the scan's own noise).
  EXPECT_LT(r->regions[0].points, 0.1 * dipped.points.size());
  EXPECT_NEAR(r->total_volume_mm3, clean->total_volume_mm3, 0.001 * clean->total_volume_mm3);
  EXPECT_NEAR(r->total_volume_mm3, TrueVolume(c), 0.005 * TrueVolume(c));
}

// Walls drafted by 8 degrees: a height field over the top face can follow them (the offset fit
// leaves 0.2 % of the deep points off it, under the misfit threshold), but only to within the
// node spacing x tan(82 degrees): the steep-wall rule (more than 40 % of the fitted damage
// steeper than 75 degrees) builds the region from the scan.
TEST(Pipeline, SteepDraftedWallsAreBuiltFromTheScan) {
  const Case c = Generated(BoxPocket(4, 8));
  const double truth = TrueVolume(c);
  auto r = pipeline::Run(c.welded, c.data.scan, {});
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_EQ(r->regions.size(), 1u);
  const auto& reg = r->regions[0];
  EXPECT_EQ(reg.construction, "scan");
  EXPECT_EQ(reg.construction_reason.rfind("offset walls steeper than 75 degrees", 0), 0u)
      << reg.construction_reason;
  EXPECT_LT(reg.misfit_fraction, 0.01);
  EXPECT_GT(reg.wall_share, 0.4);
  pipeline::PipelineSettings no_wall_rule;
  no_wall_rule.construction.max_wall_share = 1;
  auto o = pipeline::Run(c.welded, c.data.scan, no_wall_rule);
  ASSERT_TRUE(o.ok());
  ASSERT_EQ(o->regions.size(), 1u);
  EXPECT_EQ(o->regions[0].construction, "offset");
  EXPECT_NEAR(r->total_volume_mm3, truth, 0.005 * truth);
  EXPECT_GT(std::abs(o->total_volume_mm3 - truth), 2 * std::abs(r->total_volume_mm3 - truth));
}

TEST(Pipeline, UndamagedPartYieldsNoRegion) {
  const Case c = Make(synth::Part::kCylinder, 0, 5);
  auto r = pipeline::Run(c.welded, c.data.scan, {});
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->regions.size(), 0u);
  EXPECT_EQ(r->total_volume_mm3, 0.0);
  EXPECT_EQ(pipeline::MergeShells(*r).faces.size(), 0u);
}

TEST(Pipeline, TwoDentsTwoRegionsSameWithOneAndManyThreads) {
  const Case c = Make(synth::Part::kSphere, 2, 3);
  pipeline::PipelineSettings one, many;
  one.threads = 1;
  many.threads = 2;
  auto a = pipeline::Run(c.welded, c.data.scan, one);
  auto b = pipeline::Run(c.welded, c.data.scan, many);
  ASSERT_TRUE(a.ok() && b.ok());
  ASSERT_EQ(a->regions.size(), 2u);
  ASSERT_EQ(b->regions.size(), 2u);
  EXPECT_EQ(a->total_volume_mm3, b->total_volume_mm3);
  EXPECT_EQ(a->registration.T_mesh_scan, b->registration.T_mesh_scan);
  for (size_t k = 0; k < 2; ++k) {
    EXPECT_EQ(a->regions[k].volume.shell.vertices, b->regions[k].volume.shell.vertices);
  }
  const double truth = TrueVolume(c);
  EXPECT_NEAR(a->total_volume_mm3, truth, 0.01 * truth);
  ExpectShellsClosed(*a);
}

// Issue 19's cylinder (80 mm, 2 mm edges, two dents 64 mm apart, 10 stations, an unknown pose)
// at 0.3 mm rays, about 1M points (the issue's 3.7M points at 0.12 mm are job_bench's): one
// region per dent, each holding its own dent, and the volume. Session 9's pipeline joined them
// into one region (noise dips along the rays seeded faces all over the fine mesh).
TEST(Pipeline, TheIssuesCylinderGivesItsTwoDentsAsTwoRegions) {
  synth::SynthSettings s = Usual(synth::Part::kCylinder, 7, /*max_edge=*/2);
  s.size_mm = 80, s.dents = 2, s.stations = 10, s.spacing_mm = 0.3;
  const Case c = Generated(s);
  ASSERT_GT(c.data.scan.points.size(), 700000u);
  auto r = pipeline::Run(c.welded, c.data.scan, {});
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_EQ(r->regions.size(), 2u);
  // The part of revolution leaves its turn about the axis (z) to the registration (equivalent
  // poses: docs/report.md), so each dent is matched by its height, and the dents' turn apart.
  for (const auto& d : c.data.dents) {
    int holders = 0;
    for (const auto& reg : r->regions) {
      holders += std::abs(reg.volume.centroid.z() - d.center.z()) < 1;
    }
    EXPECT_EQ(holders, 1) << "dent at " << d.center.transpose();
  }
  auto turn_between = [](const Vec3& a, const Vec3& b) {  // degrees about z
    return std::abs(std::remainder(std::atan2(a.y(), a.x()) - std::atan2(b.y(), b.x()), 2 * M_PI)) *
           180 / M_PI;
  };
  EXPECT_NEAR(turn_between(r->regions[0].volume.centroid, r->regions[1].volume.centroid),
              turn_between(c.data.dents[0].center, c.data.dents[1].center), 1.0);
  const double truth = TrueVolume(c);
  EXPECT_NEAR(r->total_volume_mm3, truth, 0.007 * truth);  // series within +0.22 %
  ExpectShellsClosed(*r);
}

// Two dents on a CAD-like cylinder (400 long triangles): their segment of long strips holds
// about half a million points, so the unrefined fit that confirms it runs on a strided 100 000
// of them (kConfirmPoints) and the refined fits on the points near each dent.
TEST(Pipeline, DentsOnLongCadStripsAreConfirmedOnASubset) {
  synth::SynthSettings s = Usual(synth::Part::kCylinder, 5, /*max_edge=*/0);
  s.size_mm = 40, s.dents = 2, s.stations = 10, s.spacing_mm = 0.2;
  const Case c = Generated(s);
  ASSERT_EQ(c.welded.faces.size(), 400u);
  auto r = pipeline::Run(c.welded, c.data.scan, {});
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_EQ(r->regions.size(), 2u);
  EXPECT_GE(r->refined_regions, 1u);  // one segment holds both dents
  for (const auto& w : r->warnings)
    EXPECT_EQ(w.find("unrefined fit is reported"), std::string::npos);
  const double truth = TrueVolume(c);
  EXPECT_NEAR(r->total_volume_mm3, truth, 0.003 * truth);  // job_bench: +0.02 %
  ExpectShellsClosed(*r);
}

TEST(Pipeline, BadInputsAndCancellation) {
  const Case c = Make(synth::Part::kBox, 1, 2);
  EXPECT_EQ(pipeline::Run(c.welded, PointCloud(), {}).status().code(),
            StatusCode::kInvalidArgument);
  EXPECT_EQ(pipeline::Run(TriangleMesh(), c.data.scan, {}).status().code(),
            StatusCode::kInvalidArgument);
  // Coordinates near 1e308 (volumes came out NaN) and NaN: refused, naming the point.
  for (const double v : {1e308, 1e12, std::nan("")}) {
    PointCloud far = c.data.scan;
    far.points[7].x() = v;
    auto r = pipeline::Run(c.welded, far, {});
    EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument) << v;
    EXPECT_NE(r.status().message().find("scan point 7"), std::string::npos) << r.status().message();
    TriangleMesh huge = c.welded;
    huge.vertices[3].z() = v;
    EXPECT_EQ(pipeline::Run(huge, c.data.scan, {}).status().code(), StatusCode::kInvalidArgument)
        << v;
  }
  // A mesh in metres with the scan in mm: a units hint, not a registration failure. A few far
  // outliers do not look like another unit.
  TriangleMesh metres = c.welded;
  for (Vec3& v : metres.vertices) v *= 1e-3;
  auto units = pipeline::Run(metres, c.data.scan, {});
  EXPECT_EQ(units.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(units.status().message().find("are both in mm"), std::string::npos)
      << units.status().message();
  PointCloud stray = c.data.scan;
  for (int k = 0; k < 5; ++k) stray.points[k] = Vec3(1e5, -1e5, 1e5);
  EXPECT_TRUE(pipeline::Run(c.welded, stray, {}).ok());
  pipeline::PipelineSettings bad;
  bad.damage.threshold_mm = -1;
  EXPECT_EQ(pipeline::Run(c.welded, c.data.scan, bad).status().code(),
            StatusCode::kInvalidArgument);
  CancelToken cancel;
  cancel.Cancel();
  EXPECT_EQ(
      pipeline::Run(c.welded, c.data.scan, {}, std::nullopt, nullptr, &cancel).status().code(),
      StatusCode::kCancelled);
  std::vector<std::string> stages;
  auto ok = pipeline::Run(c.welded, c.data.scan, {}, std::nullopt,
                          [&](std::string_view s, double) { stages.emplace_back(s); });
  ASSERT_TRUE(ok.ok());
  EXPECT_EQ(stages.front(), "preprocess");
  EXPECT_EQ(stages.back(), "done");
  EXPECT_EQ(ok->timings_s.size(), 6u);
}

// A reference that bounds no solid is refused, naming what is wrong; it gave wrong volumes with
// exit 0 (a hole near a dent: 2.81 mm^3 for 8.43). A hole (one face gone), a non-manifold fin
// (a third face on an edge) and a flipped face.
TEST(Pipeline, AReferenceThatIsNotAClosedSolidIsRefused) {
  const Case c = Make(synth::Part::kBox, 1, 2);
  TriangleMesh hole = c.welded, fin = c.welded, flipped = c.welded;
  hole.faces.erase(hole.faces.begin() + hole.faces.size() / 2);
  const Tri& f = fin.faces[0];
  fin.vertices.push_back(0.5 * (fin.vertices[f[0]] + fin.vertices[f[1]]) + Vec3(0, 0, 3));
  fin.faces.push_back({f[0], f[1], static_cast<int32_t>(fin.vertices.size() - 1)});
  std::swap(flipped.faces[3][1], flipped.faces[3][2]);
  for (const TriangleMesh* m : {&hole, &fin, &flipped}) {
    auto r = pipeline::Run(*m, c.data.scan, {});
    ASSERT_FALSE(r.ok());
    EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
    EXPECT_NE(r.status().message().find("not a closed solid"), std::string::npos)
        << r.status().message();
  }
  // Two closed shells whose solids overlap (4.18 mm^3 for 8.47 before).
  const Aabb box = ComputeAabb(c.welded.vertices);
  const Vec3 mid = 0.5 * (box.min + box.max), quarter = 0.25 * box.extent();
  const TriangleMesh overlapping =
      testing::Merge(c.welded, testing::Box(mid - quarter, mid + 3 * quarter));
  auto r = pipeline::Run(overlapping, c.data.scan, {});
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(r.status().message().find("overlapping shells"), std::string::npos)
      << r.status().message();
}

}  // namespace
}  // namespace deltavol
