// The request correlation of a call: its "x-request-id" and "traceparent" metadata
// (proto/trace/trace_context.h), as log fields and as a job's TraceContext.
#pragma once

#include <grpcpp/grpcpp.h>

#include "common/log.h"
#include "deltavol/v1/jobs.pb.h"

namespace deltavol::server {

// The call's valid values; with `make_up`, a new request id and a new trace where a value is
// absent or invalid (a job always has both), else those stay empty.
v1::TraceContext TraceOf(const grpc::CallbackServerContext& ctx, bool make_up);

// Log fields of a call (no job id) or of a job.
LogFields FieldsOf(const v1::TraceContext& trace, const std::string& job_id = "");

}  // namespace deltavol::server
