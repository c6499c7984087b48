// Issue 26 (lifecycle and quota) on loopback with an in-process server:
//   - DeleteJob / DeleteSession remove the rows, frames and artifacts, free the token's quota and
//     the disk; others' ids are NOT_FOUND, a worker token PERMISSION_DENIED; a running job is
//     canceled first;
//   - uncommitted sessions expire (session_expiry_ms) and finished jobs' frames go
//     (frame_retention_ms) as the server's clock (a FakeClock here) moves;
//   - a deletion cut between its transaction and its blob removal (an injected unlink failure, and
//     the store's transaction run alone on a stopped server, as a kill -9 would leave it) is
//     finished by the next start: no orphan blob, PRAGMA integrity_check ok, the quota back;
//   - max_bytes_per_token on one stream refuses the frame that crosses it (defect 9);
//   - a token revoked while its stream is open stops the stream within token_cache_ms (defect 12);
//   - the rgbd-server binary kill -9'd while it deletes sessions one after another: after the
//     restart each session is either whole or gone, no blob is left without its row, the journal
//     is empty, the quota is back and PRAGMA integrity_check is ok.
#include <signal.h>

#include <atomic>
#include <cerrno>
#include <cstdio>
#include <fstream>
#include <random>
#include <set>
#include <thread>

// server_test_util.h (Eigen) must come before httplib.h, whose system headers break Eigen's templates.
#include "tests/integration/server_test_util.h"
#include "tests/integration/subprocess.h"

#include <httplib.h>

#include <nlohmann/json.hpp>

namespace rgbd::server::testing {
namespace {

constexpr int64_t kHourMs = 3600 * 1000;

class LifecycleTest : public ServerFixture {
 protected:
  // `count` frames of one content (so each has the same size) into `session`.
  std::vector<v1::Frame> SameFrames(const std::string& session, int count) {
    const auto& tum = TumFrames(1);
    std::vector<v1::Frame> frames;
    for (int i = 0; i < count; ++i) frames.push_back(ToFrame(session, i, tum[0]));
    return frames;
  }
  int64_t FrameBytes() {
    const auto& tum = TumFrames(1);
    return static_cast<int64_t>(tum[0].color.size() + tum[0].depth.size());
  }
  int StoredCount(const StreamResult& r) {
    int n = 0;
    for (const auto& ack : r.acks) n += ack.result() == v1::FrameAck::RESULT_STORED ? 1 : 0;
    return n;
  }
  struct Upload {
    std::string session;
    std::string job;
  };
  // A session of `frames` frames, committed.
  Upload Committed(const std::string& token, int frames) {
    Upload u;
    u.session = CreateSession(frames, token);
    auto r = Stream(*capture_, token, SameFrames(u.session, frames));
    EXPECT_TRUE(r.status.ok()) << r.status.error_message();
    EXPECT_EQ(StoredCount(r), frames);
    v1::CommitSessionRequest commit;
    commit.set_session_id(u.session);
    v1::CommitSessionResponse committed;
    EXPECT_TRUE(capture_->CommitSession(Ctx(token).get(), commit, &committed).ok());
    u.job = committed.job_id();
    return u;
  }
  // Leases the next job as the worker; returns the lease id.
  std::string Lease(const std::string& job) {
    v1::LeaseJobRequest request;
    request.set_wait_ms(1000);
    v1::LeaseJobResponse lease;
    EXPECT_TRUE(worker_->LeaseJob(Ctx(worker_token_).get(), request, &lease).ok());
    EXPECT_TRUE(lease.leased());
    EXPECT_EQ(lease.job().job_id(), job);
    return lease.lease_id();
  }
  // Leases the job, uploads one artifact and completes it.
  void RunJobWithArtifact(const std::string& job) {
    const std::string lease = Lease(job);
    auto ctx = Ctx(worker_token_);
    v1::UploadArtifactResponse uploaded;
    auto writer = worker_->UploadArtifact(ctx.get(), &uploaded);
    v1::UploadArtifactRequest chunk;
    chunk.set_job_id(job);
    chunk.set_lease_id(lease);
    chunk.set_name("trajectory.txt");
    chunk.set_data("0 0 0 0 0 0 0 1\n");
    chunk.set_xxh64(codec::Xxh64(chunk.data()));
    ASSERT_TRUE(writer->Write(chunk));
    writer->WritesDone();
    ASSERT_TRUE(writer->Finish().ok());
    v1::CompleteJobRequest complete;
    complete.set_job_id(job);
    complete.set_lease_id(lease);
    complete.set_report_json("{}");
    v1::Job done;
    ASSERT_TRUE(worker_->CompleteJob(Ctx(worker_token_).get(), complete, &done).ok());
  }
  grpc::Status DeleteJob(const std::string& token, const std::string& job, v1::DeleteResponse* out) {
    v1::DeleteJobRequest request;
    request.set_job_id(job);
    return jobs_->DeleteJob(Ctx(token).get(), request, out);
  }
  grpc::Status DeleteSession(const std::string& token, const std::string& session, v1::DeleteResponse* out) {
    v1::DeleteSessionRequest request;
    request.set_session_id(session);
    return capture_->DeleteSession(Ctx(token).get(), request, out);
  }
  grpc::Status GetSession(const std::string& token, const std::string& session, v1::SessionStatus* out) {
    v1::GetSessionRequest request;
    request.set_session_id(session);
    return capture_->GetSession(Ctx(token).get(), request, out);
  }
  grpc::StatusCode GetJobCode(const std::string& token, const std::string& job) {
    v1::GetJobRequest request;
    request.set_job_id(job);
    v1::Job out;
    return jobs_->GetJob(Ctx(token).get(), request, &out).error_code();
  }
  // Polls `done` every 20 ms for up to 10 s (the sweep runs on its own thread).
  template <typename F>
  bool Eventually(F done) {
    for (int i = 0; i < 500; ++i) {
      if (done()) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return done();
  }
  // One SQL number from the server's database, through a connection of its own.
  int64_t Sql(const std::string& sql) {
    auto db = SqliteDb::Open((dir_ / "rgbd.db").string());
    EXPECT_TRUE(db.ok());
    std::lock_guard lock((*db)->mutex());
    Statement st(**db, sql);
    auto row = st.Step();
    EXPECT_TRUE(row.ok() && *row);
    return st.Int(0);
  }
  std::string IntegrityCheck() {
    auto db = SqliteDb::Open((dir_ / "rgbd.db").string());
    EXPECT_TRUE(db.ok());
    std::lock_guard lock((*db)->mutex());
    Statement check(**db, "PRAGMA integrity_check");
    auto row = check.Step();
    return row.ok() && *row ? check.Text(0) : "no answer";
  }

  FakeClock clock_;  // a member: the server (stopped in TearDown) reads it until then
};

TEST_F(LifecycleTest, DeleteJobRemovesItsRowsFramesAndArtifactsAndFreesTheQuota) {
  ServerOptions options;
  options.ingest.max_sessions_per_token = 1;
  options.ingest.max_bytes_per_token = 3 * FrameBytes();
  StartServer(options);
  const Upload u = Committed(client_token_, 3);
  RunJobWithArtifact(u.job);
  EXPECT_EQ(CountFiles("frames"), 3);
  EXPECT_EQ(CountFiles("artifacts"), 1);
  // The token is at both limits.
  v1::Session s;
  EXPECT_EQ(capture_->CreateSession(Ctx(client_token_).get(), TumSessionRequest(3, "next"), &s).error_code(),
            grpc::StatusCode::RESOURCE_EXHAUSTED);

  // Only the owner (or an admin) may delete; to anyone else the ids do not exist.
  v1::DeleteResponse deleted;
  EXPECT_EQ(DeleteJob(other_token_, u.job, &deleted).error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(DeleteSession(other_token_, u.session, &deleted).error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(DeleteJob(worker_token_, u.job, &deleted).error_code(), grpc::StatusCode::PERMISSION_DENIED);
  EXPECT_EQ(DeleteJob(client_token_, "j-0000000000000000", &deleted).error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(CountFiles("frames"), 3);

  const grpc::Status ok = DeleteJob(client_token_, u.job, &deleted);
  ASSERT_TRUE(ok.ok()) << ok.error_message();
  EXPECT_EQ(deleted.session_id(), u.session);
  EXPECT_EQ(deleted.job_id(), u.job);
  EXPECT_EQ(deleted.frames(), 3);
  EXPECT_EQ(deleted.bytes(), 3 * FrameBytes());
  EXPECT_EQ(deleted.artifacts(), 1);
  EXPECT_FALSE(deleted.canceled());
  EXPECT_FALSE(deleted.blobs_pending());
  // Gone everywhere, on disk too.
  EXPECT_EQ(GetJobCode(client_token_, u.job), grpc::StatusCode::NOT_FOUND);
  v1::SessionStatus status;
  EXPECT_EQ(GetSession(client_token_, u.session, &status).error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(DeleteJob(client_token_, u.job, &deleted).error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(CountFiles("frames"), 0);
  EXPECT_EQ(CountFiles("artifacts"), 0);
  EXPECT_EQ(Sql("SELECT COUNT(*) FROM pending_deletions"), 0);

  // Both limits are free again: a new session takes three frames.
  const std::string next = CreateSession(3, client_token_);
  auto r = Stream(*capture_, client_token_, SameFrames(next, 3));
  ASSERT_TRUE(r.status.ok()) << r.status.error_message();
  EXPECT_EQ(StoredCount(r), 3);
}

// The HTTP gateway's DELETE routes run the same deletion with the same rules and codes.
TEST_F(LifecycleTest, HttpDeleteRoutesFollowTheRpcRules) {
  StartServer();
  const Upload u = Committed(client_token_, 2);
  RunJobWithArtifact(u.job);
  httplib::Client http("127.0.0.1", app_->http_port());
  auto as = [](const std::string& token) { return httplib::Headers{{"Authorization", "Bearer " + token}}; };
  auto no_token = http.Delete(("/v1/jobs/" + u.job).c_str());
  ASSERT_TRUE(no_token);
  EXPECT_EQ(no_token->status, 401);
  EXPECT_EQ(http.Delete(("/v1/jobs/" + u.job).c_str(), as(other_token_))->status, 404);
  EXPECT_EQ(http.Delete(("/v1/sessions/" + u.session).c_str(), as(other_token_))->status, 404);
  EXPECT_EQ(http.Delete(("/v1/jobs/" + u.job).c_str(), as(worker_token_))->status, 403);
  EXPECT_EQ(CountFiles("frames"), 2);

  auto deleted = http.Delete(("/v1/jobs/" + u.job).c_str(), as(client_token_));
  ASSERT_TRUE(deleted);
  ASSERT_EQ(deleted->status, 200) << deleted->body;
  const auto body = nlohmann::json::parse(deleted->body);
  EXPECT_EQ(body["job"], u.job);
  EXPECT_EQ(body["session"], u.session);
  EXPECT_EQ(body["frames"], 2);
  EXPECT_EQ(body["artifacts"], 1);
  EXPECT_EQ(http.Get(("/v1/jobs/" + u.job).c_str(), as(client_token_))->status, 404);
  EXPECT_EQ(http.Delete(("/v1/jobs/" + u.job).c_str(), as(client_token_))->status, 404);
  EXPECT_EQ(CountFiles("frames"), 0);
  EXPECT_EQ(CountFiles("artifacts"), 0);

  // An uncommitted session, by its own route; an admin may delete anyone's.
  const std::string open = CreateSession(3, client_token_);
  auto r = Stream(*capture_, client_token_, SameFrames(open, 1));
  ASSERT_TRUE(r.status.ok()) << r.status.error_message();
  auto by_admin = http.Delete(("/v1/sessions/" + open).c_str(), as(admin_token_));
  ASSERT_TRUE(by_admin);
  ASSERT_EQ(by_admin->status, 200) << by_admin->body;
  EXPECT_EQ(nlohmann::json::parse(by_admin->body)["frames"], 1);
  EXPECT_EQ(CountFiles("frames"), 0);
}

TEST_F(LifecycleTest, DeletingARunningJobCancelsItFirstAndUncommittedSessionsCanBeDeleted) {
  StartServer();
  const Upload u = Committed(client_token_, 2);
  const std::string lease = Lease(u.job);
  // An admin deletes another token's session; its running job is canceled first.
  v1::DeleteResponse deleted;
  const grpc::Status ok = DeleteSession(admin_token_, u.session, &deleted);
  ASSERT_TRUE(ok.ok()) << ok.error_message();
  EXPECT_TRUE(deleted.canceled());
  EXPECT_EQ(deleted.job_id(), u.job);
  EXPECT_EQ(deleted.frames(), 2);
  // Its worker is told at its next heartbeat (NOT_FOUND: it stops and uploads nothing).
  v1::HeartbeatRequest beat;
  beat.set_job_id(u.job);
  beat.set_lease_id(lease);
  v1::HeartbeatResponse answer;
  EXPECT_EQ(worker_->Heartbeat(Ctx(worker_token_).get(), beat, &answer).error_code(), grpc::StatusCode::NOT_FOUND);

  // An uncommitted session (an abandoned upload) has no job.
  const std::string open = CreateSession(4, client_token_);
  auto frames = SameFrames(open, 2);
  ASSERT_EQ(StoredCount(Stream(*capture_, client_token_, frames)), 2);
  ASSERT_TRUE(DeleteSession(client_token_, open, &deleted).ok());
  EXPECT_EQ(deleted.session_id(), open);
  EXPECT_EQ(deleted.job_id(), "");
  EXPECT_EQ(deleted.frames(), 2);
  EXPECT_FALSE(deleted.canceled());
  EXPECT_EQ(CountFiles("frames"), 0);
  // A stream still sending to it is ended: the session no longer exists.
  auto late = Stream(*capture_, client_token_, {frames[0]});
  EXPECT_EQ(late.status.error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(CountFiles("frames"), 0);
}

TEST_F(LifecycleTest, UncommittedSessionsExpireAndFinishedJobsLoseTheirFramesAsTheClockMoves) {
  ServerOptions options;
  options.clock = &clock_;
  options.lifecycle.sweep_interval_ms = 20;
  options.lifecycle.frame_retention_ms = 2 * kHourMs;  // session_expiry_ms: the default, 24 h
  options.ingest.max_sessions_per_token = 2;
  StartServer(options);
  // An abandoned upload: one frame, never committed.
  const std::string abandoned = CreateSession(3, client_token_);
  ASSERT_EQ(StoredCount(Stream(*capture_, client_token_, SameFrames(abandoned, 1))), 1);
  const Upload done = Committed(client_token_, 2);
  RunJobWithArtifact(done.job);
  v1::Session s;
  EXPECT_EQ(capture_->CreateSession(Ctx(client_token_).get(), TumSessionRequest(3, "third"), &s).error_code(),
            grpc::StatusCode::RESOURCE_EXHAUSTED);

  // 3 h later: the finished job's frames are gone; its artifacts, the job and the session stay.
  clock_.AdvanceMs(3 * kHourMs);
  v1::SessionStatus status;
  // (The rows go first, then the files: wait for both.)
  ASSERT_TRUE(Eventually([&] {
    return GetSession(client_token_, done.session, &status).ok() && status.session().stored_frames() == 0 &&
           CountFiles("frames") == 1;
  }));
  EXPECT_EQ(GetJobCode(client_token_, done.job), grpc::StatusCode::OK);
  v1::ListArtifactsRequest list;
  list.set_job_id(done.job);
  v1::ListArtifactsResponse artifacts;
  ASSERT_TRUE(jobs_->ListArtifacts(Ctx(client_token_).get(), list, &artifacts).ok());
  EXPECT_EQ(artifacts.artifacts_size(), 1);
  EXPECT_EQ(CountFiles("artifacts"), 1);
  EXPECT_EQ(CountFiles("frames"), 1);  // the abandoned session's, younger than 24 h
  ASSERT_TRUE(GetSession(client_token_, abandoned, &status).ok());
  EXPECT_EQ(status.session().stored_frames(), 1);

  // 25 h after its last frame the abandoned session expires, and the token may create again.
  clock_.AdvanceMs(22 * kHourMs);
  ASSERT_TRUE(Eventually([&] {
    return GetSession(client_token_, abandoned, &status).error_code() == grpc::StatusCode::NOT_FOUND &&
           CountFiles("frames") == 0;
  }));
  EXPECT_TRUE(capture_->CreateSession(Ctx(client_token_).get(), TumSessionRequest(3, "third"), &s).ok());
}

TEST_F(LifecycleTest, ADeletionCutBetweenItsRowsAndItsBlobsIsFinishedAtTheNextStart) {
  // Every unlink of a blob fails while set: the deletion's transaction commits, its blob removal
  // stops at the first file, as when the process dies right there.
  static std::atomic<bool> fail_unlink{false};
  ServerOptions options;
  options.blob_store.fault = [](std::string_view op, const std::string&) {
    return fail_unlink.load() && op == "unlink" ? EIO : 0;
  };
  options.lifecycle.sweep_interval_ms = 0;  // only the restart repairs
  options.ingest.max_sessions_per_token = 2;
  options.ingest.max_bytes_per_token = 5 * FrameBytes();
  StartServer(options);
  const Upload u = Committed(client_token_, 3);
  RunJobWithArtifact(u.job);
  const std::string open = CreateSession(2, client_token_);
  ASSERT_EQ(StoredCount(Stream(*capture_, client_token_, SameFrames(open, 2))), 2);

  fail_unlink = true;
  v1::DeleteResponse deleted;
  const grpc::Status ok = DeleteJob(client_token_, u.job, &deleted);
  ASSERT_TRUE(ok.ok()) << ok.error_message();
  EXPECT_TRUE(deleted.blobs_pending());
  EXPECT_EQ(GetJobCode(client_token_, u.job), grpc::StatusCode::NOT_FOUND);  // the rows are gone
  EXPECT_EQ(CountFiles("frames"), 5);                                        // the blobs are not
  EXPECT_EQ(CountFiles("artifacts"), 1);

  // The other session as a kill -9 right after the deletion's transaction leaves it: the store's
  // step run alone on the stopped server's database. And an orphan blob from a crash between a
  // blob's rename and its row.
  app_.reset();
  fail_unlink = false;
  {
    auto db = SqliteDb::Open((dir_ / "rgbd.db").string());
    ASSERT_TRUE(db.ok());
    SystemClock clock;
    auto store = NewSqliteMetadataStore(db->get(), &clock);
    auto rows = store->DeleteSessionData(open, "");
    ASSERT_TRUE(rows.ok()) << rows.status();
    EXPECT_EQ(rows->frames, 2);
  }
  std::filesystem::create_directories(dir_ / "blobs/frames/s-orphan");
  std::ofstream(dir_ / "blobs/frames/s-orphan/000000-0.bin") << "orphan";
  EXPECT_EQ(Sql("SELECT COUNT(*) FROM pending_deletions"), 3);  // the job's two folders, the session's one

  Restart(options);
  EXPECT_EQ(CountFiles("frames"), 0);
  EXPECT_EQ(CountFiles("artifacts"), 0);
  EXPECT_EQ(Sql("SELECT COUNT(*) FROM pending_deletions"), 0);
  EXPECT_EQ(Sql("SELECT COUNT(*) FROM frames"), 0);
  // The quota is back: two sessions, five frames.
  const std::string a = CreateSession(3, client_token_);
  const std::string b = CreateSession(2, client_token_);
  EXPECT_EQ(StoredCount(Stream(*capture_, client_token_, SameFrames(a, 3))), 3);
  EXPECT_EQ(StoredCount(Stream(*capture_, client_token_, SameFrames(b, 2))), 2);
  capture_.reset();
  jobs_.reset();
  worker_.reset();
  app_.reset();
  EXPECT_EQ(IntegrityCheck(), "ok");
}

TEST_F(LifecycleTest, OneStreamIsRefusedAtTheFrameThatCrossesTheByteLimit) {
  ServerOptions options;
  options.ingest.max_bytes_per_token = 2 * FrameBytes() - 1;  // one frame fits, two do not
  StartServer(options);
  const std::string session = CreateSession(4, client_token_);
  auto r = Stream(*capture_, client_token_, SameFrames(session, 4));
  ASSERT_TRUE(r.status.ok()) << r.status.error_message();
  ASSERT_EQ(r.acks.size(), 4u);
  for (const auto& ack : r.acks) {
    if (ack.index() == 0) {
      EXPECT_EQ(ack.result(), v1::FrameAck::RESULT_STORED);
      continue;
    }
    EXPECT_EQ(ack.result(), v1::FrameAck::RESULT_REJECTED) << "frame " << ack.index();
    EXPECT_EQ(ack.code(), static_cast<int>(grpc::StatusCode::RESOURCE_EXHAUSTED));
    EXPECT_NE(ack.message().find("max_bytes_per_token"), std::string::npos) << ack.message();
  }
  v1::SessionStatus status;
  ASSERT_TRUE(GetSession(client_token_, session, &status).ok());
  EXPECT_EQ(status.session().stored_frames(), 1);
  EXPECT_LE(status.session().stored_bytes(), options.ingest.max_bytes_per_token);
  EXPECT_EQ(CountFiles("frames"), 1);
}

TEST_F(LifecycleTest, ARevokedTokenStopsItsOpenStreamWithinTheTokenCachePeriod) {
  ServerOptions options;
  options.token_cache_ms = 200;
  StartServer(options);
  const std::string session = CreateSession(4, other_token_);
  const auto frames = SameFrames(session, 4);
  auto ctx = Ctx(other_token_);
  auto stream = capture_->StreamFrames(ctx.get());
  // Frames 0 and 1 go in; frame 0's ack comes once frame 1 was read.
  ASSERT_TRUE(stream->Write(frames[0]));
  ASSERT_TRUE(stream->Write(frames[1]));
  v1::FrameAck ack;
  ASSERT_TRUE(stream->Read(&ack));
  EXPECT_EQ(ack.index(), 0);
  EXPECT_EQ(ack.result(), v1::FrameAck::RESULT_STORED);
  {
    auto db = SqliteDb::Open((dir_ / "rgbd.db").string());
    ASSERT_TRUE(db.ok());
    SystemClock clock;
    auto store = NewSqliteMetadataStore(db->get(), &clock);
    ASSERT_EQ(*store->RevokeTokens("client-b"), 1);
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(400));  // past the 200 ms cache
  // The stream is still open; the next frame is refused and the stream ends.
  stream->Write(frames[2]);
  stream->WritesDone();
  std::vector<v1::FrameAck> acks;
  while (stream->Read(&ack)) acks.push_back(ack);
  const grpc::Status ended = stream->Finish();
  EXPECT_EQ(ended.error_code(), grpc::StatusCode::UNAUTHENTICATED) << ended.error_message();
  ASSERT_EQ(acks.size(), 1u);  // frame 1, received before the revocation took effect
  EXPECT_EQ(acks[0].index(), 1);
  v1::SessionStatus status;
  ASSERT_TRUE(GetSession(admin_token_, session, &status).ok());
  EXPECT_EQ(status.session().stored_frames(), 2);  // frame 2 was not stored
  EXPECT_EQ(CountFiles("frames"), 2);
}

std::string ServerBinary() { return BinaryDir() + "/bin/rgbd-server"; }

// Starts the rgbd-server binary on `data`; returns its gRPC port, 0 when it did not print its
// `listening` line within 60 s (a start that hangs fails here, not at ctest's timeout).
int StartServerBinary(subprocess::Process* process, const std::string& data, const std::string& config) {
  const std::vector<std::string> argv = {ServerBinary(), "--data", data,      "--listen", "127.0.0.1:0",
                                         "--http",       "",       "--workers", "0",      "--config",
                                         config};
  if (!process->Start(argv, data + "/../server.log")) return 0;
  std::string line;
  int port = 0;
  if (process->ReadLine(&line, std::chrono::seconds(60))) std::sscanf(line.c_str(), "listening grpc=127.0.0.1:%d", &port);
  return port;
}

int FilesUnder(const std::filesystem::path& root) {
  int n = 0;
  std::error_code ec;
  if (!std::filesystem::exists(root)) return 0;
  for (auto& e : std::filesystem::recursive_directory_iterator(root, ec)) n += e.is_regular_file() ? 1 : 0;
  return n;
}

TEST(LifecycleCrashTest, KillNineWhileDeletingLeavesEachSessionWholeOrGoneAndNoOrphans) {
  ASSERT_EQ(::access(ServerBinary().c_str(), X_OK), 0) << ServerBinary();
  constexpr int kSessions = 8;
  constexpr int kFrames = 20;
  const auto root = FreshDir("lifecycle_crash");
  const std::string data = (root / "data").string();
  std::filesystem::create_directories(data);
  const std::string config = (root / "server.json").string();
  std::ofstream(config) << "{\"max_sessions_per_token\": " << kSessions << ", \"sweep_interval_ms\": 0}";
  const std::string token = RunCapture(ServerBinary() + " token create --data " + data + " --name phone --role client");
  ASSERT_EQ(token.rfind("rgbd_", 0), 0u) << token;
  const auto& tum = TumFrames(1);

  auto server = std::make_unique<subprocess::Process>();
  int port = StartServerBinary(server.get(), data, config);
  ASSERT_GT(port, 0);
  auto capture = v1::Capture::NewStub(
      grpc::CreateChannel("127.0.0.1:" + std::to_string(port), grpc::InsecureChannelCredentials()));
  std::vector<std::string> sessions;
  for (int i = 0; i < kSessions; ++i) {
    v1::Session session;
    ASSERT_TRUE(capture->CreateSession(Ctx(token).get(), TumSessionRequest(kFrames), &session).ok());
    std::vector<v1::Frame> frames;
    for (int f = 0; f < kFrames; ++f) frames.push_back(ToFrame(session.session_id(), f, tum[0]));
    ASSERT_TRUE(Stream(*capture, token, frames).status.ok());
    sessions.push_back(session.session_id());
  }
  ASSERT_EQ(FilesUnder(std::filesystem::path(data) / "blobs/frames"), kSessions * kFrames);

  // Delete them one after another and kill -9 the server a few milliseconds in.
  std::mutex mutex;
  std::set<std::string> acknowledged;  // deletions the server answered OK
  std::thread deleter([&] {
    for (const std::string& id : sessions) {
      v1::DeleteSessionRequest request;
      request.set_session_id(id);
      v1::DeleteResponse response;
      if (!capture->DeleteSession(Ctx(token, 5).get(), request, &response).ok()) return;
      std::lock_guard lock(mutex);
      acknowledged.insert(id);
    }
  });
  std::mt19937 rng(std::random_device{}());
  std::this_thread::sleep_for(std::chrono::milliseconds(2 + rng() % 25));
  server->Kill(SIGKILL);
  deleter.join();
  // What the kill cut: deletions whose rows went but whose records (and maybe blobs) remain.
  int64_t cut = 0;
  {
    auto db = SqliteDb::Open(data + "/rgbd.db");
    ASSERT_TRUE(db.ok());
    std::lock_guard lock((*db)->mutex());
    Statement pending(**db, "SELECT COUNT(*) FROM pending_deletions");
    ASSERT_TRUE(*pending.Step());
    cut = pending.Int(0);
  }
  const int files_at_kill = FilesUnder(std::filesystem::path(data) / "blobs/frames");

  port = StartServerBinary(server.get(), data, config);
  ASSERT_GT(port, 0);
  capture = v1::Capture::NewStub(
      grpc::CreateChannel("127.0.0.1:" + std::to_string(port), grpc::InsecureChannelCredentials()));
  int remaining = 0;
  for (const std::string& id : sessions) {
    v1::GetSessionRequest get;
    get.set_session_id(id);
    v1::SessionStatus status;
    const grpc::Status got = capture->GetSession(Ctx(token).get(), get, &status);
    const int files = FilesUnder(std::filesystem::path(data) / "blobs/frames" / id);
    if (got.ok()) {
      ++remaining;
      EXPECT_FALSE(acknowledged.count(id)) << id << ": deleted, then back";
      EXPECT_EQ(status.session().stored_frames(), kFrames) << id;
      EXPECT_EQ(files, kFrames) << id;
    } else {
      EXPECT_EQ(got.error_code(), grpc::StatusCode::NOT_FOUND) << got.error_message();
      EXPECT_EQ(files, 0) << id << ": deleted, but blobs are left";
    }
  }
  std::printf(
      "lifecycle crash test: %zu deletions acknowledged before the kill, %lld blob folders pending and %d "
      "frame files at the kill, %d of %d sessions left after the restart\n",
      acknowledged.size(), static_cast<long long>(cut), files_at_kill, remaining, kSessions);
  EXPECT_EQ(FilesUnder(std::filesystem::path(data) / "blobs/frames"), remaining * kFrames);
  // The quota is back: exactly the deleted sessions can be created again.
  for (int i = remaining; i < kSessions; ++i) {
    v1::Session session;
    EXPECT_TRUE(capture->CreateSession(Ctx(token).get(), TumSessionRequest(1), &session).ok()) << i;
  }
  v1::Session extra;
  EXPECT_EQ(capture->CreateSession(Ctx(token).get(), TumSessionRequest(1), &extra).error_code(),
            grpc::StatusCode::RESOURCE_EXHAUSTED);
  server->Kill(SIGTERM);
  EXPECT_EQ(server->Wait(), 0);

  auto db = SqliteDb::Open(data + "/rgbd.db");
  ASSERT_TRUE(db.ok());
  {
    std::lock_guard lock((*db)->mutex());
    Statement check(**db, "PRAGMA integrity_check");
    ASSERT_TRUE(*check.Step());
    EXPECT_EQ(check.Text(0), "ok");
    Statement pending(**db, "SELECT COUNT(*) FROM pending_deletions");
    ASSERT_TRUE(*pending.Step());
    EXPECT_EQ(pending.Int(0), 0);
  }
  db->reset();
  std::filesystem::remove_all(root);
}

}  // namespace
}  // namespace rgbd::server::testing
