#include "cli/args.h"

#include <charconv>
#include <cmath>

namespace deltavol::cli {

StatusOr<Args> Args::Parse(const std::vector<std::string>& argv,
                           const std::set<std::string>& value_flags,
                           const std::set<std::string>& bool_flags) {
  Args a;
  for (size_t i = 1; i < argv.size(); ++i) {
    const std::string& arg = argv[i];
    if (arg.rfind("--", 0) != 0 || arg == "--") {
      a.positional_.push_back(arg);
      continue;
    }
    std::string name = arg.substr(2), value;
    const size_t eq = name.find('=');
    const bool inline_value = eq != std::string::npos;
    if (inline_value) {
      value = name.substr(eq + 1);
      name = name.substr(0, eq);
    }
    if (bool_flags.count(name)) {
      if (inline_value) return InvalidArgumentError("--" + name + " takes no value");
      a.values_[name] = "true";
    } else if (value_flags.count(name)) {
      if (!inline_value) {
        if (i + 1 >= argv.size()) return InvalidArgumentError("--" + name + " needs a value");
        value = argv[++i];
      }
      a.values_[name] = value;
    } else {
      return InvalidArgumentError("unknown option --" + name + " (see --help)");
    }
  }
  return a;
}

std::optional<std::string> Args::Get(const std::string& flag) const {
  auto it = values_.find(flag);
  if (it == values_.end()) return std::nullopt;
  return it->second;
}

StatusOr<double> Args::GetDouble(const std::string& flag, double fallback) const {
  auto v = Get(flag);
  if (!v) return fallback;
  double d;
  auto res = std::from_chars(v->data(), v->data() + v->size(), d);
  if (res.ec != std::errc() || res.ptr != v->data() + v->size() || !std::isfinite(d)) {
    return InvalidArgumentError("--" + flag + ": '" + *v + "' is not a number");
  }
  return d;
}

StatusOr<uint64_t> Args::GetUint(const std::string& flag, uint64_t fallback) const {
  auto v = Get(flag);
  if (!v) return fallback;
  uint64_t d;
  auto res = std::from_chars(v->data(), v->data() + v->size(), d);
  if (res.ec != std::errc() || res.ptr != v->data() + v->size()) {
    return InvalidArgumentError("--" + flag + ": '" + *v + "' is not a non-negative integer");
  }
  return d;
}

}  // namespace deltavol::cli
