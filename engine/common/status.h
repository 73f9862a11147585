// Status and StatusOr: the error model of the engine.
//
// Engine functions never throw across their public interface. They return a Status (or a
// StatusOr<T>) carrying the most specific code. The numeric values equal grpc::StatusCode so
// that server/service/convert.* maps them 1:1 without a table (see Envoy's STYLE.md: errors are
// values, exceptions are caught once at the job boundary).
#pragma once

#include <optional>
#include <string>
#include <utility>
#include <variant>

namespace deltavol {

enum class StatusCode : int {
  kOk = 0,
  kCancelled = 1,
  kUnknown = 2,
  kInvalidArgument = 3,
  kDeadlineExceeded = 4,
  kNotFound = 5,
  kAlreadyExists = 6,
  kPermissionDenied = 7,
  kResourceExhausted = 8,
  kFailedPrecondition = 9,
  kAborted = 10,
  kOutOfRange = 11,
  kUnimplemented = 12,
  kInternal = 13,
  kUnavailable = 14,
  kDataLoss = 15,
  kUnauthenticated = 16,
};

// Short upper-case name of a code, e.g. "INVALID_ARGUMENT" (same spelling as gRPC).
const char* StatusCodeName(StatusCode code);

class [[nodiscard]] Status {
 public:
  Status() = default;  // OK
  Status(StatusCode code, std::string message) : code_(code), message_(std::move(message)) {}

  bool ok() const { return code_ == StatusCode::kOk; }
  StatusCode code() const { return code_; }
  const std::string& message() const { return message_; }
  // "INVALID_ARGUMENT: message", or "OK".
  std::string ToString() const;

 private:
  StatusCode code_ = StatusCode::kOk;
  std::string message_;
};

inline Status OkStatus() { return Status(); }
inline Status InvalidArgumentError(std::string m) {
  return Status(StatusCode::kInvalidArgument, std::move(m));
}
inline Status NotFoundError(std::string m) { return Status(StatusCode::kNotFound, std::move(m)); }
inline Status FailedPreconditionError(std::string m) {
  return Status(StatusCode::kFailedPrecondition, std::move(m));
}
inline Status ResourceExhaustedError(std::string m) {
  return Status(StatusCode::kResourceExhausted, std::move(m));
}
inline Status OutOfRangeError(std::string m) {
  return Status(StatusCode::kOutOfRange, std::move(m));
}
inline Status CancelledError(std::string m) { return Status(StatusCode::kCancelled, std::move(m)); }
inline Status InternalError(std::string m) { return Status(StatusCode::kInternal, std::move(m)); }
inline Status UnimplementedError(std::string m) {
  return Status(StatusCode::kUnimplemented, std::move(m));
}

// Prints "StatusOr accessed without a value: <status>" to stderr and aborts (a programming
// error: the caller did not check ok()).
[[noreturn]] void AbortOnStatusOrAccess(const Status& status);

// A value or a non-OK Status. Constructing from an OK Status is a programming error and is
// turned into an INTERNAL error rather than undefined behaviour. value() without a value aborts
// with the status in every build; operator* and -> check in debug builds (NDEBUG unset).
template <typename T>
class [[nodiscard]] StatusOr {
 public:
  StatusOr(T value) : value_(std::move(value)) {}  // NOLINT(runtime/explicit)
  StatusOr(Status status) {                        // NOLINT(runtime/explicit)
    if (status.ok()) status = InternalError("StatusOr constructed from an OK status");
    status_ = std::move(status);
  }

  bool ok() const { return value_.has_value(); }
  const Status& status() const { return status_; }
  T& value() & { return Checked(); }
  const T& value() const& { return Checked(); }
  T&& value() && { return std::move(Checked()); }
  T& operator*() & { return Debug(); }
  const T& operator*() const& { return Debug(); }
  T* operator->() { return &Debug(); }
  const T* operator->() const { return &Debug(); }

 private:
  T& Checked() {
    if (!value_) AbortOnStatusOrAccess(status_);
    return *value_;
  }
  const T& Checked() const {
    if (!value_) AbortOnStatusOrAccess(status_);
    return *value_;
  }
#ifdef NDEBUG
  T& Debug() { return *value_; }
  const T& Debug() const { return *value_; }
#else
  T& Debug() { return Checked(); }
  const T& Debug() const { return Checked(); }
#endif

  std::optional<T> value_;
  Status status_;
};

}  // namespace deltavol

// Propagates a non-OK Status from an expression returning Status.
#define DELTAVOL_RETURN_IF_ERROR(expr)       \
  do {                                       \
    ::deltavol::Status _dv_status = (expr);  \
    if (!_dv_status.ok()) return _dv_status; \
  } while (0)

#define DELTAVOL_CONCAT_INNER(a, b) a##b
#define DELTAVOL_CONCAT(a, b) DELTAVOL_CONCAT_INNER(a, b)
#define DELTAVOL_ASSIGN_OR_RETURN_IMPL(tmp, lhs, expr) \
  auto tmp = (expr);                                   \
  if (!tmp.ok()) return tmp.status();                  \
  lhs = std::move(tmp).value()
// `DELTAVOL_ASSIGN_OR_RETURN(auto mesh, ReadMesh(path));`
#define DELTAVOL_ASSIGN_OR_RETURN(lhs, expr) \
  DELTAVOL_ASSIGN_OR_RETURN_IMPL(DELTAVOL_CONCAT(_dv_statusor_, __LINE__), lhs, expr)
