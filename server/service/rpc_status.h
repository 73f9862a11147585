// grpc::Status values that carry google.rpc error details (RetryInfo, PreconditionFailure, ...).
#pragma once

#include <grpcpp/grpcpp.h>

#include <string>

#include "google/rpc/error_details.pb.h"
#include "google/rpc/status.pb.h"

namespace deltavol::server {

// A grpc::Status carrying a google.rpc.Status with one detail message.
template <typename Detail>
grpc::Status WithDetail(grpc::StatusCode code, const std::string& message, const Detail& detail) {
  google::rpc::Status s;
  s.set_code(code);
  s.set_message(message);
  s.add_details()->PackFrom(detail);
  return grpc::Status(code, message, s.SerializeAsString());
}

// RESOURCE_EXHAUSTED with RetryInfo: the client's retry loop waits `retry_s` and tries again.
inline grpc::Status RetryLater(const std::string& message, int retry_s) {
  google::rpc::RetryInfo retry;
  retry.mutable_retry_delay()->set_seconds(retry_s);
  return WithDetail(grpc::StatusCode::RESOURCE_EXHAUSTED, message, retry);
}

}  // namespace deltavol::server
