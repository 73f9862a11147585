#include "security/auth.h"

#include <set>
#include <sstream>

#include "common/log.h"
#include "digest/digest.h"
#include "io/file_buffer.h"

namespace deltavol::server {
namespace {

constexpr const char* kBearer = "Bearer ";
constexpr size_t kMaxTokenBytes = 4096;

bool ValidName(const std::string& s) {
  if (s.empty() || s.size() > 64) return false;
  for (char c : s) {
    if (!std::isalnum(static_cast<unsigned char>(c)) && c != '.' && c != '_' && c != '@' &&
        c != '-') {
      return false;
    }
  }
  return true;
}

bool ParseRole(const std::string& s, Role* role) {
  if (s == "submit")
    *role = Role::kSubmit;
  else if (s == "read")
    *role = Role::kRead;
  else if (s == "admin")
    *role = Role::kAdmin;
  else
    return false;
  return true;
}

// "sha256:<64 hex>" -> the lowercase hex digits, or "".
std::string ParseHash(const std::string& s) {
  const std::string prefix = "sha256:";
  if (s.rfind(prefix, 0) != 0 || s.size() != prefix.size() + 64) return "";
  std::string hex = s.substr(prefix.size());
  for (char& c : hex) {
    if (!std::isxdigit(static_cast<unsigned char>(c))) return "";
    c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  }
  return hex;
}

const char* ActionName(Action a) {
  switch (a) {
    case Action::kUpload:
      return "upload";
    case Action::kReadBlob:
      return "read blob";
    case Action::kSubmit:
      return "submit";
    case Action::kReadJob:
      return "read job";
    case Action::kList:
      return "list";
    case Action::kCancel:
      return "cancel";
    case Action::kCapabilities:
      return "capabilities";
  }
  return "?";
}

}  // namespace

const char* RoleName(Role role) {
  switch (role) {
    case Role::kSubmit:
      return "submit";
    case Role::kRead:
      return "read";
    case Role::kAdmin:
      return "admin";
  }
  return "?";
}

StatusOr<TokenTable> ParseTokenFile(const std::string& text, const std::string& source) {
  TokenTable table;
  std::set<std::string> names;
  std::istringstream lines(text);
  std::string line;
  int number = 0;
  while (std::getline(lines, line)) {
    ++number;
    if (auto hash = line.find('#'); hash != std::string::npos) line.resize(hash);
    std::istringstream fields(line);
    std::string name, role_name, hash_field, extra;
    if (!(fields >> name)) continue;  // blank or comment
    const std::string where = source + ":" + std::to_string(number) + ": ";
    if (!(fields >> role_name >> hash_field) || (fields >> extra)) {
      return InvalidArgumentError(where + "expected '<name> <role> sha256:<hex>'");
    }
    Identity id;
    if (!ValidName(name)) {
      return InvalidArgumentError(where + "a name is 1-64 of [A-Za-z0-9._@-]");
    }
    if (!ParseRole(role_name, &id.role)) {
      return InvalidArgumentError(where + "unknown role '" + role_name +
                                  "' (submit, read or admin)");
    }
    const std::string hex = ParseHash(hash_field);
    if (hex.empty()) {
      return InvalidArgumentError(where + "the hash must be sha256: and 64 hex digits");
    }
    if (!names.insert(name).second) {
      return InvalidArgumentError(where + "the name '" + name + "' is given twice");
    }
    id.name = name;
    if (!table.by_hash.emplace(hex, id).second) {
      return InvalidArgumentError(where + "this hash is given twice");
    }
  }
  if (table.by_hash.empty()) return InvalidArgumentError(source + ": holds no token");
  return table;
}

StatusOr<std::shared_ptr<Authenticator>> Authenticator::Open(const std::string& token_file) {
  std::shared_ptr<Authenticator> auth(new Authenticator(token_file));
  if (auth->enabled()) DELTAVOL_RETURN_IF_ERROR(auth->Reload());
  return auth;
}

Status Authenticator::Reload() {
  if (!enabled()) return OkStatus();
  DELTAVOL_ASSIGN_OR_RETURN(std::string text, ReadOptionFile(path_, "token file"));
  DELTAVOL_ASSIGN_OR_RETURN(TokenTable table, ParseTokenFile(text, path_));
  std::lock_guard<std::mutex> lock(mu_);
  table_ = std::make_shared<const TokenTable>(std::move(table));
  return OkStatus();
}

int Authenticator::tokens() const {
  std::lock_guard<std::mutex> lock(mu_);
  return table_ ? static_cast<int>(table_->by_hash.size()) : 0;
}

StatusOr<Identity> Authenticator::Authenticate(const grpc::ServerContextBase& ctx) const {
  if (!enabled()) {
    Identity anyone;
    anyone.name = "anonymous";
    // With mTLS the verified certificate names the caller.
    if (auto auth = ctx.auth_context()) {
      const auto cn = auth->FindPropertyValues("x509_common_name");
      if (!cn.empty()) anyone.name = std::string(cn.front().data(), cn.front().size());
    }
    return anyone;
  }
  const Status denied(StatusCode::kUnauthenticated, "missing or invalid credentials");
  const auto& md = ctx.client_metadata();
  const auto it = md.find("authorization");
  if (it == md.end() || md.count("authorization") != 1) return denied;
  const std::string_view value(it->second.data(), it->second.size());
  if (value.size() > kMaxTokenBytes || value.rfind(kBearer, 0) != 0) return denied;
  const std::string hash = digest::Sha256Hex(value.substr(std::string_view(kBearer).size()));
  std::shared_ptr<const TokenTable> table;
  {
    std::lock_guard<std::mutex> lock(mu_);
    table = table_;
  }
  const auto found = table->by_hash.find(hash);
  if (found == table->by_hash.end()) return denied;
  return found->second;
}

Status Authenticator::Authorize(const Identity& who, Action action, const std::string& owner) {
  bool ok = false;
  switch (who.role) {
    case Role::kAdmin:
      ok = true;
      break;
    case Role::kRead:
      ok = action == Action::kReadBlob || action == Action::kReadJob || action == Action::kList ||
           action == Action::kCapabilities;
      break;
    case Role::kSubmit:
      ok = action == Action::kUpload || action == Action::kReadBlob || action == Action::kSubmit ||
           action == Action::kCapabilities ||
           ((action == Action::kReadJob || action == Action::kCancel) && owner == who.name);
      break;
  }
  return ok ? OkStatus() : Status(StatusCode::kPermissionDenied, "permission denied");
}

StatusOr<Identity> Authenticator::Check(const grpc::CallbackServerContext& ctx, Action action,
                                        const std::string& owner) const {
  auto who = Authenticate(ctx);
  if (!who.ok()) {
    Logger("auth")->warn("{} from {} refused: no valid token", ActionName(action), ctx.peer());
    return who.status();
  }
  DELTAVOL_RETURN_IF_ERROR(Allow(ctx, *who, action, owner));
  return who;
}

Status Authenticator::Allow(const grpc::CallbackServerContext& ctx, const Identity& who,
                            Action action, const std::string& owner) {
  Status st = Authorize(who, action, owner);
  if (!st.ok()) {
    Logger("auth")->warn("{} from {} refused: '{}' has the role {}", ActionName(action), ctx.peer(),
                         who.name, RoleName(who.role));
  }
  return st;
}

StatusOr<std::string> ReadOptionFile(const std::string& path, const std::string& what) {
  auto file = io::ReadFile(path, 1 << 20);
  if (!file.ok()) {
    // io's message starts with the path already.
    std::string why(file.status().message());
    if (why.rfind(path + ": ", 0) == 0) why = why.substr(path.size() + 2);
    return InvalidArgumentError(path + ": cannot read the " + what + ": " + why);
  }
  return std::string(file->view());
}

bool IsLoopbackAddress(const std::string& listen) {
  std::string s = listen;
  if (s.rfind("unix:", 0) == 0 || s.rfind("unix-abstract:", 0) == 0) return true;
  for (const char* scheme : {"ipv4:", "ipv6:", "dns:///", "dns:"}) {
    if (s.rfind(scheme, 0) == 0) {
      s = s.substr(std::string(scheme).size());
      break;
    }
  }
  std::string host;
  if (!s.empty() && s[0] == '[') {
    const size_t close = s.find(']');
    if (close == std::string::npos) return false;
    host = s.substr(1, close - 1);
  } else {
    const size_t colon = s.rfind(':');
    host = colon == std::string::npos ? s : s.substr(0, colon);
  }
  if (host == "localhost" || host == "::1") return true;
  // 127.0.0.0/8 in dotted quad.
  unsigned a, b, c, d;
  char tail;
  if (std::sscanf(host.c_str(), "%u.%u.%u.%u%c", &a, &b, &c, &d, &tail) == 4) {
    return a == 127 && b < 256 && c < 256 && d < 256;
  }
  return false;
}

}  // namespace deltavol::server
