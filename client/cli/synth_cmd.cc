// `deltavol synth`: a synthetic damaged part with its ground truth.
#include <cstdio>
#include <filesystem>

#include <spdlog/spdlog.h>

#include "cli/args.h"
#include "cli/commands.h"
#include "cli/inputs.h"
#include "io/file_buffer.h"
#include "io/writers.h"
#include "synth/synth.h"

namespace deltavol::cli {
namespace {

constexpr const char* kHelp = R"(Usage: deltavol synth --part sphere|cylinder|box --out DIR [options]

Writes a test case whose answer is known: DIR/ref.stl (the CAD-like reference mesh),
DIR/scan.ply (the damaged part ray-cast from several scanner stations, with noise along the ray,
outliers, grazing hits lost and optional missing patches, in a random rigid pose) and
DIR/gt.json (true delta volume, analytic and against the tessellated mesh, and the true
transform). How the truth is computed: docs/synth.md.

Options (defaults in brackets):
  --part NAME                sphere | cylinder | box (required)
  --out DIR                  output directory (required)
  --seed N                   random seed [1]
  --size-mm S                sphere / cylinder diameter (cylinder height 1.25 S), box x
                             (y 0.8 S, z 0.6 S) [40]
  --chord-mm C               chord tolerance of curved surfaces [0.01]
  --max-edge-mm E            subdivide so that no edge is longer than E; 0 = CAD-like [0]
  --dents N                  number of dents [1]
  --dent-on-edge             box: centre the dents on the top front edge (a chip across it)
  --dent-radius-mm R         radius of the ball that makes each dent [6]
  --dent-depth-mm H          depth of each dent [1.5]
  --bumps N                  number of bumps: excess material [0]
  --bump-radius-mm R         radius of the ball that makes each bump [6]
  --bump-height-mm H         height of each bump above the surface [1]
  --noise-mm SIGMA           Gaussian noise along the ray [0.02]
  --outliers F               outliers as a fraction of the points [0.03]
  --stations K               scanner stations around the part [6]
  --spacing-mm D             ray spacing at the part [0.2]
  --max-incidence-deg A      hits more grazing than A are lost [75]
  --missing K                surface patches without points [0]
  --max-angle-deg A          random pose: rotation up to A degrees [10]
  --max-translation-mm T     random pose: translation up to T mm [5]

Exit codes: 0 success, 1 internal error, 2 bad arguments.
)";

}  // namespace

int RunSynth(const std::vector<std::string>& argv) {
  auto args = Args::Parse(
      argv,
      {"part", "out", "seed", "size-mm", "chord-mm", "max-edge-mm", "dents", "dent-radius-mm",
       "dent-depth-mm", "bumps", "bump-radius-mm", "bump-height-mm", "noise-mm", "outliers", "stations", "spacing-mm", "max-incidence-deg",
       "missing", "max-angle-deg", "max-translation-mm"},
      {"help", "dent-on-edge"});
  if (!args.ok()) return Fail("synth", args.status());
  if (args->Has("help")) {
    std::fputs(kHelp, stdout);
    return kExitOk;
  }
  const auto part = args->Get("part");
  const auto out = args->Get("out");
  if (!part || !out) return Fail("synth", InvalidArgumentError("--part and --out are required"));
  synth::SynthSettings s;
  auto p = synth::PartFromName(*part);
  if (!p.ok()) return Fail("synth", p.status());
  s.part = *p;
  const struct {
    const char* flag;
    double* value;
  } doubles[] = {{"size-mm", &s.size_mm},
                 {"chord-mm", &s.chord_mm},
                 {"max-edge-mm", &s.max_edge_mm},
                 {"dent-radius-mm", &s.dent_radius_mm},
                 {"dent-depth-mm", &s.dent_depth_mm},
                 {"bump-radius-mm", &s.bump_radius_mm},
                 {"bump-height-mm", &s.bump_height_mm},
                 {"noise-mm", &s.noise_mm},
                 {"outliers", &s.outlier_share},
                 {"spacing-mm", &s.spacing_mm},
                 {"max-incidence-deg", &s.max_incidence_deg},
                 {"max-angle-deg", &s.max_angle_deg},
                 {"max-translation-mm", &s.max_translation_mm}};
  for (const auto& d : doubles) {
    auto v = args->GetDouble(d.flag, *d.value);
    if (!v.ok()) return Fail("synth", v.status());
    *d.value = *v;
  }
  const struct {
    const char* flag;
    int* value;
  } ints[] = {{"dents", &s.dents}, {"bumps", &s.bumps}, {"stations", &s.stations},
              {"missing", &s.missing_patches}};
  for (const auto& d : ints) {
    auto v = args->GetUint(d.flag, static_cast<uint64_t>(*d.value));
    if (!v.ok()) return Fail("synth", v.status());
    if (*v > 1000) return Fail("synth", InvalidArgumentError(std::string("--") + d.flag + " too large"));
    *d.value = static_cast<int>(*v);
  }
  auto seed = args->GetUint("seed", s.seed);
  if (!seed.ok()) return Fail("synth", seed.status());
  s.seed = static_cast<uint32_t>(*seed);
  s.dent_on_edge = args->Has("dent-on-edge");

  auto c = synth::Generate(s);
  if (!c.ok()) return Fail("synth", c.status());
  std::error_code ec;
  std::filesystem::create_directories(*out, ec);
  if (ec) return Fail("synth", InvalidArgumentError(*out + ": cannot create: " + ec.message()));
  const std::filesystem::path dir(*out);
  for (const Status& st : {io::WriteStlBinary((dir / "ref.stl").string(), c->ref),
                           io::WritePlyPoints((dir / "scan.ply").string(), c->scan),
                           io::WriteFileAtomic((dir / "gt.json").string(),
                                               synth::GroundTruthJson(s, *c))}) {
    if (!st.ok()) return Fail("synth", st);
  }
  if (auto logger = spdlog::get("cli")) {
    double total = 0;
    for (const auto& d : c->dents) total += d.volume_vs_ref_mm3;
    logger->info("{}: {} triangles, {} scan points, {} dent(s), delta volume vs ref {:.4f} mm^3",
                 dir.string(), c->ref.faces.size(), c->scan.points.size(), c->dents.size(), total);
  }
  return kExitOk;
}

}  // namespace deltavol::cli
