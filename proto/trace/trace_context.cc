#include "trace/trace_context.h"

#include <random>

namespace deltavol::trace {
namespace {

bool LowerHex(std::string_view s) {
  for (char c : s) {
    if (!((c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'))) return false;
  }
  return true;
}

bool AllZeros(std::string_view s) { return s.find_first_not_of('0') == std::string_view::npos; }

std::string RandomHex(int bytes) {
  static constexpr char kHex[] = "0123456789abcdef";
  std::random_device rd;  // the kernel's generator: ids from two daemons never collide by seed
  std::string out;
  while (static_cast<int>(out.size()) < 2 * bytes) {
    const unsigned v = rd();
    for (int k = 0; k < 8 && static_cast<int>(out.size()) < 2 * bytes; ++k) {
      out.push_back(kHex[(v >> (4 * k)) & 15]);
    }
  }
  return out;
}

}  // namespace

bool ValidTraceparent(std::string_view v) {
  // version "-" trace-id "-" parent-id "-" flags: 2 + 1 + 32 + 1 + 16 + 1 + 2 = 55 characters.
  if (v.size() < 55 || v[2] != '-' || v[35] != '-' || v[52] != '-') return false;
  const std::string_view version = v.substr(0, 2), trace_id = v.substr(3, 32),
                         parent_id = v.substr(36, 16), flags = v.substr(53, 2);
  if (!LowerHex(version) || version == "ff" || !LowerHex(trace_id) || !LowerHex(parent_id) ||
      !LowerHex(flags) || AllZeros(trace_id) || AllZeros(parent_id)) {
    return false;
  }
  if (version == "00") return v.size() == 55;
  return v.size() == 55 || v[55] == '-';
}

bool ValidRequestId(std::string_view v) {
  if (v.empty() || v.size() > 128) return false;
  for (char c : v) {
    if (c <= ' ' || c > '~') return false;
  }
  return true;
}

std::string NewTraceparent() { return "00-" + RandomHex(16) + "-" + RandomHex(8) + "-01"; }

std::string NewRequestId() { return RandomHex(16); }

std::string TraceId(std::string_view traceparent) {
  return ValidTraceparent(traceparent) ? std::string(traceparent.substr(3, 32)) : std::string();
}

}  // namespace deltavol::trace
