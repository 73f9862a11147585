// The flags of one deltavol subcommand, parsed by CLI11: "--name value", "--name=value" and
// boolean "--flag". Unknown options (single-dash ones too) and operands beyond those a command
// takes are errors (exit code 2), never silently ignored. A flag given twice keeps its last value.
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "common/status.h"

namespace deltavol::cli {

class Args {
 public:
  // `value_flags` take a value, `bool_flags` do not (names without the leading "--"); at most
  // `max_operands` operands (arguments that are no option). argv[0] is the subcommand name.
  // INVALID_ARGUMENT naming the offending argument otherwise.
  static StatusOr<Args> Parse(const std::vector<std::string>& argv,
                              const std::set<std::string>& value_flags,
                              const std::set<std::string>& bool_flags, size_t max_operands = 0);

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
