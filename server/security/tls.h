// The daemon's TLS: a certificate chain and key (PEM), optionally a CA whose client
// certificates are required (mTLS). The files are checked at start and on every Reload (SIGHUP):
// the chain and the key must parse and match, the CA must parse. A good new set replaces the
// served one within a second, for new connections only (open streams keep theirs); a bad one is
// refused with the reason and the served set stays.
//
// How: gRPC's FileWatcherCertificateProvider reads, every second, three in-memory files
// (memfd, /proc/self/fd/N) that hold the last good set; Reload validates the user's files and
// swaps new memfds in place of the old (dup2), so gRPC sees either set whole, never a torn
// one on disk, and no copy of the key is ever written to a disk.
#pragma once

#include <grpcpp/security/server_credentials.h>

#include <memory>
#include <mutex>
#include <string>

#include "common/status.h"

namespace deltavol::server {

struct TlsFiles {
  std::string cert;       // PEM certificate chain, the server's first
  std::string key;        // PEM private key of the first certificate
  std::string client_ca;  // PEM CA bundle; "" = no client certificates asked for
};

class ServerTls {
 public:
  // INVALID_ARGUMENT naming the file for a missing, unreadable or bad file, a key that does
  // not match the certificate, or an expired certificate.
  static StatusOr<std::unique_ptr<ServerTls>> Open(const TlsFiles& files);
  ~ServerTls();
  ServerTls(const ServerTls&) = delete;
  ServerTls& operator=(const ServerTls&) = delete;

  // Credentials for ServerBuilder::AddListeningPort (mTLS when a client CA is given).
  std::shared_ptr<grpc::ServerCredentials> Credentials() const;
  // Re-reads and checks the files; on an error the served set stays. Thread-safe.
  Status Reload();
  // The served certificate's subject and expiry, for the log.
  std::string Describe() const;

 private:
  explicit ServerTls(TlsFiles files) : files_(std::move(files)) {}
  Status Load();

  const TlsFiles files_;
  mutable std::mutex mu_;
  int cert_fd_ = -1, key_fd_ = -1, ca_fd_ = -1;
  std::string description_;
  std::shared_ptr<grpc::ServerCredentials> credentials_;
};

}  // namespace deltavol::server
