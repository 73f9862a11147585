// The outputs beyond the STL shells (issue 17): deviation.ply (against brute-force distances, read
// back by the project's own PLY reader, the same with 1 and 2 threads) and delta.3mf (read back
// through lib3mf's own reader: objects, build, units, metadata, volumes).
#include <Model/COM/NMR_DLLInterfaces.h>
#include <gtest/gtest.h>
#include <png.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <string>

#include "io/cloud_io.h"
#include "io/png.h"
#include "io/threemf.h"
#include "io/writers.h"
#include "mesh/analysis.h"
#include "mesh/weld.h"
#include "pipeline/deviation.h"
#include "pipeline/repair.h"
#include "pipeline/report_html.h"
#include "pipeline/uncertainty.h"
#include "spatial/point_triangle.h"
#include "support/shapes.h"
#include "synth/synth.h"

namespace deltavol {
namespace {

// A 36 mm cylinder with one dent, scanned at 0.3 mm with outliers.
struct Job {
  synth::SynthCase data;
  pipeline::PipelineSettings settings;
  std::shared_ptr<const pipeline::PreparedMesh> mesh;
  pipeline::PreparedScan scan;
};

Job MakeJob() {
  synth::SynthSettings s;
  s.part = synth::Part::kCylinder;
  s.size_mm = 36;
  s.max_edge_mm = 0.8;
  s.spacing_mm = 0.3;
  s.dents = 1;
  s.seed = 41;
  Job j;
  auto g = synth::Generate(s);
  EXPECT_TRUE(g.ok()) << g.status().ToString();
  j.data = std::move(*g);
  j.settings.outputs.threemf = true;
  j.settings.outputs.deviation_ply = true;
  auto mesh = pipeline::PrepareMesh(io::EncodeStlBinary(j.data.ref), "ref.stl",
                                    io::MeshFormat::kAuto, {}, j.settings.weld);
  EXPECT_TRUE(mesh.ok()) << mesh.status().ToString();
  j.mesh = *mesh;
  j.scan.name = "scan.ply";
  j.scan.read.cloud = j.data.scan;
  return j;
}

const pipeline::OutputFile* Find(const pipeline::RepairOutput& out, const std::string& name) {
  for (const auto& f : out.files) {
    if (f.name == name) return &f;
  }
  return nullptr;
}

double BruteDistance(const TriangleMesh& m, const Vec3& p) {
  double best = INFINITY;
  for (const Tri& t : m.faces) {
    best = std::min(best, spatial::ClosestPointOnTriangle(p, m.vertices[t[0]], m.vertices[t[1]],
                                                          m.vertices[t[2]])
                              .squared_distance);
  }
  return std::sqrt(best);
}

TEST(DeviationTest, EveryScanPointWithItsBruteForceDistanceClassAndColour) {
  Job j = MakeJob();
  auto out = pipeline::RunRepair(*j.mesh, j.scan, j.settings, std::nullopt, nullptr, nullptr);
  ASSERT_TRUE(out.ok()) << out.status().ToString();
  const pipeline::PipelineResult& r = out->result;
  ASSERT_EQ(r.regions.size(), 1u);
  auto dev = pipeline::ComputeDeviation(*j.mesh->index, j.scan.read.cloud, r, j.settings);
  ASSERT_TRUE(dev.ok()) << dev.status().ToString();
  const size_t n = j.data.scan.size();
  ASSERT_EQ(dev->points.size(), n);
  // |signed distance| equals the brute-force distance of the registered point (a sample).
  const TriangleMesh& cad = j.mesh->index->mesh();
  for (size_t i = 0; i < n; i += n / 150) {
    const Vec3 q = r.registration.T_mesh_scan.topLeftCorner<3, 3>() * j.data.scan.points[i] +
                   r.registration.T_mesh_scan.topRightCorner<3, 1>();
    EXPECT_NEAR(std::abs(dev->signed_distance[i]), BruteDistance(cad, q), 1e-5) << i;
    EXPECT_NEAR((dev->points[i] - q).norm(), 0, 1e-9);  // mesh frame
  }
  // Classes: every removed point is an outlier; damaged points lie below the low threshold in
  // the one region; the counts add up.
  uint64_t total = 0;
  for (uint64_t c : dev->counts) total += c;
  EXPECT_EQ(total, n);
  EXPECT_EQ(dev->counts[4], r.outliers_removed + r.statistical_outliers_removed);
  EXPECT_GT(dev->counts[1], r.regions[0].damaged_points / 2);
  for (size_t i = 0; i < n; ++i) {
    const auto c = static_cast<pipeline::PointClass>(dev->point_class[i]);
    if (c == pipeline::PointClass::kDamaged) {
      EXPECT_LT(dev->signed_distance[i], -r.low_threshold_mm);
      EXPECT_EQ(dev->region[i], 0);
    } else if (c != pipeline::PointClass::kExcess) {
      EXPECT_EQ(dev->region[i], -1);
    }
  }
  // The colour map: blue below, grey at 0, red above, clamped beyond the range.
  const double R = dev->range_mm;
  EXPECT_GE(R, 2 * r.high_threshold_mm);
  EXPECT_EQ(pipeline::DeviationColour(0, R), (std::array<uint8_t, 3>{221, 221, 221}));
  EXPECT_EQ(pipeline::DeviationColour(-R, R), (std::array<uint8_t, 3>{59, 76, 192}));
  EXPECT_EQ(pipeline::DeviationColour(5 * R, R), (std::array<uint8_t, 3>{180, 4, 38}));
  // Halfway: halfway between grey and the end colour.
  EXPECT_EQ(pipeline::DeviationColour(-R / 2, R), (std::array<uint8_t, 3>{140, 149, 207}));
  EXPECT_EQ(pipeline::DeviationColour(R / 2, R), (std::array<uint8_t, 3>{201, 113, 130}));

  // deviation.ply: the job's file, read back by the project's reader, points in order.
  const pipeline::OutputFile* ply = Find(*out, "deviation.ply");
  ASSERT_NE(ply, nullptr);
  EXPECT_EQ(ply->bytes, pipeline::EncodeDeviationPly(*dev, "mesh"));
  auto back = io::ParsePointCloud(ply->bytes, "deviation.ply");
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  ASSERT_EQ(back->cloud.size(), n);
  for (size_t i = 0; i < n; i += 997) {
    EXPECT_NEAR((back->cloud.points[i] - dev->points[i]).norm(), 0, 1e-4);
  }
  // The report lists the files and the classes.
  EXPECT_NE(out->report_json.find("\"deviation.ply\""), std::string::npos);
  EXPECT_NE(out->report_json.find("\"colour_range_mm\""), std::string::npos);
  EXPECT_NE(out->report_json.find("\"delta.3mf\""), std::string::npos);

  // Without the setting, no per-point flags are kept and ComputeDeviation says so.
  pipeline::PipelineSettings plain;
  auto bare = pipeline::RunRepair(*j.mesh, j.scan, plain, std::nullopt, nullptr, nullptr);
  ASSERT_TRUE(bare.ok());
  EXPECT_EQ(Find(*bare, "deviation.ply"), nullptr);
  EXPECT_EQ(Find(*bare, "delta.3mf"), nullptr);
  EXPECT_EQ(pipeline::ComputeDeviation(*j.mesh->index, j.scan.read.cloud, bare->result, plain)
                .status()
                .code(),
            StatusCode::kFailedPrecondition);
}

TEST(DeviationTest, TheSameFilesWithOneAndTwoThreads) {
  Job j = MakeJob();
  std::string one, two;
  testing::WithThreads(1, [&] {
    auto out = pipeline::RunRepair(*j.mesh, j.scan, j.settings, std::nullopt, nullptr, nullptr);
    ASSERT_TRUE(out.ok());
    one = Find(*out, "deviation.ply")->bytes + Find(*out, "delta.stl")->bytes;
  });
  testing::WithThreads(2, [&] {
    auto out = pipeline::RunRepair(*j.mesh, j.scan, j.settings, std::nullopt, nullptr, nullptr);
    ASSERT_TRUE(out.ok());
    two = Find(*out, "deviation.ply")->bytes + Find(*out, "delta.stl")->bytes;
  });
  EXPECT_EQ(one, two);
}

// ---- delta.3mf through lib3mf's reader ----

struct Read3mf {
  struct Object {
    std::string name;
    DWORD type = 0;
    TriangleMesh mesh;
  };
  std::vector<Object> objects;
  int build_items = 0;
  DWORD unit = 0;
  std::vector<std::pair<std::string, std::string>> metadata;
};

Read3mf ReadThreeMf(const std::string& bytes) {
  using namespace NMR;
  Read3mf out;
  PLib3MFModel* model = nullptr;
  EXPECT_EQ(lib3mf_createmodel(&model), LIB3MF_OK);
  PLib3MFModelReader* reader = nullptr;
  EXPECT_EQ(lib3mf_model_queryreader(model, "3mf", &reader), LIB3MF_OK);
  std::string copy = bytes;
  EXPECT_EQ(lib3mf_reader_readfrombuffer(reader, reinterpret_cast<BYTE*>(copy.data()), copy.size()),
            LIB3MF_OK);
  lib3mf_model_getunit(model, &out.unit);
  DWORD count = 0;
  lib3mf_model_getmetadatacount(model, &count);
  for (DWORD i = 0; i < count; ++i) {
    char key[256] = {}, value[4096] = {};
    ULONG need = 0;
    lib3mf_model_getmetadatakeyutf8(model, i, key, sizeof key, &need);
    lib3mf_model_getmetadatavalueutf8(model, i, value, sizeof value, &need);
    out.metadata.emplace_back(key, value);
  }
  PLib3MFModelResourceIterator* it = nullptr;
  EXPECT_EQ(lib3mf_model_getmeshobjects(model, &it), LIB3MF_OK);
  BOOL more = false;
  while (lib3mf_resourceiterator_movenext(it, &more) == LIB3MF_OK && more) {
    PLib3MFModelResource* res = nullptr;
    lib3mf_resourceiterator_getcurrent(it, &res);
    Read3mf::Object o;
    char name[256] = {};
    ULONG need = 0;
    lib3mf_object_getnameutf8(res, name, sizeof name, &need);
    o.name = name;
    lib3mf_object_gettype(res, &o.type);
    DWORD nv = 0, nt = 0;
    lib3mf_meshobject_getvertexcount(res, &nv);
    lib3mf_meshobject_gettrianglecount(res, &nt);
    std::vector<MODELMESHVERTEX> v(nv);
    std::vector<MODELMESHTRIANGLE> t(nt);
    lib3mf_meshobject_getvertices(res, v.data(), nv, nullptr);
    lib3mf_meshobject_gettriangleindices(res, t.data(), nt, nullptr);
    for (const auto& x : v)
      o.mesh.vertices.emplace_back(x.m_fPosition[0], x.m_fPosition[1], x.m_fPosition[2]);
    for (const auto& x : t)
      o.mesh.faces.emplace_back(x.m_nIndices[0], x.m_nIndices[1], x.m_nIndices[2]);
    out.objects.push_back(std::move(o));
    lib3mf_release(res);
  }
  lib3mf_release(it);
  PLib3MFModelBuildItemIterator* items = nullptr;
  EXPECT_EQ(lib3mf_model_getbuilditems(model, &items), LIB3MF_OK);
  while (lib3mf_builditemiterator_movenext(items, &more) == LIB3MF_OK && more) ++out.build_items;
  lib3mf_release(items);
  lib3mf_release(reader);
  lib3mf_release(model);
  return out;
}

TEST(ThreeMfTest, RegionsRoundTripThroughLib3mf) {
  Job j = MakeJob();
  auto out = pipeline::RunRepair(*j.mesh, j.scan, j.settings, std::nullopt, nullptr, nullptr);
  ASSERT_TRUE(out.ok()) << out.status().ToString();
  const pipeline::OutputFile* f = Find(*out, "delta.3mf");
  ASSERT_NE(f, nullptr);
  const Read3mf back = ReadThreeMf(f->bytes);
  EXPECT_EQ(back.unit, static_cast<DWORD>(NMR::MODELUNIT_MILLIMETER));
  const auto& regions = out->result.regions;
  ASSERT_EQ(back.objects.size(), regions.size() + out->result.excess_regions.size());
  EXPECT_EQ(back.build_items, static_cast<int>(regions.size()));
  for (size_t k = 0; k < regions.size(); ++k) {
    EXPECT_EQ(back.objects[k].name, "region-" + std::to_string(regions[k].id));
    EXPECT_EQ(back.objects[k].type, static_cast<DWORD>(NMR::MODELOBJECTTYPE_MODEL));
    ASSERT_EQ(back.objects[k].mesh.faces.size(), regions[k].volume.shell.faces.size());
    // Float coordinates: the volume within 1e-5 of the double shell's.
    const double v = mesh::SignedVolume(back.objects[k].mesh);
    EXPECT_NEAR(v, regions[k].volume.volume_mm3, 1e-5 * regions[k].volume.volume_mm3);
  }
  bool description = false;
  for (const auto& [key, value] : back.metadata) {
    if (key == "Description") {
      description = value.find("region-0: volume_mm3=") != std::string::npos;
    }
  }
  EXPECT_TRUE(description);
}

TEST(ThreeMfTest, ExcessIsKeptButNotBuiltAndBadMetadataIsRefused) {
  const TriangleMesh tet = testing::Box(Vec3(0, 0, 0), Vec3(1, 2, 3));
  const io::ThreeMfObject objects[] = {{"region-0", &tet, true}, {"excess-0", &tet, false}};
  const std::pair<std::string, std::string> meta[] = {{"Title", "t"}};
  auto bytes = io::EncodeThreeMf(objects, meta);
  ASSERT_TRUE(bytes.ok()) << bytes.status().ToString();
  const Read3mf back = ReadThreeMf(*bytes);
  ASSERT_EQ(back.objects.size(), 2u);
  EXPECT_EQ(back.build_items, 1);
  EXPECT_EQ(back.objects[1].name, "excess-0");
  EXPECT_EQ(back.objects[1].type, static_cast<DWORD>(NMR::MODELOBJECTTYPE_OTHER));
  EXPECT_NEAR(mesh::SignedVolume(back.objects[1].mesh), 6.0, 1e-6);
  const std::pair<std::string, std::string> bad[] = {{"deltavol:volume", "1"}};
  EXPECT_EQ(io::EncodeThreeMf(objects, bad).status().code(), StatusCode::kInvalidArgument);
  const TriangleMesh empty;
  const io::ThreeMfObject none[] = {{"region-0", &empty, true}};
  EXPECT_EQ(io::EncodeThreeMf(none, meta).status().code(), StatusCode::kInvalidArgument);
  // The same objects give the same bytes (fixed UUIDs and ZIP times), and a change shows.
  EXPECT_TRUE(*io::EncodeThreeMf(objects, meta) == *bytes);
  const std::pair<std::string, std::string> other[] = {{"Title", "u"}};
  EXPECT_FALSE(*io::EncodeThreeMf(objects, other) == *bytes);
  // No regions: a valid model without objects.
  auto nothing = io::EncodeThreeMf({}, meta);
  ASSERT_TRUE(nothing.ok());
  EXPECT_EQ(ReadThreeMf(*nothing).objects.size(), 0u);
}

// The stated uncertainty against the spread of volumes over draws of the scan noise: the same
// part, damage, pose and rays, 12 noise seeds; a dent built by the offset fit and a pocket with
// drafted (seen) walls built from the scan. A pocket with vertical walls that no station sees is
// not a test of these terms: its spread comes from the guessed walls, which the coverage term
// bounds. The noise and registration terms together must match the spread's standard
// deviation within a factor of 2 (the claim in docs/report.md).
void ExpectUncertaintyMatchesSpread(synth::SynthSettings s, const pipeline::PipelineSettings& ps,
                                    const char* what) {
  std::vector<double> volumes, stated;
  for (uint32_t draw = 1; draw <= 12; ++draw) {
    s.noise_seed = 100 + draw;
    auto c = synth::Generate(s);
    ASSERT_TRUE(c.ok()) << c.status().ToString();
    auto r = pipeline::Run(mesh::WeldMesh(c->ref)->mesh, c->scan, ps);
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    ASSERT_EQ(r->regions.size(), 1u) << what << ", draw " << draw;
    volumes.push_back(r->total_volume_mm3);
    const auto& u = r->total_uncertainty;
    EXPECT_GT(u.noise_mm3, 0);
    EXPECT_NEAR(u.total_mm3, std::hypot(u.noise_mm3, u.registration_mm3) + u.coverage_mm3, 1e-12);
    stated.push_back(std::hypot(u.noise_mm3, u.registration_mm3));
  }
  double mean = 0;
  for (double v : volumes) mean += v;
  mean /= volumes.size();
  double var = 0;
  for (double v : volumes) var += (v - mean) * (v - mean);
  const double spread = std::sqrt(var / (volumes.size() - 1));
  double claim = 0;
  for (double v : stated) claim += v;
  claim /= stated.size();
  std::printf(
      "uncertainty, %s: spread over 12 noise draws %.4f mm^3, stated %.4f mm^3 (ratio "
      "%.2f), mean volume %.3f mm^3\n",
      what, spread, claim, claim / spread, mean);
  EXPECT_GT(claim, spread / 2) << what;
  EXPECT_LT(claim, spread * 2) << what;
}

TEST(UncertaintyTest, NoiseAndRegistrationTermsMatchTheSpreadOverNoiseDraws) {
  synth::SynthSettings s;
  s.part = synth::Part::kBox;
  s.size_mm = 30;
  s.max_edge_mm = 0.8;
  s.spacing_mm = 0.25;
  s.dents = 1;
  s.dent_radius_mm = 5;
  s.dent_depth_mm = 1;
  s.noise_mm = 0.05;
  s.outlier_share = 0;
  s.seed = 17;
  ExpectUncertaintyMatchesSpread(s, {}, "a dent (offset)");
  s.part = synth::Part::kPlate;
  s.size_mm = 40;
  s.thickness_mm = 8;
  s.damage = synth::Damage::kPocket;
  s.pocket_length_mm = 14;
  s.pocket_width_mm = 10;
  s.dent_depth_mm = 2;
  s.draft_deg = 15;
  s.spacing_mm = 0.2;
  pipeline::PipelineSettings scan;
  scan.construction.mode = pipeline::PipelineSettings::Construction::Mode::kScan;
  ExpectUncertaintyMatchesSpread(s, scan, "a drafted pocket (scan)");
}

// PNG through libpng's own reader: the pixels come back; a wrong buffer is refused.
TEST(PngTest, PixelsRoundTripThroughLibpng) {
  io::RgbImage im;
  im.width = 7;
  im.height = 5;
  for (int i = 0; i < 7 * 5 * 3; ++i) im.rgb.push_back(static_cast<uint8_t>(i * 37 % 251));
  auto png = io::EncodePng(im);
  ASSERT_TRUE(png.ok()) << png.status().ToString();
  png_image read{};
  read.version = PNG_IMAGE_VERSION;
  ASSERT_TRUE(png_image_begin_read_from_memory(&read, png->data(), png->size()));
  read.format = PNG_FORMAT_RGB;
  std::vector<uint8_t> back(PNG_IMAGE_SIZE(read));
  ASSERT_TRUE(png_image_finish_read(&read, nullptr, back.data(), 0, nullptr));
  EXPECT_EQ(read.width, 7u);
  EXPECT_EQ(read.height, 5u);
  EXPECT_EQ(back, im.rgb);
  im.rgb.pop_back();
  EXPECT_EQ(io::EncodePng(im).status().code(), StatusCode::kInvalidArgument);
}

// report.html escapes what comes from the user (file names, warnings) and embeds the pictures.
TEST(ReportHtmlTest, NamesAreEscapedAndPicturesEmbedded) {
  EXPECT_EQ(pipeline::HtmlEscape("<a href=\"x\">&</a>"),
            "&lt;a href=&quot;x&quot;&gt;&amp;&lt;/a&gt;");
  Job j = MakeJob();
  j.settings.outputs = {};
  j.settings.outputs.html = true;
  j.scan.name = "<script>alert(1)</script>.ply";
  auto out = pipeline::RunRepair(*j.mesh, j.scan, j.settings, std::nullopt, nullptr, nullptr);
  ASSERT_TRUE(out.ok()) << out.status().ToString();
  const pipeline::OutputFile* page = Find(*out, "report.html");
  ASSERT_NE(page, nullptr);
  EXPECT_EQ(page->bytes.find("<script>"), std::string::npos);
  EXPECT_NE(page->bytes.find("&lt;script&gt;"), std::string::npos);
  // Every picture is a file and a data URI; a region's pictures per region.
  size_t uris = 0;
  const std::string uri = "data:image/png;base64,";
  for (size_t at = page->bytes.find(uri); at != std::string::npos;
       at = page->bytes.find(uri, at + 1)) {
    ++uris;
  }
  EXPECT_EQ(uris, 1 + 2 * out->result.regions.size());
  for (const char* f : {"part.png", "region-0.png", "section-0.png"}) {
    const pipeline::OutputFile* png = Find(*out, f);
    ASSERT_NE(png, nullptr) << f;
    EXPECT_EQ(png->bytes.substr(1, 3), "PNG") << f;
  }
  EXPECT_EQ(Find(*out, "deviation.ply"), nullptr);  // html alone writes no PLY
}

TEST(UncertaintyTest, TermsFollowTheirFormulas) {
  pipeline::UncertaintyInputs in;
  in.area_mm2 = 100;
  in.unseen_area_mm2 = 4;
  in.max_depth_mm = 2;
  in.centroid = Vec3(30, 0, 0);
  in.scan_centroid = Vec3(0, 0, 0);
  in.noise_sigma_mm = 0.02;
  in.spacing_mm = 0.2;
  in.translation_stddev_mm = 0.001;
  in.rotation_stddev_deg = 0.01;
  const auto u = pipeline::RegionUncertainty(in);
  EXPECT_NEAR(u.noise_mm3, 0.02 * 0.2 * 10, 1e-12);
  EXPECT_NEAR(u.registration_mm3, 100 * (0.001 + 30 * 0.01 * M_PI / 180), 1e-12);
  EXPECT_NEAR(u.coverage_mm3, 4.0, 1e-12);
  const auto t = pipeline::TotalUncertainty({u, u});
  EXPECT_NEAR(t.noise_mm3, std::sqrt(2.0) * u.noise_mm3, 1e-12);
  EXPECT_NEAR(t.registration_mm3, 2 * u.registration_mm3, 1e-12);
  EXPECT_NEAR(t.coverage_mm3, 8.0, 1e-12);
}

}  // namespace
}  // namespace deltavol
