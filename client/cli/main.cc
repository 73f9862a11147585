// deltavol: command-line front end of the deltavol engine.
#include <malloc.h>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include <CLI/CLI.hpp>
#include <cstdio>
#include <exception>
#include <string>
#include <utility>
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
  // The subcommands (CLI11): each parses its own options (cli/args.h) from what follows its name.
  using Run = int (*)(const std::vector<std::string>&);
  const std::pair<const char*, Run> commands[] = {
      {"inspect", deltavol::cli::RunInspect}, {"run", deltavol::cli::RunRun},
      {"synth", deltavol::cli::RunSynth},     {"settings", deltavol::cli::RunSettings},
      {"submit", deltavol::cli::RunSubmit},   {"watch", deltavol::cli::RunWatch},
      {"get", deltavol::cli::RunGet},         {"fetch", deltavol::cli::RunFetch},
      {"cancel", deltavol::cli::RunCancel},   {"list", deltavol::cli::RunList},
      {"health", deltavol::cli::RunHealth},   {"capabilities", deltavol::cli::RunCapabilities},
      {"batch", deltavol::cli::RunBatch}};
  CLI::App app("deltavol", "deltavol");
  app.set_help_flag();  // --help: kUsage above
  app.require_subcommand(1, 1);
  for (const auto& [name, run] : commands) {
    CLI::App* sub = app.add_subcommand(name);
    sub->set_help_flag();   // each command's own --help (cli/args.h)
    sub->prefix_command();  // everything after the name is the command's
    sub->allow_extras();
  }
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError&) {
    std::fprintf(stderr, "deltavol: unknown command '%s'\n\n%s", args[0].c_str(), kUsage);
    return deltavol::cli::kExitBadInput;
  }
  try {
    for (const auto& [name, run] : commands) {
      CLI::App* sub = app.get_subcommand(name);
      if (!sub->parsed()) continue;
      std::vector<std::string> sub_args{name};
      for (const std::string& a : sub->remaining()) sub_args.push_back(a);
      return run(sub_args);
    }
  } catch (const std::exception& e) {
    // Third-party code (TBB, Embree, std::bad_alloc) is caught once, here.
    spdlog::error("internal error: {}", e.what());
    return deltavol::cli::kExitFailure;
  }
  return deltavol::cli::kExitFailure;  // (require_subcommand: one of them was parsed)
}
