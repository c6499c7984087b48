// Issue 11 on loopback with an in-process server: the auth rules not covered by
// server_capture_test / server_jobs_test (revocation, another client's
// artifacts over gRPC and HTTP, worker tokens on the gateway, only admins list
// everyone's jobs over HTTP) and every per-token limit (sessions, stored bytes,
// concurrent streams, idle streams), each exceeded once and named in its
// status. Frame size and frames per session are in server_capture_test.
#include <atomic>
#include <thread>

#include "tests/integration/server_test_util.h"
// After the Eigen headers pulled in above (httplib.h brings macros that break
// them).
#include <httplib.h>

namespace rgbd::server::testing {
namespace {

class TrustTest : public ServerFixture {
 protected:
  // Stores `frames` TUM frames in a new session of `token`, commits it and
  // returns the job id.
  std::string CommittedJob(const std::string& token, int frames) {
    const auto& tum = TumFrames(frames);
    std::string session = CreateSession(frames, token);
    std::vector<v1::Frame> batch;
    for (int i = 0; i < frames; ++i) batch.push_back(ToFrame(session, i, tum[i]));
    EXPECT_TRUE(Stream(*capture_, token, batch).status.ok());
    v1::CommitSessionRequest commit;
    commit.set_session_id(session);
    v1::CommitSessionResponse committed;
    EXPECT_TRUE(capture_->CommitSession(Ctx(token).get(), commit, &committed).ok());
    return committed.job_id();
  }
  // Leases the job as the worker, uploads one artifact and completes it.
  void RunJobWithArtifact(const std::string& job_id, const std::string& content) {
    v1::LeaseJobRequest request;
    request.set_wait_ms(1000);
    v1::LeaseJobResponse lease;
    ASSERT_TRUE(worker_->LeaseJob(Ctx(worker_token_).get(), request, &lease).ok());
    ASSERT_TRUE(lease.leased());
    ASSERT_EQ(lease.job().job_id(), job_id);
    auto ctx = Ctx(worker_token_);
    v1::UploadArtifactResponse uploaded;
    auto writer = worker_->UploadArtifact(ctx.get(), &uploaded);
    v1::UploadArtifactRequest chunk;
    chunk.set_job_id(job_id);
    chunk.set_lease_id(lease.lease_id());
    chunk.set_name("trajectory.txt");
    chunk.set_data(content);
    chunk.set_xxh64(codec::Xxh64(content));
    ASSERT_TRUE(writer->Write(chunk));
    writer->WritesDone();
    ASSERT_TRUE(writer->Finish().ok());
    v1::CompleteJobRequest complete;
    complete.set_job_id(job_id);
    complete.set_lease_id(lease.lease_id());
    complete.set_report_json("{}");
    v1::Job job;
    ASSERT_TRUE(worker_->CompleteJob(Ctx(worker_token_).get(), complete, &job).ok());
  }
};

TEST_F(TrustTest, AnotherClientsArtifactsAreNotFoundAndTokensCanBeRevoked) {
  ServerOptions options;
  options.token_cache_ms = 200;
  StartServer(options);
  const std::string job_id = CommittedJob(client_token_, 1);
  RunJobWithArtifact(job_id, "0 0 0 0 0 0 0 1\n");

  // gRPC: the owner and an admin see the artifact; another client gets
  // NOT_FOUND, exactly like a job id that does not exist.
  v1::ListArtifactsRequest list;
  list.set_job_id(job_id);
  v1::ListArtifactsResponse artifacts;
  ASSERT_TRUE(jobs_->ListArtifacts(Ctx(client_token_).get(), list, &artifacts).ok());
  EXPECT_EQ(artifacts.artifacts_size(), 1);
  EXPECT_TRUE(jobs_->ListArtifacts(Ctx(admin_token_).get(), list, &artifacts).ok());
  const grpc::Status theirs = jobs_->ListArtifacts(Ctx(other_token_).get(), list, &artifacts);
  list.set_job_id("j-0000000000000000");
  const grpc::Status missing = jobs_->ListArtifacts(Ctx(other_token_).get(), list, &artifacts);
  EXPECT_EQ(theirs.error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(missing.error_code(), grpc::StatusCode::NOT_FOUND);
  v1::FetchArtifactRequest fetch;
  fetch.set_job_id(job_id);
  fetch.set_name("trajectory.txt");
  {
    auto ctx = Ctx(other_token_);
    auto reader = jobs_->FetchArtifact(ctx.get(), fetch);
    v1::ArtifactChunk chunk;
    EXPECT_FALSE(reader->Read(&chunk));
    EXPECT_EQ(reader->Finish().error_code(), grpc::StatusCode::NOT_FOUND);
  }
  v1::WatchJobRequest watch;
  watch.set_job_id(job_id);
  {
    auto ctx = Ctx(other_token_);
    auto reader = jobs_->WatchJob(ctx.get(), watch);
    v1::Job job;
    EXPECT_FALSE(reader->Read(&job));
    EXPECT_EQ(reader->Finish().error_code(), grpc::StatusCode::NOT_FOUND);
  }

  // Another client cannot touch the owner's sessions either: streaming into one, committing it or
  // reading it is NOT_FOUND, and nothing is stored.
  {
    const auto& tum = TumFrames(2);
    const std::string open_session = CreateSession(2, client_token_);
    auto streamed = Stream(*capture_, other_token_, {ToFrame(open_session, 0, tum[0])});
    EXPECT_EQ(streamed.status.error_code(), grpc::StatusCode::NOT_FOUND);
    EXPECT_TRUE(streamed.acks.empty());
    v1::CommitSessionRequest commit;
    commit.set_session_id(open_session);
    v1::CommitSessionResponse committed;
    EXPECT_EQ(capture_->CommitSession(Ctx(other_token_).get(), commit, &committed).error_code(),
              grpc::StatusCode::NOT_FOUND);
    v1::GetSessionRequest get;
    get.set_session_id(open_session);
    v1::SessionStatus status;
    ASSERT_TRUE(capture_->GetSession(Ctx(client_token_).get(), get, &status).ok());
    EXPECT_EQ(status.session().stored_frames(), 0);
    EXPECT_FALSE(status.session().committed());
    EXPECT_EQ(capture_->GetSession(Ctx(other_token_).get(), get, &status).error_code(), grpc::StatusCode::NOT_FOUND);
  }

  // HTTP: another client's job and artifact are 404, a worker token is 403,
  // only an admin's list holds everyone's jobs.
  httplib::Client http("127.0.0.1", app_->http_port());
  auto get = [&](const std::string& path, const std::string& token) {
    httplib::Headers headers;
    if (!token.empty()) headers.insert({"Authorization", "Bearer " + token});
    auto res = http.Get(path.c_str(), headers);
    return res ? res->status : -1;
  };
  EXPECT_EQ(get("/v1/jobs/" + job_id + "/artifacts/trajectory.txt", client_token_), 200);
  EXPECT_EQ(get("/v1/jobs/" + job_id + "/artifacts/trajectory.txt", other_token_), 404);
  EXPECT_EQ(get("/v1/jobs/" + job_id + "/artifacts", other_token_), 404);
  EXPECT_EQ(get("/v1/jobs/" + job_id, worker_token_), 403);
  EXPECT_EQ(get("/v1/jobs/" + job_id, ""), 401);
  EXPECT_EQ(get("/v1/jobs/" + job_id, "rgbd_forged"), 401);
  const std::string other_job = CommittedJob(other_token_, 1);
  auto count_jobs = [&](const std::string& token) {
    auto res = http.Get("/v1/jobs", httplib::Headers{{"Authorization", "Bearer " + token}});
    if (!res || res->status != 200) return -1;
    int n = 0;
    for (size_t at = res->body.find("\"job\""); at != std::string::npos; at = res->body.find("\"job\"", at + 1)) ++n;
    return n;
  };
  EXPECT_EQ(count_jobs(client_token_), 1);
  EXPECT_EQ(count_jobs(other_token_), 1);
  EXPECT_EQ(count_jobs(admin_token_), 2);

  // Revocation: refused within the token cache's lifetime (200 ms here), on
  // gRPC and HTTP.
  v1::GetJobRequest get_job;
  get_job.set_job_id(other_job);
  v1::Job job;
  ASSERT_TRUE(jobs_->GetJob(Ctx(other_token_).get(), get_job, &job).ok());
  {
    auto db = SqliteDb::Open((dir_ / "rgbd.db").string());
    ASSERT_TRUE(db.ok());
    SystemClock clock;
    auto store = NewSqliteMetadataStore(db->get(), &clock);
    ASSERT_EQ(*store->RevokeTokens("client-b"), 1);
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(400));
  EXPECT_EQ(jobs_->GetJob(Ctx(other_token_).get(), get_job, &job).error_code(), grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_EQ(get("/v1/jobs/" + other_job, other_token_), 401);
  // The admin still sees the revoked client's job.
  EXPECT_TRUE(jobs_->GetJob(Ctx(admin_token_).get(), get_job, &job).ok());
}

TEST_F(TrustTest, SessionsPerTokenLimit) {
  ServerOptions options;
  options.ingest.max_sessions_per_token = 2;
  StartServer(options);
  v1::Session s;
  ASSERT_TRUE(capture_->CreateSession(Ctx(client_token_).get(), TumSessionRequest(3, "one"), &s).ok());
  ASSERT_TRUE(capture_->CreateSession(Ctx(client_token_).get(), TumSessionRequest(3, "two"), &s).ok());
  const grpc::Status third = capture_->CreateSession(Ctx(client_token_).get(), TumSessionRequest(3, "three"), &s);
  EXPECT_EQ(third.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_NE(third.error_message().find("max_sessions_per_token 2"), std::string::npos) << third.error_message();
  // A malformed request is refused before any limit is counted: a depth size of
  // 640 x 0.
  auto bad_depth = TumSessionRequest(3, "bad");
  bad_depth.mutable_calibration()->mutable_depth()->set_width(640);
  EXPECT_EQ(capture_->CreateSession(Ctx(other_token_).get(), bad_depth, &s).error_code(),
            grpc::StatusCode::INVALID_ARGUMENT);
  // Resuming an existing session by its key still works; other tokens have
  // their own count.
  EXPECT_TRUE(capture_->CreateSession(Ctx(client_token_).get(), TumSessionRequest(3, "two"), &s).ok());
  EXPECT_TRUE(capture_->CreateSession(Ctx(other_token_).get(), TumSessionRequest(3, "three"), &s).ok());
}

TEST_F(TrustTest, StoredBytesPerTokenLimit) {
  const auto& tum = TumFrames(4);
  const int64_t frame_bytes = static_cast<int64_t>(tum[0].color.size() + tum[0].depth.size());
  ServerOptions options;
  // Room for two frames of this size and a half, across all of the token's
  // sessions.
  options.ingest.max_bytes_per_token = frame_bytes * 5 / 2;
  StartServer(options);
  const std::string first = CreateSession(4, client_token_);
  auto r = Stream(*capture_, client_token_, {ToFrame(first, 0, tum[0])});
  ASSERT_TRUE(r.status.ok());
  ASSERT_EQ(r.acks[0].result(), v1::FrameAck::RESULT_STORED);
  // A second session of the same token shares the budget.
  const std::string second = CreateSession(4, client_token_);
  r = Stream(*capture_, client_token_,
             {ToFrame(second, 0, tum[0]), ToFrame(second, 1, tum[1]), ToFrame(second, 2, tum[2])});
  ASSERT_TRUE(r.status.ok()) << r.status.error_message();
  ASSERT_EQ(r.acks.size(), 3u);
  int stored = 0, refused = 0;
  for (const auto& ack : r.acks) {
    if (ack.result() == v1::FrameAck::RESULT_STORED) ++stored;
    if (ack.result() == v1::FrameAck::RESULT_REJECTED) {
      ++refused;
      EXPECT_EQ(ack.code(), static_cast<int>(grpc::StatusCode::RESOURCE_EXHAUSTED));
      EXPECT_NE(ack.message().find("max_bytes_per_token"), std::string::npos) << ack.message();
    }
  }
  // Frames differ in size a little: one or two of the three fit, the rest are
  // refused.
  EXPECT_GE(stored, 1);
  EXPECT_GE(refused, 1);
  EXPECT_EQ(stored + refused, 3);
  v1::GetSessionRequest get;
  get.set_session_id(second);
  v1::SessionStatus status;
  ASSERT_TRUE(capture_->GetSession(Ctx(client_token_).get(), get, &status).ok());
  EXPECT_EQ(status.session().stored_frames(),
            stored);  // a refused frame leaves nothing
  EXPECT_LE(status.session().stored_bytes() + frame_bytes / 2, options.ingest.max_bytes_per_token + frame_bytes);
  // Another token is not charged for it.
  const std::string theirs = CreateSession(4, other_token_);
  r = Stream(*capture_, other_token_, {ToFrame(theirs, 0, tum[0]), ToFrame(theirs, 1, tum[1])});
  ASSERT_EQ(r.acks.size(), 2u);
  EXPECT_EQ(r.acks[1].result(), v1::FrameAck::RESULT_STORED);
}

TEST_F(TrustTest, ConcurrentStreamsPerTokenAndIdleStreams) {
  ServerOptions options;
  options.ingest.max_streams_per_token = 1;
  options.ingest.idle_stream_timeout_ms = 600;
  StartServer(options);
  const auto& tum = TumFrames(2);
  const std::string session = CreateSession(2, client_token_);

  // One stream open with a frame sent (the server acknowledges a frame once the
  // next one is in or the stream ends, so no ack comes yet; the handler holds
  // the token's slot) ...
  auto open_ctx = Ctx(client_token_);
  auto open = capture_->StreamFrames(open_ctx.get());
  ASSERT_TRUE(open->Write(ToFrame(session, 0, tum[0])));
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  v1::FrameAck ack;
  // ... so a second one of the same token is refused, naming the limit; another
  // token's is not.
  auto second = Stream(*capture_, client_token_, {ToFrame(session, 1, tum[1])});
  EXPECT_EQ(second.status.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_NE(second.status.error_message().find("max_streams_per_token 1"), std::string::npos)
      << second.status.error_message();
  const std::string theirs = CreateSession(1, other_token_);
  EXPECT_TRUE(Stream(*capture_, other_token_, {ToFrame(theirs, 0, tum[0])}).status.ok());

  // The open stream now sends nothing more: the server cancels it after the
  // idle timeout ...
  const auto idle_start = std::chrono::steady_clock::now();
  while (open->Read(&ack)) {
  }
  const grpc::Status ended = open->Finish();
  const double idle_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - idle_start).count();
  EXPECT_EQ(ended.error_code(), grpc::StatusCode::CANCELLED) << ended.error_message();
  EXPECT_GE(idle_s, 0.2);  // 600 ms after the last frame, 200 ms of which passed above
  EXPECT_LT(idle_s, 5.0);
  // ... which frees the slot: the next frame goes in on a new stream; frame 0, received before
  // the stream went idle, was stored (a resend is a duplicate).
  // The slot is given back when the cancelled handler returns, which may be a moment after the
  // client saw the end (it finishes storing its last frame first): retry for up to 2 s.
  StreamResult resumed;
  for (int attempt = 0; attempt < 20; ++attempt) {
    resumed = Stream(*capture_, client_token_, {ToFrame(session, 0, tum[0]), ToFrame(session, 1, tum[1])});
    if (resumed.status.error_code() != grpc::StatusCode::RESOURCE_EXHAUSTED) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  ASSERT_TRUE(resumed.status.ok()) << resumed.status.error_message();
  ASSERT_EQ(resumed.acks.size(), 2u);
  EXPECT_EQ(resumed.acks[0].result(), v1::FrameAck::RESULT_DUPLICATE);
  EXPECT_EQ(resumed.acks[1].result(), v1::FrameAck::RESULT_STORED);
}

}  // namespace
}  // namespace rgbd::server::testing
