// Runs the deltavol binary for end-to-end tests.
#pragma once

#include <string>

namespace deltavol::testing {

struct CliRun {
  int exit_code;
  std::string out;  // stdout, then "[stderr]" and stderr
  std::string stdout_text;
  std::string stderr_text;
};

CliRun Deltavol(const std::string& args);

}  // namespace deltavol::testing
