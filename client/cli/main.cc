// deltavol: command-line front end of the deltavol engine.
#include <malloc.h>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include <cstdio>
#include <exception>
#include <string>
#include <vector>

#include "cli/commands.h"

namespace {

constexpr const char* kUsage =
    R"(deltavol )" DELTAVOL_VERSION R"( - delta volumes of damaged parts for DED repair

Usage: deltavol <command> [options]

Commands:
  run       Compute the delta volume of a damaged part from its reference mesh and a scan:
            closed STL shells per damaged region and report.json.
  synth     Generate a synthetic damaged part, its scan and the ground truth.
  settings  Print every pipeline setting with its default (a start for --config), or with
            --markdown the settings reference (docs/settings.md).
  inspect   Read a mesh (and optionally a scan) and print what was read: counts, bounding box,
            units guess, watertightness, components, boundary edges and, with a scan, the
            point-to-mesh deviation before registration.

Commands that talk to the daemon deltavold (--server HOST:PORT, default 127.0.0.1:50051):
  submit        Upload a mesh and a scan (only what the server lacks) and queue a repair job;
                --wait follows it and --out downloads the results.
  watch         Follow a job to the end.
  get           Print a job.
  fetch         Download a job's outputs.
  cancel        Cancel a job.
  list          List jobs (filters: state, labels).
  health        The server's health (grpc.health.v1).
  capabilities  The server's versions, limits and formats.
  batch         Submit every part of a CSV manifest, follow them, write a summary table.

Run 'deltavol <command> --help' for the options of a command.

Exit codes:
  0  success
  1  internal error
  2  bad arguments or bad input (message on stderr names the file and the problem)
  3  the scan does not match the part
  4  cancelled (SIGINT / SIGTERM, or the job was cancelled)
  5  server unavailable, overloaded or too slow (after retries)
  6  refused by the server: no valid token (UNAUTHENTICATED) or not permitted (PERMISSION_DENIED)
)";

}  // namespace

int main(int argc, char** argv) {
  // Upload/download buffers (1 MiB messages) stay on the heap instead of fresh mmap()s that are
  // paged in again for every message.
  mallopt(M_MMAP_THRESHOLD, 4 << 20);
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
    if (args[0] == "settings") return deltavol::cli::RunSettings(args);
    if (args[0] == "submit") return deltavol::cli::RunSubmit(args);
    if (args[0] == "watch") return deltavol::cli::RunWatch(args);
    if (args[0] == "get") return deltavol::cli::RunGet(args);
    if (args[0] == "fetch") return deltavol::cli::RunFetch(args);
    if (args[0] == "cancel") return deltavol::cli::RunCancel(args);
    if (args[0] == "list") return deltavol::cli::RunList(args);
    if (args[0] == "health") return deltavol::cli::RunHealth(args);
    if (args[0] == "capabilities") return deltavol::cli::RunCapabilities(args);
    if (args[0] == "batch") return deltavol::cli::RunBatch(args);
  } catch (const std::exception& e) {
    // Third-party code (TBB, Embree, std::bad_alloc) is caught once, here.
    spdlog::error("internal error: {}", e.what());
    return deltavol::cli::kExitFailure;
  }
  std::fprintf(stderr, "deltavol: unknown command '%s'\n\n%s", args[0].c_str(), kUsage);
  return deltavol::cli::kExitBadInput;
}
