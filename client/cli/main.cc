// deltavol: command-line front end of the deltavol engine.
#include <cstdio>
#include <exception>
#include <string>
#include <vector>

#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include "cli/commands.h"

namespace {

constexpr const char* kUsage = R"(deltavol )" DELTAVOL_VERSION R"( - delta volumes of damaged parts for DED repair

Usage: deltavol <command> [options]

Commands:
  run       Compute the delta volume of a damaged part from its reference mesh and a scan:
            closed STL shells per damaged region and report.json.
  synth     Generate a synthetic damaged part, its scan and the ground truth.
  inspect   Read a mesh (and optionally a scan) and print what was read: counts, bounding box,
            units guess, watertightness, components, boundary edges and, with a scan, the
            point-to-mesh deviation before registration.

Run 'deltavol <command> --help' for the options of a command.

Exit codes:
  0  success
  1  internal error
  2  bad arguments or bad input (message on stderr names the file and the problem)
  4  cancelled (SIGINT / SIGTERM)
)";

}  // namespace

int main(int argc, char** argv) {
  // Logs go to stderr so that stdout carries only results (e.g. --json documents).
  auto logger = spdlog::stderr_color_mt("cli");
  spdlog::set_default_logger(logger);
  spdlog::set_pattern("[%H:%M:%S.%e] [%n] [%l] %v");
  std::vector<std::string> args(argv + 1, argv + argc);
  if (args.empty() || args[0] == "--help" || args[0] == "-h" || args[0] == "help") {
    std::fputs(kUsage, args.empty() ? stderr : stdout);
    return args.empty() ? deltavol::cli::kExitBadInput : deltavol::cli::kExitOk;
  }
  if (args[0] == "--version") {
    std::printf("deltavol %s\n", DELTAVOL_VERSION);
    return 0;
  }
  try {
    if (args[0] == "inspect") return deltavol::cli::RunInspect(args);
    if (args[0] == "run") return deltavol::cli::RunRun(args);
    if (args[0] == "synth") return deltavol::cli::RunSynth(args);
  } catch (const std::exception& e) {
    // Third-party code (TBB, Embree, std::bad_alloc) is caught once, here.
    spdlog::error("internal error: {}", e.what());
    return deltavol::cli::kExitFailure;
  }
  std::fprintf(stderr, "deltavol: unknown command '%s'\n\n%s", args[0].c_str(), kUsage);
  return deltavol::cli::kExitBadInput;
}
