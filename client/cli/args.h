// Minimal command-line flag parsing for the deltavol subcommands: "--name value", "--name=value"
// and boolean "--flag". Unknown flags are an error (exit code 2), never silently ignored.
#pragma once

#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "common/status.h"

namespace deltavol::cli {

class Args {
 public:
  // `value_flags` take a value, `bool_flags` do not. argv[0] is the subcommand name.
  static StatusOr<Args> Parse(const std::vector<std::string>& argv,
                              const std::set<std::string>& value_flags,
                              const std::set<std::string>& bool_flags);

  bool Has(const std::string& flag) const { return values_.count(flag) > 0; }
  std::optional<std::string> Get(const std::string& flag) const;
  StatusOr<double> GetDouble(const std::string& flag, double fallback) const;
  StatusOr<uint64_t> GetUint(const std::string& flag, uint64_t fallback) const;
  const std::vector<std::string>& positional() const { return positional_; }

 private:
  std::map<std::string, std::string> values_;
  std::vector<std::string> positional_;
};

}  // namespace deltavol::cli
