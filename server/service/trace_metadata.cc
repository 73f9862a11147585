#include "service/trace_metadata.h"

#include <string_view>

#include "trace/trace_context.h"

namespace deltavol::server {

v1::TraceContext TraceOf(const grpc::CallbackServerContext& ctx, bool make_up) {
  v1::TraceContext t;
  const auto& md = ctx.client_metadata();
  if (auto it = md.find(trace::kRequestIdKey); it != md.end()) {
    const std::string_view v(it->second.data(), it->second.size());
    if (trace::ValidRequestId(v)) t.set_request_id(std::string(v));
  }
  if (auto it = md.find(trace::kTraceparentKey); it != md.end()) {
    const std::string_view v(it->second.data(), it->second.size());
    if (trace::ValidTraceparent(v)) t.set_traceparent(std::string(v));
  }
  if (make_up && t.request_id().empty()) t.set_request_id(trace::NewRequestId());
  if (make_up && t.traceparent().empty()) t.set_traceparent(trace::NewTraceparent());
  return t;
}

LogFields FieldsOf(const v1::TraceContext& trace, const std::string& job_id) {
  return {job_id, trace.request_id(), trace.traceparent()};
}

}  // namespace deltavol::server
