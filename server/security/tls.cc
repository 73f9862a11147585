#include "security/tls.h"

#include <fcntl.h>
#include <grpcpp/security/tls_certificate_provider.h>
#include <grpcpp/security/tls_credentials_options.h>
#include <openssl/bio.h>
#include <openssl/err.h>
#include <openssl/pem.h>
#include <openssl/x509.h>
#include <sys/mman.h>
#include <unistd.h>

#include <memory>
#include <vector>

#include "security/auth.h"

namespace deltavol::server {
namespace {

constexpr unsigned kRefreshSeconds = 1;

struct BioFree {
  void operator()(BIO* b) const { BIO_free(b); }
};
struct X509Free {
  void operator()(X509* x) const { X509_free(x); }
};
struct KeyFree {
  void operator()(EVP_PKEY* k) const { EVP_PKEY_free(k); }
};
using Bio = std::unique_ptr<BIO, BioFree>;
using Cert = std::unique_ptr<X509, X509Free>;

// Every certificate of a PEM text (none if it holds none).
std::vector<Cert> ParseCerts(const std::string& pem) {
  std::vector<Cert> out;
  Bio bio(BIO_new_mem_buf(pem.data(), static_cast<int>(pem.size())));
  while (bio) {
    Cert c(PEM_read_bio_X509(bio.get(), nullptr, nullptr, nullptr));
    if (!c) break;
    out.push_back(std::move(c));
  }
  ERR_clear_error();  // the loop ends on "no start line"
  return out;
}

std::string Subject(X509* c) {
  char buf[512];
  X509_NAME_oneline(X509_get_subject_name(c), buf, sizeof buf);
  return buf;
}

std::string NotAfter(X509* c) {
  Bio bio(BIO_new(BIO_s_mem()));
  ASN1_TIME_print(bio.get(), X509_get0_notAfter(c));
  char* data = nullptr;
  const long n = BIO_get_mem_data(bio.get(), &data);
  return std::string(data, static_cast<size_t>(n));
}

// An in-memory file holding `text`, or -1.
int MemFile(const char* name, const std::string& text) {
  const int fd = ::memfd_create(name, MFD_CLOEXEC);
  if (fd < 0) return -1;
  size_t done = 0;
  while (done < text.size()) {
    const ssize_t n = ::write(fd, text.data() + done, text.size() - done);
    if (n <= 0) {
      ::close(fd);
      return -1;
    }
    done += static_cast<size_t>(n);
  }
  return fd;
}

// Puts `text` behind *fd: a new memfd the first time, else swapped in at the same number.
Status Publish(const char* name, const std::string& text, int* fd) {
  const int fresh = MemFile(name, text);
  if (fresh < 0) return InternalError(std::string("cannot create an in-memory file for ") + name);
  if (*fd < 0) {
    *fd = fresh;
    return OkStatus();
  }
  const int r = ::dup3(fresh, *fd, O_CLOEXEC);
  ::close(fresh);
  if (r < 0) return InternalError(std::string("cannot swap the in-memory ") + name);
  return OkStatus();
}

std::string FdPath(int fd) { return "/proc/self/fd/" + std::to_string(fd); }

}  // namespace

StatusOr<std::unique_ptr<ServerTls>> ServerTls::Open(const TlsFiles& files) {
  if (files.cert.empty() || files.key.empty()) {
    return InvalidArgumentError("TLS needs both --tls-cert and --tls-key");
  }
  std::unique_ptr<ServerTls> tls(new ServerTls(files));
  DELTAVOL_RETURN_IF_ERROR(tls->Load());
  auto provider =
      files.client_ca.empty()
          ? std::make_shared<grpc::experimental::FileWatcherCertificateProvider>(
                FdPath(tls->key_fd_), FdPath(tls->cert_fd_), kRefreshSeconds)
          : std::make_shared<grpc::experimental::FileWatcherCertificateProvider>(
                FdPath(tls->key_fd_), FdPath(tls->cert_fd_), FdPath(tls->ca_fd_), kRefreshSeconds);
  grpc::experimental::TlsServerCredentialsOptions options(provider);
  options.watch_identity_key_cert_pairs();
  if (!files.client_ca.empty()) {
    options.watch_root_certs();
    options.set_cert_request_type(GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY);
  } else {
    options.set_cert_request_type(GRPC_SSL_DONT_REQUEST_CLIENT_CERTIFICATE);
  }
  tls->credentials_ = grpc::experimental::TlsServerCredentials(options);
  if (!tls->credentials_) return InternalError("gRPC refused the TLS credentials");
  return tls;
}

ServerTls::~ServerTls() {
  // The file watcher goes with the credentials (the server that used them is gone by now):
  // only then may the descriptors it reads be closed and their numbers reused.
  credentials_.reset();
  for (int fd : {cert_fd_, key_fd_, ca_fd_}) {
    if (fd >= 0) ::close(fd);
  }
}

std::shared_ptr<grpc::ServerCredentials> ServerTls::Credentials() const { return credentials_; }

Status ServerTls::Reload() { return Load(); }

std::string ServerTls::Describe() const {
  std::lock_guard<std::mutex> lock(mu_);
  return description_;
}

Status ServerTls::Load() {
  DELTAVOL_ASSIGN_OR_RETURN(std::string cert_pem, ReadOptionFile(files_.cert, "certificate"));
  DELTAVOL_ASSIGN_OR_RETURN(std::string key_pem, ReadOptionFile(files_.key, "private key"));
  std::vector<Cert> chain = ParseCerts(cert_pem);
  if (chain.empty()) return InvalidArgumentError(files_.cert + ": holds no PEM certificate");
  Bio key_bio(BIO_new_mem_buf(key_pem.data(), static_cast<int>(key_pem.size())));
  std::unique_ptr<EVP_PKEY, KeyFree> key(
      PEM_read_bio_PrivateKey(key_bio.get(), nullptr, nullptr, nullptr));
  ERR_clear_error();
  if (!key) {
    return InvalidArgumentError(files_.key +
                                ": holds no PEM private key (or it is encrypted: give it "
                                "without a passphrase, readable by this user only)");
  }
  if (X509_check_private_key(chain.front().get(), key.get()) != 1) {
    ERR_clear_error();
    return InvalidArgumentError(files_.key + ": this key does not belong to the certificate in " +
                                files_.cert);
  }
  if (X509_cmp_current_time(X509_get0_notAfter(chain.front().get())) < 0) {
    return InvalidArgumentError(files_.cert + ": the certificate expired on " +
                                NotAfter(chain.front().get()));
  }
  std::string ca_pem;
  if (!files_.client_ca.empty()) {
    DELTAVOL_ASSIGN_OR_RETURN(ca_pem, ReadOptionFile(files_.client_ca, "client CA"));
    if (ParseCerts(ca_pem).empty()) {
      return InvalidArgumentError(files_.client_ca + ": holds no PEM certificate");
    }
  }
  std::lock_guard<std::mutex> lock(mu_);
  // The key first: between the two swaps gRPC may read a new key with the old certificate,
  // which it refuses as a mismatch (and keeps the served pair) until the next read.
  DELTAVOL_RETURN_IF_ERROR(Publish("deltavold-tls-key", key_pem, &key_fd_));
  DELTAVOL_RETURN_IF_ERROR(Publish("deltavold-tls-cert", cert_pem, &cert_fd_));
  if (!files_.client_ca.empty()) {
    DELTAVOL_RETURN_IF_ERROR(Publish("deltavold-tls-client-ca", ca_pem, &ca_fd_));
  }
  description_ = Subject(chain.front().get()) + ", valid until " + NotAfter(chain.front().get()) +
                 (files_.client_ca.empty() ? "" : ", client certificates required");
  return OkStatus();
}

}  // namespace deltavol::server
