#include "server/auth/auth.h"

#include <openssl/rand.h>
#include <openssl/sha.h>

#include <random>

#include "absl/strings/escaping.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/strip.h"
#include "common/util/status_macros.h"

namespace rgbd::server {

absl::StatusOr<std::string> GenerateToken() {
  unsigned char bytes[32];
  if (RAND_bytes(bytes, sizeof(bytes)) != 1) {
    return absl::InternalError("no random bytes for a token");
  }
  std::string encoded;
  absl::WebSafeBase64Escape(
      absl::string_view(reinterpret_cast<const char*>(bytes), sizeof(bytes)), &encoded);
  return absl::StrCat("rgbd_", encoded);
}

std::string HashToken(std::string_view token) {
  unsigned char digest[SHA256_DIGEST_LENGTH];
  SHA256(reinterpret_cast<const unsigned char*>(token.data()), token.size(), digest);
  return absl::BytesToHexString(
      absl::string_view(reinterpret_cast<const char*>(digest), sizeof(digest)));
}

std::string NewId(std::string_view prefix) {
  uint64_t value = 0;
  if (RAND_bytes(reinterpret_cast<unsigned char*>(&value), sizeof(value)) != 1) {
    static thread_local std::mt19937_64 rng{std::random_device{}()};
    value = rng();
  }
  return absl::StrCat(std::string(prefix), "-", absl::Hex(value, absl::kZeroPad16));
}

absl::StatusOr<Principal> Authenticator::Authenticate(std::string_view authorization) const {
  if (authorization.empty()) {
    return absl::UnauthenticatedError("missing `authorization: Bearer <token>`");
  }
  absl::string_view token(authorization.data(), authorization.size());
  if (!absl::ConsumePrefix(&token, "Bearer ") && !absl::ConsumePrefix(&token, "bearer ")) {
    return absl::UnauthenticatedError("authorization is not `Bearer <token>`");
  }
  token = absl::StripAsciiWhitespace(token);
  if (token.empty() || token.size() > 256) return absl::UnauthenticatedError("bad token");
  const std::string hash = HashToken(std::string_view(token.data(), token.size()));
  const auto now = std::chrono::steady_clock::now();
  if (cache_ttl_.count() > 0) {
    std::lock_guard lock(cache_mutex_);
    auto it = cache_.find(hash);
    if (it != cache_.end()) {
      if (now < it->second.expiry) return it->second.principal;
      cache_.erase(it);
    }
  }
  ASSIGN_OR_RETURN(auto record, store_.FindToken(hash));
  if (!record) return absl::UnauthenticatedError("unknown token");
  if (record->revoked) return absl::UnauthenticatedError("revoked token");
  Principal p;
  p.token_id = record->id;
  p.name = record->name;
  p.role = record->role;
  if (cache_ttl_.count() > 0) {
    std::lock_guard lock(cache_mutex_);
    if (cache_.size() >= 4096) cache_.clear();  // bounded; only valid tokens get here
    cache_[hash] = Cached{p, now + cache_ttl_};
  }
  return p;
}

absl::StatusOr<std::string> Authenticator::CreateToken(const std::string& name, Role role) const {
  if (name.empty()) return absl::InvalidArgumentError("a token needs a name");
  ASSIGN_OR_RETURN(std::string token, GenerateToken());
  RETURN_IF_ERROR(store_.CreateToken(name, role, HashToken(token)).status());
  return token;
}

absl::Status RequireRole(const Principal& who, std::initializer_list<Role> allowed) {
  for (Role r : allowed) {
    if (who.role == r) return absl::OkStatus();
  }
  return absl::PermissionDeniedError(
      absl::StrCat("token '", who.name, "' has role ", RoleName(who.role),
                   ", which may not call this"));
}

}  // namespace rgbd::server
