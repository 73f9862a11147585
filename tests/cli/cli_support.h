// Runs the deltavol binary for end-to-end tests.
#pragma once

#include <string>

namespace deltavol::testing {

struct CliRun {
  int exit_code;
  std::string out;  // stdout, then "[stderr]" and stderr
};

CliRun Deltavol(const std::string& args);

}  // namespace deltavol::testing
