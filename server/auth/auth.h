// Bearer tokens: creation (random, shown once), hashing (only the SHA-256 is stored) and the
// role rules of the API (docs/api.md, "Authentication").
//
//   client: the Capture and Jobs services, its own sessions and jobs only (others' are NOT_FOUND)
//   worker: the Worker service
//   admin:  everything, everyone's sessions and jobs
#pragma once

#include <chrono>
#include <mutex>
#include <string>
#include <string_view>
#include <unordered_map>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "server/store/metadata_store.h"

namespace rgbd::server {

// A fresh random token, "rgbd_" + 43 url-safe characters (256 bits from the OS's CSPRNG).
absl::StatusOr<std::string> GenerateToken();
// Lower-case hex SHA-256 of the token.
std::string HashToken(std::string_view token);
// A random identifier with a prefix, e.g. NewId("s") -> "s-1f0c9a2b3d4e5f60" (64 random bits).
std::string NewId(std::string_view prefix);

// Who is calling.
struct Principal {
  int64_t token_id = 0;
  std::string name;
  Role role = Role::kClient;
  bool is_admin() const { return role == Role::kAdmin; }
  // The owner filter for lists: the token id, or -1 (everyone) for admins.
  int64_t owner_filter() const { return is_admin() ? -1 : token_id; }
  // May this principal see a session or job owned by `owner`?
  bool CanSee(int64_t owner) const { return is_admin() || owner == token_id; }
};

// Resolves bearer tokens against the store. With `cache_ttl` > 0 a known token's principal is
// remembered for that long (by its hash), so every poll does not cost a SQLite lookup; the price
// is that a revocation (`rgbd-server token revoke`, possibly from another process) takes effect
// within `cache_ttl`. Unknown and revoked tokens are never cached. Thread-safe.
class Authenticator {
 public:
  explicit Authenticator(MetadataStore* store,
                         std::chrono::milliseconds cache_ttl = std::chrono::milliseconds(0))
      : store_(*store), cache_ttl_(cache_ttl) {}
  // Resolves an `authorization` header value ("Bearer <token>"). UNAUTHENTICATED when missing,
  // malformed, unknown or revoked.
  absl::StatusOr<Principal> Authenticate(std::string_view authorization) const;
  // Creates a token and returns it (the only time it is seen in clear).
  absl::StatusOr<std::string> CreateToken(const std::string& name, Role role) const;

 private:
  struct Cached {
    Principal principal;
    std::chrono::steady_clock::time_point expiry;
  };
  MetadataStore& store_;
  const std::chrono::milliseconds cache_ttl_;
  mutable std::mutex cache_mutex_;
  mutable std::unordered_map<std::string, Cached> cache_;
};

// PERMISSION_DENIED unless the principal's role is one of the allowed.
absl::Status RequireRole(const Principal& who, std::initializer_list<Role> allowed);

}  // namespace rgbd::server
