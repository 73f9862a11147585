// The one place where proto meets engine types: pipeline settings both ways, engine Status to
// grpc::Status (the codes are numerically equal), and the job's result-cache key.
#pragma once

#include <grpcpp/grpcpp.h>

#include <string>

#include "common/status.h"
#include "deltavol/v1/jobs.pb.h"
#include "deltavol/v1/settings.pb.h"
#include "pipeline/pipeline.h"
#include "pipeline/repair.h"

namespace deltavol::server {

// Unset proto fields keep the engine defaults. INVALID_ARGUMENT for an unknown enum value or a
// value out of range (pipeline::ValidateSettings), naming the setting.
StatusOr<pipeline::PipelineSettings> SettingsFromProto(const v1::PipelineSettings& proto);
// Every field set (the effective settings).
v1::PipelineSettings SettingsToProto(const pipeline::PipelineSettings& settings);

grpc::Status ToGrpc(const Status& status);

// sha256 over the inputs (digests, names, formats, initial transform) and the effective
// settings (without threads: results do not depend on them) and the pipeline version.
std::string CacheKey(const v1::SubmitRequest& request, const pipeline::PipelineSettings& settings);

// Mesh and scan formats of a request ("" = auto). INVALID_ARGUMENT for an unknown name.
StatusOr<io::MeshFormat> MeshFormatOf(const v1::SubmitRequest& request);
StatusOr<io::CloudFormat> ScanFormatOf(const v1::SubmitRequest& request);
// The request's initial transform: none, or 16 numbers forming a rigid transform.
StatusOr<std::optional<registration::Transform>> InitialTransformOf(
    const v1::SubmitRequest& request);

// Summary of a job output into the proto result (report_json and counts; outputs are added by
// the caller once stored).
void ResultToProto(const pipeline::RepairOutput& output, v1::JobResult* result);

}  // namespace deltavol::server
