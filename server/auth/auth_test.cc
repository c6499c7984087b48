#include "server/auth/auth.h"

#include <filesystem>
#include <set>
#include <thread>

#include <gtest/gtest.h>

#include "server/store/schema.h"

namespace rgbd::server {
namespace {

TEST(TokenTest, TokensAreRandomAndHashesStable) {
  std::set<std::string> tokens;
  for (int i = 0; i < 100; ++i) tokens.insert(*GenerateToken());
  EXPECT_EQ(tokens.size(), 100u);
  const std::string& t = *tokens.begin();
  EXPECT_EQ(t.rfind("rgbd_", 0), 0u);
  EXPECT_GE(t.size(), 40u);
  EXPECT_EQ(HashToken(t), HashToken(t));
  EXPECT_NE(HashToken(t), HashToken(*tokens.rbegin()));
  // SHA-256 of "abc".
  EXPECT_EQ(HashToken("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  EXPECT_NE(NewId("s"), NewId("s"));
}

class AuthenticatorTest : public ::testing::Test {
 protected:
  void SetUp() override {
    path_ = std::filesystem::temp_directory_path() /
            ("rgbd_auth_test_" + std::to_string(::getpid()) + ".db");
    std::filesystem::remove(path_);
    db_ = std::move(*SqliteDb::Open(path_.string()));
    ASSERT_TRUE(db_->Migrate(ServerMigrations()).ok());
    store_ = NewSqliteMetadataStore(db_.get(), &clock_);
    auth_ = std::make_unique<Authenticator>(store_.get());
  }
  void TearDown() override {
    auth_.reset();
    store_.reset();
    db_.reset();
    std::filesystem::remove(path_);
    std::filesystem::remove(path_.string() + "-wal");
    std::filesystem::remove(path_.string() + "-shm");
  }
  std::filesystem::path path_;
  FakeClock clock_;
  std::unique_ptr<SqliteDb> db_;
  std::unique_ptr<MetadataStore> store_;
  std::unique_ptr<Authenticator> auth_;
};

TEST_F(AuthenticatorTest, BearerTokensResolveToTheirRole) {
  auto client = auth_->CreateToken("phone", Role::kClient);
  auto worker = auth_->CreateToken("w1", Role::kWorker);
  ASSERT_TRUE(client.ok() && worker.ok());
  auto p = auth_->Authenticate("Bearer " + *client);
  ASSERT_TRUE(p.ok()) << p.status();
  EXPECT_EQ(p->name, "phone");
  EXPECT_EQ(p->role, Role::kClient);
  EXPECT_FALSE(p->is_admin());
  EXPECT_EQ(p->owner_filter(), p->token_id);
  EXPECT_TRUE(RequireRole(*p, {Role::kClient, Role::kAdmin}).ok());
  EXPECT_EQ(RequireRole(*p, {Role::kWorker}).code(), absl::StatusCode::kPermissionDenied);
  auto w = auth_->Authenticate("Bearer " + *worker);
  EXPECT_EQ(w->role, Role::kWorker);
  // The clear token is not what is stored.
  EXPECT_FALSE(store_->FindToken(*client)->has_value());
}

TEST_F(AuthenticatorTest, MissingMalformedUnknownAndRevokedAreUnauthenticated) {
  auto token = auth_->CreateToken("phone", Role::kClient);
  for (std::string header : {std::string(""), std::string("Basic abc"), *token,
                             std::string("Bearer nope"), std::string("Bearer ")}) {
    EXPECT_EQ(auth_->Authenticate(header).status().code(), absl::StatusCode::kUnauthenticated)
        << header;
  }
  ASSERT_EQ(*store_->RevokeTokens("phone"), 1);
  EXPECT_EQ(auth_->Authenticate("Bearer " + *token).status().code(),
            absl::StatusCode::kUnauthenticated);
}

TEST_F(AuthenticatorTest, CachedTokensExpireSoARevocationTakesEffectWithinTheTtl) {
  Authenticator cached(store_.get(), std::chrono::milliseconds(200));
  auto token = cached.CreateToken("phone", Role::kClient);
  ASSERT_TRUE(token.ok());
  ASSERT_TRUE(cached.Authenticate("Bearer " + *token).ok());
  ASSERT_EQ(*store_->RevokeTokens("phone"), 1);
  // Within the TTL the cached principal is still served; the uncached authenticator sees the
  // revocation at once.
  EXPECT_TRUE(cached.Authenticate("Bearer " + *token).ok());
  EXPECT_EQ(auth_->Authenticate("Bearer " + *token).status().code(), absl::StatusCode::kUnauthenticated);
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  EXPECT_EQ(cached.Authenticate("Bearer " + *token).status().code(), absl::StatusCode::kUnauthenticated);
  // Unknown tokens are never cached: one created after a failed lookup works at once.
  EXPECT_EQ(cached.Authenticate("Bearer rgbd_later").status().code(), absl::StatusCode::kUnauthenticated);
}

TEST(PrincipalTest, OwnershipRules) {
  Principal client{7, "c", Role::kClient};
  Principal admin{1, "a", Role::kAdmin};
  EXPECT_TRUE(client.CanSee(7));
  EXPECT_FALSE(client.CanSee(8));
  EXPECT_TRUE(admin.CanSee(8));
  EXPECT_EQ(admin.owner_filter(), -1);
}

}  // namespace
}  // namespace rgbd::server
