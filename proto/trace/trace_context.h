// Request correlation carried in gRPC metadata from the client to the daemon, and into every
// log line about a job (deltavold --log-format json):
//   "traceparent"  W3C Trace Context (https://www.w3.org/TR/trace-context/):
//                  "00-<32 hex trace id>-<16 hex parent id>-<2 hex flags>", lower case;
//   "x-request-id" the client's id of its request (1-128 printable ASCII characters, no spaces).
// The daemon keeps valid values and makes up the others (a new trace, a new request id), as the
// W3C recommendation says a receiver restarts a trace it cannot parse.
#pragma once

#include <string>
#include <string_view>

namespace deltavol::trace {

inline constexpr char kTraceparentKey[] = "traceparent";
inline constexpr char kRequestIdKey[] = "x-request-id";

// True for a version-00 traceparent whose trace id and parent id are not all zeros (and for a
// later version's first 55 characters followed by nothing or '-', as the spec asks).
bool ValidTraceparent(std::string_view value);
bool ValidRequestId(std::string_view value);

// A new trace (random trace id and parent id, flags 01 = sampled).
std::string NewTraceparent();
// A random request id of 32 hex digits.
std::string NewRequestId();
// The trace id of a valid traceparent (characters 3-34), else "".
std::string TraceId(std::string_view traceparent);

}  // namespace deltavol::trace
