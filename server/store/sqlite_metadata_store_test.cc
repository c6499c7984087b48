#include <filesystem>

#include <gtest/gtest.h>

#include "server/store/metadata_store.h"
#include "server/store/schema.h"

namespace rgbd::server {
namespace {

class MetadataStoreTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() /
           ("rgbd_store_test_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_);
    Reopen();
  }
  void TearDown() override {
    store_.reset();
    db_.reset();
    std::filesystem::remove_all(dir_);
  }
  void Reopen() {
    store_.reset();
    db_.reset();
    auto db = SqliteDb::Open((dir_ / "meta.db").string());
    ASSERT_TRUE(db.ok()) << db.status();
    db_ = std::move(*db);
    ASSERT_TRUE(db_->Migrate(ServerMigrations()).ok());
    store_ = NewSqliteMetadataStore(db_.get(), &clock_);
  }
  SessionRecord MakeSession(const std::string& id, int64_t owner, const std::string& key) {
    SessionRecord s;
    s.id = id;
    s.owner = owner;
    s.client_key = key;
    s.expected_frames = 10;
    s.color_codec = 1;
    s.depth_codec = 1;
    s.color_width = s.depth_width = 640;
    s.color_height = s.depth_height = 480;
    return s;
  }
  StoredFrame MakeFrame(const std::string& session, int index, uint64_t checksum) {
    StoredFrame f;
    f.session_id = session;
    f.index = index;
    f.color_xxh64 = checksum;
    f.depth_xxh64 = ~checksum;  // uses the full 64 bits (sign bit) on purpose
    f.color_size = 100;
    f.depth_size = 50;
    f.blob = "frames/" + session + "/" + std::to_string(index);
    return f;
  }

  // A job row as the job queue writes it (this test does not link the queue).
  void InsertJob(const std::string& id, const std::string& session, int64_t owner, int state, int64_t finished_ms = 0) {
    std::lock_guard lock(db_->mutex());
    Statement st(*db_,
                 "INSERT INTO jobs(id, session_id, owner, state, finished_ms, created_ms, updated_ms) "
                 "VALUES(?,?,?,?,?,0,0)");
    st.Bind(1, id).Bind(2, session).Bind(3, owner).Bind(4, state).Bind(5, finished_ms);
    ASSERT_TRUE(st.Run().ok());
  }
  int64_t Count(const std::string& sql) {
    std::lock_guard lock(db_->mutex());
    Statement st(*db_, sql);
    auto row = st.Step();
    EXPECT_TRUE(row.ok() && *row);
    return st.Int(0);
  }
  ArtifactRecord MakeArtifact(const std::string& job, const std::string& name) {
    ArtifactRecord a;
    a.job_id = job;
    a.name = name;
    a.size = 10;
    a.xxh64 = 42;
    a.content_type = "application/octet-stream";
    a.blob = "artifacts/" + job + "/" + name + ".1";
    return a;
  }

  std::filesystem::path dir_;
  FakeClock clock_;
  std::unique_ptr<SqliteDb> db_;
  std::unique_ptr<MetadataStore> store_;
};

TEST_F(MetadataStoreTest, MigrationsAreIdempotentAndVersioned) {
  EXPECT_EQ(db_->SchemaVersion(), static_cast<int>(ServerMigrations().size()));
  Reopen();  // applying again is a no-op
  EXPECT_EQ(db_->SchemaVersion(), static_cast<int>(ServerMigrations().size()));
}

TEST_F(MetadataStoreTest, TokensAreFoundByHashAndRevoked) {
  auto t = store_->CreateToken("alice", Role::kClient, "hash-a");
  ASSERT_TRUE(t.ok());
  auto found = store_->FindToken("hash-a");
  ASSERT_TRUE(found.ok() && found->has_value());
  EXPECT_EQ((*found)->name, "alice");
  EXPECT_EQ((*found)->role, Role::kClient);
  EXPECT_FALSE((*found)->revoked);
  EXPECT_FALSE(store_->FindToken("hash-b")->has_value());
  EXPECT_EQ(*store_->RevokeTokens("alice"), 1);
  EXPECT_TRUE((*store_->FindToken("hash-a"))->revoked);
  // A hash is unique.
  EXPECT_FALSE(store_->CreateToken("bob", Role::kAdmin, "hash-a").ok());
}

TEST_F(MetadataStoreTest, ClientKeyIsIdempotentPerOwner) {
  auto a = store_->CreateSession(MakeSession("s1", 1, "key"));
  ASSERT_TRUE(a.ok());
  EXPECT_TRUE(a->created);
  auto again = store_->CreateSession(MakeSession("s2", 1, "key"));
  ASSERT_TRUE(again.ok());
  EXPECT_FALSE(again->created);
  EXPECT_EQ(again->session.id, "s1");
  auto other_owner = store_->CreateSession(MakeSession("s3", 2, "key"));
  ASSERT_TRUE(other_owner.ok());
  EXPECT_TRUE(other_owner->created);
  auto no_key = store_->CreateSession(MakeSession("s4", 1, ""));
  auto no_key2 = store_->CreateSession(MakeSession("s5", 1, ""));
  EXPECT_TRUE(no_key->created && no_key2->created);
  EXPECT_EQ(store_->ListSessions(1, 100)->size(), 3u);
  EXPECT_EQ(store_->ListSessions(-1, 100)->size(), 4u);
}

TEST_F(MetadataStoreTest, SessionsPerOwnerLimitAndUsage) {
  ASSERT_TRUE(store_->CreateSession(MakeSession("s1", 1, "a"), 2).ok());
  ASSERT_TRUE(store_->CreateSession(MakeSession("s2", 1, "b"), 2).ok());
  auto third = store_->CreateSession(MakeSession("s3", 1, "c"), 2);
  EXPECT_EQ(third.status().code(), absl::StatusCode::kResourceExhausted);
  EXPECT_NE(third.status().message().find("max_sessions_per_token 2"), std::string::npos);
  // Resuming by key at the limit is allowed; another owner has its own count.
  auto resumed = store_->CreateSession(MakeSession("s4", 1, "b"), 2);
  ASSERT_TRUE(resumed.ok());
  EXPECT_EQ(resumed->session.id, "s2");
  EXPECT_TRUE(store_->CreateSession(MakeSession("s5", 2, "c"), 2).ok());
  ASSERT_EQ(*store_->InsertFrame(MakeFrame("s1", 0, 1)), InsertFrameResult::kStored);
  ASSERT_EQ(*store_->InsertFrame(MakeFrame("s2", 0, 1)), InsertFrameResult::kStored);
  ASSERT_EQ(*store_->InsertFrame(MakeFrame("s5", 0, 1)), InsertFrameResult::kStored);
  auto usage = store_->UsageOf(1);
  ASSERT_TRUE(usage.ok());
  EXPECT_EQ(usage->sessions, 2);
  EXPECT_EQ(usage->bytes, 300);  // two frames of 100 + 50 bytes
  EXPECT_EQ(store_->UsageOf(3)->sessions, 0);
}

TEST_F(MetadataStoreTest, FramesDuplicateConflictAndCommit) {
  ASSERT_TRUE(store_->CreateSession(MakeSession("s1", 1, "")).ok());
  EXPECT_EQ(*store_->InsertFrame(MakeFrame("s1", 3, 0x8000000000000001ull)),
            InsertFrameResult::kStored);
  EXPECT_EQ(*store_->InsertFrame(MakeFrame("s1", 3, 0x8000000000000001ull)),
            InsertFrameResult::kDuplicate);
  EXPECT_EQ(*store_->InsertFrame(MakeFrame("s1", 3, 7)), InsertFrameResult::kConflict);
  EXPECT_EQ(*store_->InsertFrame(MakeFrame("s1", 1, 9)), InsertFrameResult::kStored);
  EXPECT_EQ(*store_->InsertFrame(MakeFrame("nope", 1, 9)), InsertFrameResult::kUnknownSession);

  auto frame = store_->GetFrame("s1", 3);
  ASSERT_TRUE(frame.ok() && frame->has_value());
  EXPECT_EQ((*frame)->color_xxh64, 0x8000000000000001ull);
  EXPECT_EQ((*frame)->depth_xxh64, ~0x8000000000000001ull);
  auto list = store_->ListFrames("s1", 0, 10);
  ASSERT_EQ(list->size(), 2u);
  EXPECT_EQ((*list)[0].index, 1);
  EXPECT_EQ((*list)[1].index, 3);
  auto counts = store_->CountFrames("s1");
  EXPECT_EQ(counts->frames, 2);
  EXPECT_EQ(counts->bytes, 300);

  EXPECT_EQ(*store_->CommitSession("s1", "job-1"), "job-1");
  EXPECT_EQ(*store_->CommitSession("s1", "job-2"), "job-1");  // idempotent
  EXPECT_EQ(*store_->InsertFrame(MakeFrame("s1", 4, 9)), InsertFrameResult::kCommitted);
  EXPECT_TRUE((*store_->GetSession("s1"))->committed);
  EXPECT_FALSE(store_->CommitSession("nope", "j").ok());
}

TEST_F(MetadataStoreTest, InsertFramesCommitsAGroupInOneTransaction) {
  ASSERT_TRUE(store_->CreateSession(MakeSession("s1", 1, "")).ok());
  ASSERT_TRUE(store_->CreateSession(MakeSession("s2", 1, "")).ok());
  ASSERT_EQ(*store_->InsertFrame(MakeFrame("s1", 0, 5)), InsertFrameResult::kStored);
  // Each frame is checked as InsertFrame does, a later one seeing the earlier ones of the group.
  auto results = store_->InsertFrames({MakeFrame("s1", 1, 6), MakeFrame("s2", 1, 6),
                                       MakeFrame("s1", 1, 6), MakeFrame("s1", 1, 8),
                                       MakeFrame("s1", 0, 9), MakeFrame("nope", 0, 1)});
  ASSERT_TRUE(results.ok()) << results.status();
  EXPECT_EQ(*results, (std::vector<InsertFrameResult>{
                          InsertFrameResult::kStored, InsertFrameResult::kStored,
                          InsertFrameResult::kDuplicate, InsertFrameResult::kConflict,
                          InsertFrameResult::kConflict, InsertFrameResult::kUnknownSession}));
  Reopen();
  EXPECT_EQ(store_->CountFrames("s1")->frames, 2);
  EXPECT_EQ(store_->CountFrames("s2")->frames, 1);
  EXPECT_EQ((*store_->GetFrame("s1", 1))->color_xxh64, 6u);
  ASSERT_TRUE(store_->CommitSession("s2", "j2").ok());
  results = store_->InsertFrames({MakeFrame("s2", 2, 1), MakeFrame("s1", 2, 1)});
  ASSERT_TRUE(results.ok());
  EXPECT_EQ(*results, (std::vector<InsertFrameResult>{InsertFrameResult::kCommitted,
                                                      InsertFrameResult::kStored}));
}

TEST_F(MetadataStoreTest, RecordsSurviveReopen) {
  ASSERT_TRUE(store_->CreateSession(MakeSession("s1", 1, "k")).ok());
  ASSERT_EQ(*store_->InsertFrame(MakeFrame("s1", 0, 5)), InsertFrameResult::kStored);
  Reopen();
  EXPECT_TRUE(store_->GetFrame("s1", 0)->has_value());
  EXPECT_EQ((*store_->GetSession("s1"))->client_key, "k");
}

TEST_F(MetadataStoreTest, ArtifactsReplaceByName) {
  InsertJob("j", "s", 1, 2);
  ArtifactRecord a;
  a.job_id = "j";
  a.name = "mesh.ply";
  a.size = 10;
  a.xxh64 = 42;
  a.content_type = "application/octet-stream";
  a.blob = "artifacts/j/mesh.ply.1";
  EXPECT_FALSE(store_->PutArtifact(a)->has_value());
  a.blob = "artifacts/j/mesh.ply.2";
  a.size = 11;
  auto old = store_->PutArtifact(a);
  ASSERT_TRUE(old.ok() && old->has_value());
  EXPECT_EQ(**old, "artifacts/j/mesh.ply.1");
  auto list = store_->ListArtifacts("j");
  ASSERT_EQ(list->size(), 1u);
  EXPECT_EQ((*list)[0].size, 11);
  EXPECT_FALSE(store_->GetArtifact("j", "other")->has_value());
}

TEST_F(MetadataStoreTest, ArtifactOfAJobThatIsGoneIsRefused) {
  // The job was deleted while its worker uploaded: no artifact row may outlive it.
  auto put = store_->PutArtifact(MakeArtifact("j-gone", "mesh.ply"));
  EXPECT_EQ(put.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_TRUE(store_->ListArtifacts("j-gone")->empty());
}

TEST_F(MetadataStoreTest, DeleteSessionDataRemovesEveryRowInOneTransactionAndFreesTheQuota) {
  ASSERT_TRUE(store_->CreateSession(MakeSession("s1", 1, "key"), 2).ok());
  ASSERT_TRUE(store_->CreateSession(MakeSession("s2", 1, ""), 2).ok());
  ASSERT_EQ(*store_->InsertFrame(MakeFrame("s1", 0, 1)), InsertFrameResult::kStored);
  ASSERT_EQ(*store_->InsertFrame(MakeFrame("s1", 1, 2)), InsertFrameResult::kStored);
  ASSERT_EQ(*store_->InsertFrame(MakeFrame("s2", 0, 1)), InsertFrameResult::kStored);
  ASSERT_TRUE(store_->CommitSession("s1", "j1").ok());
  InsertJob("j1", "s1", 1, 3);
  ASSERT_TRUE(store_->PutArtifact(MakeArtifact("j1", "mesh.ply")).ok());
  ASSERT_TRUE(store_->PutArtifact(MakeArtifact("j1", "report.json")).ok());
  // At the session limit before.
  EXPECT_EQ(store_->CreateSession(MakeSession("s3", 1, ""), 2).status().code(), absl::StatusCode::kResourceExhausted);

  auto deleted = store_->DeleteSessionData("s1", "j1");
  ASSERT_TRUE(deleted.ok()) << deleted.status();
  EXPECT_EQ(deleted->session_id, "s1");
  EXPECT_EQ(deleted->job_id, "j1");
  EXPECT_EQ(deleted->owner, 1);
  EXPECT_EQ(deleted->frames, 2);
  EXPECT_EQ(deleted->bytes, 300);
  EXPECT_EQ(deleted->artifacts, 2);
  EXPECT_EQ(deleted->blob_prefixes, (std::vector<std::string>{"frames/s1/", "artifacts/j1/"}));
  EXPECT_FALSE(store_->GetSession("s1")->has_value());
  EXPECT_TRUE(store_->ListFrames("s1", 0, 10)->empty());
  EXPECT_TRUE(store_->ListArtifacts("j1")->empty());
  EXPECT_EQ(Count("SELECT COUNT(*) FROM jobs WHERE id = 'j1'"), 0);
  // The other session is untouched; the quota is back; the folders wait in the journal.
  EXPECT_EQ(store_->CountFrames("s2")->frames, 1);
  EXPECT_EQ(store_->UsageOf(1)->sessions, 1);
  EXPECT_EQ(store_->UsageOf(1)->bytes, 150);
  EXPECT_TRUE(store_->CreateSession(MakeSession("s3", 1, "key"), 2)->created);  // the key is free
  EXPECT_EQ(*store_->PendingDeletions(), (std::vector<std::string>{"artifacts/j1/", "frames/s1/"}));
  ASSERT_TRUE(store_->FinishDeletion("frames/s1/").ok());
  EXPECT_EQ(*store_->PendingDeletions(), (std::vector<std::string>{"artifacts/j1/"}));
  // A frame arriving for the deleted session finds no session.
  EXPECT_EQ(*store_->InsertFrame(MakeFrame("s1", 2, 1)), InsertFrameResult::kUnknownSession);
  // Gone is NOT_FOUND; a job whose session is already gone is deleted by its id alone.
  EXPECT_EQ(store_->DeleteSessionData("s1", "j1").status().code(), absl::StatusCode::kNotFound);
  InsertJob("j9", "s-missing", 1, 4);
  auto orphan = store_->DeleteSessionData("s-missing", "j9");
  ASSERT_TRUE(orphan.ok()) << orphan.status();
  EXPECT_EQ(orphan->session_id, "");
  EXPECT_EQ(orphan->job_id, "j9");
  EXPECT_EQ(orphan->owner, 1);
}

TEST_F(MetadataStoreTest, IdleUncommittedSessionsAndFramesOfFinishedJobs) {
  const int64_t t0 = clock_.NowMs();
  ASSERT_TRUE(store_->CreateSession(MakeSession("idle", 1, "")).ok());
  ASSERT_TRUE(store_->CreateSession(MakeSession("busy", 1, "")).ok());
  ASSERT_TRUE(store_->CreateSession(MakeSession("done", 1, "")).ok());
  ASSERT_EQ(*store_->InsertFrame(MakeFrame("done", 0, 1)), InsertFrameResult::kStored);
  ASSERT_TRUE(store_->CommitSession("done", "jd").ok());
  clock_.AdvanceMs(1000);
  ASSERT_EQ(*store_->InsertFrame(MakeFrame("busy", 0, 1)), InsertFrameResult::kStored);
  // Idle since t0: "idle" (no frame) but not "busy" (a frame at t0 + 1 s), nor the committed one.
  auto idle = store_->IdleUncommittedSessions(t0 + 500, 10);
  ASSERT_TRUE(idle.ok()) << idle.status();
  ASSERT_EQ(idle->size(), 1u);
  EXPECT_EQ((*idle)[0].id, "idle");
  EXPECT_EQ(store_->IdleUncommittedSessions(t0 + 2000, 10)->size(), 2u);
  EXPECT_TRUE(store_->IdleUncommittedSessions(t0, 10)->empty());

  // Retention: only the committed session of a job finished before the cut, while it has frames.
  InsertJob("jd", "done", 1, 3, t0 + 100);
  EXPECT_TRUE(store_->SessionsWithFramesOfJobsFinishedBefore(t0 + 100, 10)->empty());
  EXPECT_EQ(*store_->SessionsWithFramesOfJobsFinishedBefore(t0 + 101, 10), std::vector<std::string>{"done"});
  EXPECT_EQ(store_->DeleteFrameData("busy").status().code(), absl::StatusCode::kFailedPrecondition);
  auto frames = store_->DeleteFrameData("done");
  ASSERT_TRUE(frames.ok()) << frames.status();
  EXPECT_EQ(frames->frames, 1);
  EXPECT_EQ(frames->blob_prefixes, std::vector<std::string>{"frames/done/"});
  EXPECT_TRUE(store_->GetSession("done")->has_value());  // the session and its job stay
  EXPECT_EQ(Count("SELECT COUNT(*) FROM jobs WHERE id = 'jd'"), 1);
  EXPECT_EQ(store_->CountFrames("done")->frames, 0);
  EXPECT_TRUE(store_->SessionsWithFramesOfJobsFinishedBefore(t0 + 101, 10)->empty());
  EXPECT_EQ(*store_->PendingDeletions(), std::vector<std::string>{"frames/done/"});
}

}  // namespace
}  // namespace rgbd::server
