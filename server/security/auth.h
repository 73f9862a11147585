// Who may call what: bearer tokens from a token file, each with a name and a role, checked by
// every handler before it does anything (gRPC's AuthMetadataProcessor cannot be used: it aborts
// on insecure credentials, and loopback may stay plaintext).
//
// Token file (--token-file), one token per line, '#' starts a comment:
//   <name> <role> sha256:<64 hex digits of SHA-256 of the token>
// name: 1-64 of [A-Za-z0-9._@-]; role: submit, read or admin. The file holds hashes only; the
// token itself is what a client sends as "authorization: Bearer <token>" (scripts/new-token.sh
// makes one). Names and hashes are unique.
#pragma once

#include <grpcpp/grpcpp.h>

#include <memory>
#include <mutex>
#include <string>
#include <unordered_map>

#include "common/status.h"

namespace deltavol::server {

// submit: upload blobs, submit jobs, and get, watch or cancel its own jobs;
// read: get, watch and list every job, read blobs; admin: everything.
enum class Role { kSubmit, kRead, kAdmin };

const char* RoleName(Role role);

struct Identity {
  std::string name;  // token name; without tokens the client certificate's CN, or "anonymous"
  Role role = Role::kAdmin;
};

// What a call does (the role table above).
enum class Action {
  kUpload,        // FindMissing, Write, QueryWriteStatus
  kReadBlob,      // Read
  kSubmit,        // Submit
  kReadJob,       // Get, Watch: submit only its own
  kList,          // List
  kCancel,        // Cancel: submit only its own
  kCapabilities,  // Capabilities: every role
};

// name -> identity and hash -> name of a parsed token file.
struct TokenTable {
  std::unordered_map<std::string, Identity> by_hash;  // key: 64 lowercase hex digits
};

// INVALID_ARGUMENT naming `source` and the line for a malformed line, an unknown role, a
// repeated name or hash; an empty table (no token at all) is an error too.
StatusOr<TokenTable> ParseTokenFile(const std::string& text, const std::string& source);

class Authenticator {
 public:
  // token_file "" = no token check (every caller is an admin). INVALID_ARGUMENT for an
  // unreadable or malformed file.
  static StatusOr<std::shared_ptr<Authenticator>> Open(const std::string& token_file);

  bool enabled() const { return !path_.empty(); }
  const std::string& path() const { return path_; }
  // Reads the token file again (SIGHUP); on an error the current tokens stay. Thread-safe.
  Status Reload();
  int tokens() const;

  // The caller of `ctx`: UNAUTHENTICATED ("missing or invalid credentials", nothing more) when
  // tokens are on and the call has no valid "authorization: Bearer" token.
  StatusOr<Identity> Authenticate(const grpc::ServerContextBase& ctx) const;

  // OK when `who` may do `action` (on a job submitted by `owner`, for kReadJob and kCancel);
  // PERMISSION_DENIED ("permission denied") otherwise.
  static Status Authorize(const Identity& who, Action action, const std::string& owner = "");

  // Authenticate + Allow.
  StatusOr<Identity> Check(const grpc::CallbackServerContext& ctx, Action action,
                           const std::string& owner = "") const;
  // Authorize for an identity already authenticated, logging a refusal (peer, action, the
  // identity; never the token).
  static Status Allow(const grpc::CallbackServerContext& ctx, const Identity& who, Action action,
                      const std::string& owner = "");

 private:
  explicit Authenticator(std::string path) : path_(std::move(path)) {}

  const std::string path_;
  mutable std::mutex mu_;
  std::shared_ptr<const TokenTable> table_;
};

// The whole of a small configuration file (a token file, a PEM file; at most 1 MiB) for the
// daemon's options: INVALID_ARGUMENT "<path>: cannot read the <what>: <why>" otherwise.
StatusOr<std::string> ReadOptionFile(const std::string& path, const std::string& what);

// True for 127.0.0.0/8, [::1], localhost and unix: addresses (host:port or gRPC URI form).
bool IsLoopbackAddress(const std::string& listen);

}  // namespace deltavol::server
