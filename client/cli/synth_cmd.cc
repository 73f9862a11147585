// `deltavol synth`: a synthetic damaged part with its ground truth.
#include <spdlog/spdlog.h>

#include <cstdio>
#include <filesystem>

#include "cli/args.h"
#include "cli/commands.h"
#include "cli/inputs.h"
#include "io/file_buffer.h"
#include "io/writers.h"
#include "synth/synth.h"

namespace deltavol::cli {
namespace {

constexpr const char* kHelp =
    R"(Usage: deltavol synth --part sphere|cylinder|box|tube|plate|fillet|mesh --out DIR [options]

Writes a test case whose answer is known: DIR/ref.stl (the CAD-like reference mesh),
DIR/scan.ply (the damaged part ray-cast from several scanner stations, with noise along the ray,
outliers, grazing hits lost and optional missing patches, in a random rigid pose) and
DIR/gt.json (true delta volume, analytic and against the tessellated mesh, and the true
transform). How the truth is computed: docs/synth.md.

Options (defaults in brackets):
  --part NAME                sphere | cylinder | box | tube | plate | fillet (the box with its
                             top front edge rounded; damage centred on the fillet) | mesh (a
                             closed mesh from --mesh; damage at random surface points) (required)
  --out DIR                  output directory (required)
  --mesh FILE                mesh part: STL, OBJ or PLY, closed; scaled so that its largest box
                             extent is --size-mm
  --fillet-mm F              fillet: radius of the rounded edge [4]
  --seed N                   random seed [1]
  --size-mm S                sphere / cylinder / tube diameter (cylinder height 1.25 S, tube
                             0.5 S), box and fillet x (y 0.8 S, z 0.6 S), plate x (y 0.6 S),
                             mesh: the largest extent [40]
  --wall-mm W                tube: wall thickness (the bore's radius is S/2 - W) [3]
  --thickness-mm T           plate: thickness [2]
  --chord-mm C               chord tolerance of curved surfaces [0.01]
  --max-edge-mm E            subdivide so that no edge is longer than E; 0 = CAD-like [0]
  --damage KIND              ball (dents, chips: a ball removed) | pocket (machined: a
                             rounded rectangle or round, 'depth' deep) | notch (tube: a
                             slot milled down through the rim, 'depth' deep) [ball]
  --dents N                  number of dents, pockets or notches [1]
  --dent-on-edge             box: centre the dents on the top front edge (a chip across it)
  --dent-radius-mm R         radius of the ball that makes each dent [6]
  --dent-depth-mm H          depth of each dent, pocket or notch [1.5]
  --pocket-length-mm L       pocket: length (round: diameter) [22]
  --pocket-width-mm W        pocket: width [16]
  --corner-radius-mm R       pocket: corner radius [3]
  --pocket-round             pocket: round (a drilled or plunge-milled cavity)
  --draft-deg A              pocket: walls opening outwards by A degrees [0]
  --floor-radius-mm R        pocket: ball-end floor, fillet R between walls and floor [0]
  --near-bore                tube: the pocket on the end face, 0.5 mm from the bore
  --notch-width-mm W         notch: width [6]
  --bumps N                  number of bumps: excess material [0]
  --bump-radius-mm R         radius of the ball that makes each bump [6]
  --bump-height-mm H         height of each bump above the surface [1]
  --noise-mm SIGMA           Gaussian noise along the ray [0.02]
  --noise-seed N             another draw of the noise, all else the same [0: from --seed]
  --outliers F               outliers as a fraction of the points [0.03]
  --stations K               scanner stations around the part [6]
  --spacing-mm D             ray spacing at the part [0.2]
  --max-incidence-deg A      hits more grazing than A are lost [75]
  --missing K                surface patches without points [0]
  --max-angle-deg A          random pose: rotation up to A degrees [10]
  --max-translation-mm T     random pose: translation up to T mm [5]

Exit codes: 0 success, 1 internal error, 2 bad arguments.
)";

// The numeric flags (sizes in mm, counts) into *s.
Status ReadNumberFlags(const Args& args, synth::SynthSettings* s_out) {
  synth::SynthSettings& s = *s_out;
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
                 {"max-translation-mm", &s.max_translation_mm},
                 {"pocket-length-mm", &s.pocket_length_mm},
                 {"pocket-width-mm", &s.pocket_width_mm},
                 {"corner-radius-mm", &s.corner_radius_mm},
                 {"draft-deg", &s.draft_deg},
                 {"floor-radius-mm", &s.floor_radius_mm},
                 {"notch-width-mm", &s.notch_width_mm},
                 {"wall-mm", &s.wall_mm},
                 {"thickness-mm", &s.thickness_mm},
                 {"fillet-mm", &s.fillet_mm}};
  for (const auto& d : doubles) {
    auto v = args.GetDouble(d.flag, *d.value);
    if (!v.ok()) return v.status();
    *d.value = *v;
  }
  const struct {
    const char* flag;
    int* value;
  } ints[] = {{"dents", &s.dents},
              {"bumps", &s.bumps},
              {"stations", &s.stations},
              {"missing", &s.missing_patches}};
  for (const auto& d : ints) {
    auto v = args.GetUint(d.flag, static_cast<uint64_t>(*d.value));
    if (!v.ok()) return v.status();
    if (*v > 1000) return InvalidArgumentError(std::string("--") + d.flag + " too large");
    *d.value = static_cast<int>(*v);
  }
  return OkStatus();
}

// The generator's settings from the flags.
StatusOr<synth::SynthSettings> SynthSettingsFromArgs(const Args& args) {
  const auto part = args.Get("part");
  if (!part) return InvalidArgumentError("--part and --out are required");
  synth::SynthSettings s;
  auto p = synth::PartFromName(*part);
  if (!p.ok()) return p.status();
  s.part = *p;
  DELTAVOL_RETURN_IF_ERROR(ReadNumberFlags(args, &s));
  auto seed = args.GetUint("seed", s.seed);
  if (!seed.ok()) return seed.status();
  s.seed = static_cast<uint32_t>(*seed);
  auto noise_seed = args.GetUint("noise-seed", s.noise_seed);
  if (!noise_seed.ok()) return noise_seed.status();
  if (*noise_seed > UINT32_MAX) {
    return InvalidArgumentError("--noise-seed too large");
  }
  s.noise_seed = static_cast<uint32_t>(*noise_seed);
  s.dent_on_edge = args.Has("dent-on-edge");
  s.pocket_round = args.Has("pocket-round");
  s.near_bore = args.Has("near-bore");
  if (auto d = args.Get("damage")) {
    if (*d == "ball")
      s.damage = synth::Damage::kBall;
    else if (*d == "pocket")
      s.damage = synth::Damage::kPocket;
    else if (*d == "notch")
      s.damage = synth::Damage::kNotch;
    else
      return InvalidArgumentError("--damage must be ball, pocket or notch");
  }
  if (s.part == synth::Part::kMesh) {
    if (!args.Get("mesh")) return InvalidArgumentError("--part mesh needs --mesh FILE");
    auto rs = ReadSettingsFromArgs(args);
    if (!rs.ok()) return rs.status();
    auto m = LoadMesh(args, *rs);
    if (!m.ok()) return m.status();
    s.mesh = std::move(m->weld.mesh);
  } else if (args.Get("mesh")) {
    return InvalidArgumentError("--mesh is only for --part mesh");
  }

  return s;
}

// ref.stl, scan.ply and gt.json of a generated case in `dir` (created).
Status WriteCase(const std::string& out, const synth::SynthSettings& s, const synth::SynthCase& c) {
  std::error_code ec;
  std::filesystem::create_directories(out, ec);
  if (ec) return InvalidArgumentError(out + ": cannot create: " + ec.message());
  const std::filesystem::path dir(out);
  for (const Status& st :
       {io::WriteStlBinary((dir / "ref.stl").string(), c.ref),
        io::WritePlyPoints((dir / "scan.ply").string(), c.scan),
        io::WriteFileAtomic((dir / "gt.json").string(), synth::GroundTruthJson(s, c))}) {
    DELTAVOL_RETURN_IF_ERROR(st);
  }
  return OkStatus();
}

}  // namespace

int RunSynth(const std::vector<std::string>& argv) {
  auto args = Args::Parse(argv,
                          {"part",
                           "out",
                           "seed",
                           "noise-seed",
                           "size-mm",
                           "chord-mm",
                           "max-edge-mm",
                           "dents",
                           "dent-radius-mm",
                           "dent-depth-mm",
                           "bumps",
                           "bump-radius-mm",
                           "bump-height-mm",
                           "noise-mm",
                           "outliers",
                           "stations",
                           "spacing-mm",
                           "max-incidence-deg",
                           "missing",
                           "max-angle-deg",
                           "max-translation-mm",
                           "damage",
                           "pocket-length-mm",
                           "pocket-width-mm",
                           "corner-radius-mm",
                           "draft-deg",
                           "floor-radius-mm",
                           "notch-width-mm",
                           "wall-mm",
                           "thickness-mm",
                           "fillet-mm",
                           "mesh"},
                          {"help", "dent-on-edge", "pocket-round", "near-bore"});
  if (!args.ok()) return Fail("synth", args.status());
  if (args->Has("help")) {
    std::fputs(kHelp, stdout);
    return kExitOk;
  }
  const auto out = args->Get("out");
  if (!out || !args->Get("part")) {
    return Fail("synth", InvalidArgumentError("--part and --out are required"));
  }
  auto settings = SynthSettingsFromArgs(*args);
  if (!settings.ok()) return Fail("synth", settings.status());
  const synth::SynthSettings& s = *settings;
  auto c = synth::Generate(s);
  if (!c.ok()) return Fail("synth", c.status());
  if (Status st = WriteCase(*out, s, *c); !st.ok()) return Fail("synth", st);
  const std::filesystem::path dir(*out);
  if (auto logger = spdlog::get("cli")) {
    double total = 0;
    for (const auto& d : c->dents) total += d.volume_vs_ref_mm3;
    for (const auto& p : c->pockets) total += p.volume_vs_ref_mm3;
    logger->info(
        "{}: {} triangles, {} scan points, {} damage site(s), delta volume vs ref {:.4f} "
        "mm^3",
        dir.string(), c->ref.faces.size(), c->scan.points.size(),
        c->dents.size() + c->pockets.size(), total);
  }
  return kExitOk;
}

}  // namespace deltavol::cli
