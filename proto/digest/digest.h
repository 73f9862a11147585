// Blob digests (deltavol.v1.Digest): SHA-256 hex + size, shared by the daemon and its clients.
#pragma once

#include <memory>
#include <string>
#include <string_view>

#include "common/status.h"
#include "deltavol/v1/cas.pb.h"

namespace deltavol::digest {

// Incremental SHA-256 (OpenSSL libcrypto). Not thread-safe; one per stream.
class Sha256 {
 public:
  Sha256();
  ~Sha256();
  Sha256(const Sha256&) = delete;
  Sha256& operator=(const Sha256&) = delete;
  void Update(std::string_view data);
  std::string FinalHex();  // 64 lowercase hex characters; the object is reset afterwards

 private:
  struct Ctx;
  std::unique_ptr<Ctx> ctx_;
};

std::string Sha256Hex(std::string_view data);
v1::Digest DigestOf(std::string_view data);

// INVALID_ARGUMENT unless hash is 64 lowercase hex characters and 0 <= size_bytes <= max_size.
Status Validate(const v1::Digest& d, int64_t max_size);

// "<hash>/<size>": in messages and as a map key.
std::string ToString(const v1::Digest& d);
bool operator==(const v1::Digest& a, const v1::Digest& b);

}  // namespace deltavol::digest
