#include "digest/digest.h"

#include <openssl/evp.h>

#include <stdexcept>

namespace deltavol::digest {

struct Sha256::Ctx {
  EVP_MD_CTX* md = nullptr;
};

Sha256::Sha256() : ctx_(std::make_unique<Ctx>()) {
  ctx_->md = EVP_MD_CTX_new();
  if (ctx_->md == nullptr || EVP_DigestInit_ex(ctx_->md, EVP_sha256(), nullptr) != 1) {
    throw std::runtime_error("OpenSSL: cannot initialise SHA-256");
  }
}

Sha256::~Sha256() { EVP_MD_CTX_free(ctx_->md); }

void Sha256::Update(std::string_view data) {
  if (!data.empty()) EVP_DigestUpdate(ctx_->md, data.data(), data.size());
}

std::string Sha256Hex(std::string_view data) {
  Sha256 h;
  h.Update(data);
  return h.FinalHex();
}

std::string Sha256::FinalHex() {
  unsigned char md[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  EVP_DigestFinal_ex(ctx_->md, md, &len);
  EVP_DigestInit_ex(ctx_->md, EVP_sha256(), nullptr);
  static constexpr char kHex[] = "0123456789abcdef";
  std::string out(2 * len, '0');
  for (unsigned int i = 0; i < len; ++i) {
    out[2 * i] = kHex[md[i] >> 4];
    out[2 * i + 1] = kHex[md[i] & 15];
  }
  return out;
}

v1::Digest DigestOf(std::string_view data) {
  v1::Digest d;
  d.set_hash(Sha256Hex(data));
  d.set_size_bytes(static_cast<int64_t>(data.size()));
  return d;
}

Status Validate(const v1::Digest& d, int64_t max_size) {
  const std::string& h = d.hash();
  bool hex = h.size() == 64;
  for (char c : h) hex = hex && ((c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'));
  if (!hex)
    return InvalidArgumentError("digest hash must be 64 lowercase hex characters, got '" +
                                h.substr(0, 80) + "'");
  if (d.size_bytes() < 0) return InvalidArgumentError("digest size_bytes must be >= 0");
  if (d.size_bytes() > max_size) {
    return InvalidArgumentError("blob " + ToString(d) + " is larger than the server's limit of " +
                                std::to_string(max_size) + " bytes (--max-blob-bytes)");
  }
  return OkStatus();
}

std::string ToString(const v1::Digest& d) {
  return d.hash() + "/" + std::to_string(d.size_bytes());
}

bool operator==(const v1::Digest& a, const v1::Digest& b) {
  return a.hash() == b.hash() && a.size_bytes() == b.size_bytes();
}

}  // namespace deltavol::digest
