// Subcommands of the `deltavol` command-line tool.
#pragma once

#include <string>
#include <vector>

namespace deltavol::cli {

// Exit codes shared by every subcommand (documented in `deltavol --help` and docs/cli.md).
inline constexpr int kExitOk = 0;
inline constexpr int kExitFailure = 1;      // internal error
inline constexpr int kExitBadInput = 2;     // bad arguments or unreadable / invalid input files
inline constexpr int kExitMismatch = 3;     // the scan does not match the part
inline constexpr int kExitCancelled = 4;    // interrupted (SIGINT / SIGTERM), or job cancelled
inline constexpr int kExitUnavailable = 5;  // server unreachable, busy or too slow (after retries)
inline constexpr int kExitDenied = 6;       // no valid token, or its role may not do this

// argv[0] is the subcommand name.
int RunInspect(const std::vector<std::string>& argv);
int RunRun(const std::vector<std::string>& argv);
int RunSynth(const std::vector<std::string>& argv);
int RunSettings(const std::vector<std::string>& argv);  // settings_cmd.cc
// Commands that talk to deltavold (remote.cc).
int RunSubmit(const std::vector<std::string>& argv);
int RunWatch(const std::vector<std::string>& argv);
int RunGet(const std::vector<std::string>& argv);
int RunFetch(const std::vector<std::string>& argv);
int RunCancel(const std::vector<std::string>& argv);
int RunList(const std::vector<std::string>& argv);
int RunHealth(const std::vector<std::string>& argv);
int RunCapabilities(const std::vector<std::string>& argv);
int RunBatch(const std::vector<std::string>& argv);  // batch.cc

}  // namespace deltavol::cli
