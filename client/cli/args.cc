#include "cli/args.h"

#include <CLI/CLI.hpp>
#include <charconv>
#include <cmath>
#include <memory>

namespace deltavol::cli {
namespace {

// "unknown option -o; unexpected operand x"
std::string Unexpected(const std::vector<std::string>& args) {
  std::string out;
  for (const std::string& arg : args) {
    if (!out.empty()) out += "; ";
    out += (arg.size() > 1 && arg[0] == '-' ? "unknown option " : "unexpected operand ") + arg;
  }
  return out;
}

}  // namespace

StatusOr<Args> Args::Parse(const std::vector<std::string>& argv,
                           const std::set<std::string>& value_flags,
                           const std::set<std::string>& bool_flags, size_t max_operands) {
  CLI::App app("", argv.empty() ? "deltavol" : argv[0]);
  app.set_help_flag();  // each command's --help is one of its bool flags (its own text)
  std::map<std::string, std::string> values;
  std::map<std::string, bool> switches;  // "--json" or "--json=true" is true, "--json=false" false
  std::map<std::string, CLI::Option*> given;
  for (const std::string& f : value_flags) {
    given[f] = app.add_option("--" + f, values[f])
                   ->multi_option_policy(CLI::MultiOptionPolicy::TakeLast)
                   ->allow_extra_args(false);
  }
  for (const std::string& f : bool_flags) {
    given[f] =
        app.add_flag("--" + f, switches[f])->multi_option_policy(CLI::MultiOptionPolicy::TakeLast);
  }
  Args a;
  if (max_operands > 0) {
    app.add_option("operands", a.positional_);
  }
  std::vector<const char*> cargv;
  for (const std::string& arg : argv) cargv.push_back(arg.c_str());
  try {
    app.parse(static_cast<int>(cargv.size()), cargv.data());
  } catch (const CLI::ExtrasError&) {
    return InvalidArgumentError(Unexpected(app.remaining()) + " (see --help)");
  } catch (const CLI::ArgumentMismatch& e) {  // "--out: 1 required TEXT missing"
    const std::string what = e.what();
    return InvalidArgumentError(what.substr(0, what.find(':')) + " needs a value (see --help)");
  } catch (const CLI::ParseError& e) {
    return InvalidArgumentError(std::string(e.what()) + " (see --help)");
  }
  if (a.positional_.size() > max_operands) {
    std::vector<std::string> extra(a.positional_.begin() + max_operands, a.positional_.end());
    return InvalidArgumentError(Unexpected(extra) + " (it takes at most " +
                                std::to_string(max_operands) + "; see --help)");
  }
  for (const auto& [name, option] : given) {
    if (option->count() == 0) continue;
    if (bool_flags.count(name) && !switches[name]) continue;  // --flag=false
    a.values_[name] = bool_flags.count(name) ? "true" : values[name];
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
