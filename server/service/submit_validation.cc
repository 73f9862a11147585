#include "service/submit_validation.h"

#include <string>

#include "digest/digest.h"
#include "queue/scheduler.h"
#include "service/convert.h"

namespace deltavol::server {
namespace {

Status ValidateLabels(const google::protobuf::Map<std::string, std::string>& labels) {
  if (labels.size() > 32) return InvalidArgumentError("at most 32 labels per job");
  for (const auto& [k, v] : labels) {
    bool ok = !k.empty() && k.size() <= 63;
    for (char c : k) {
      ok = ok &&
           ((c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' || c == '.' || c == '-');
    }
    if (!ok)
      return InvalidArgumentError("label key '" + k.substr(0, 80) +
                                  "' must match [a-z0-9_.-]{1,63}");
    if (v.size() > 256) return InvalidArgumentError("label '" + k + "': value longer than 256");
  }
  return OkStatus();
}

}  // namespace

StatusOr<pipeline::PipelineSettings> ValidateSubmit(const v1::SubmitRequest& req,
                                                    uint64_t max_blob_bytes) {
  if (!req.has_mesh() || !req.has_scan()) {
    return InvalidArgumentError("mesh and scan digests are required");
  }
  DELTAVOL_RETURN_IF_ERROR(digest::Validate(req.mesh(), max_blob_bytes));
  DELTAVOL_RETURN_IF_ERROR(digest::Validate(req.scan(), max_blob_bytes));
  DELTAVOL_ASSIGN_OR_RETURN(auto settings, SettingsFromProto(req.settings()));
  if (auto f = MeshFormatOf(req); !f.ok()) return f.status();
  if (auto f = ScanFormatOf(req); !f.ok()) return f.status();
  if (auto t = InitialTransformOf(req); !t.ok()) return t.status();
  if (req.priority() < -100 || req.priority() > 100) {
    return InvalidArgumentError("priority must be in [-100, 100]");
  }
  if (req.request_id().size() > 128) return InvalidArgumentError("request_id longer than 128");
  // The same bound as --job-timeout: a deadline past it would overflow the clock.
  if (req.timeout_seconds() < 0 || req.timeout_seconds() > kMaxTimeoutSeconds) {
    return InvalidArgumentError("timeout_seconds must be in [0, " +
                                std::to_string(kMaxTimeoutSeconds) + "] (0 = the default)");
  }
  if (req.mesh_name().size() > 1024 || req.scan_name().size() > 1024) {
    return InvalidArgumentError("mesh_name / scan_name longer than 1024");
  }
  DELTAVOL_RETURN_IF_ERROR(ValidateLabels(req.labels()));
  return settings;
}

}  // namespace deltavol::server
