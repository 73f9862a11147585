#include "cli/cli_support.h"

#include <sys/wait.h>

#include <cstdio>

#include "io/file_buffer.h"
#include "support/shapes.h"

namespace deltavol::testing {

CliRun Deltavol(const std::string& args) {
  const std::string err = TempPath("stderr.txt");
  const std::string cmd = std::string(DELTAVOL_BIN) + " " + args + " 2>" + err;
  FILE* p = popen(cmd.c_str(), "r");
  CliRun r{-1, "", "", ""};
  char buf[4096];
  size_t n;
  while ((n = fread(buf, 1, sizeof(buf), p)) > 0) r.out.append(buf, n);
  const int status = pclose(p);
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.stdout_text = r.out;
  auto e = io::ReadFile(err, 1 << 20);
  if (e.ok()) r.stderr_text = std::string(e->view());
  r.out += "\n[stderr]\n" + r.stderr_text;
  return r;
}

}  // namespace deltavol::testing
