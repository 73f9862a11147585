// Everything about a SubmitRequest that can be checked before it is queued (the blobs' presence
// aside): digests, settings, formats, initial transform, priority, timeout, names and labels. A
// request that passes fails later only on the content of its files.
#pragma once

#include <cstdint>

#include "common/status.h"
#include "deltavol/v1/jobs.pb.h"
#include "pipeline/pipeline.h"

namespace deltavol::server {

// The request's effective pipeline settings, or INVALID_ARGUMENT naming the first field at fault.
// `max_blob_bytes`: the largest blob the daemon takes (a digest claiming more is refused).
StatusOr<pipeline::PipelineSettings> ValidateSubmit(const v1::SubmitRequest& req,
                                                    uint64_t max_blob_bytes);

}  // namespace deltavol::server
