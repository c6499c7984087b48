// Capture over gRPC on loopback with the real TUM frames: upload, read back byte-identical,
// every bad input with its status and nothing left behind, auth and ownership rules.
#include <opencv2/core.hpp>

#include "tests/integration/server_test_util.h"

namespace rgbd::server::testing {
namespace {

constexpr int kFrames = 200;

class CaptureTest : public ServerFixture {};

// Leases the (only) job with the worker token and streams its frames back.
std::vector<v1::Frame> FetchAll(v1::Worker::Stub& worker, const std::string& token,
                                v1::LeaseJobResponse* lease) {
  v1::LeaseJobRequest req;
  req.set_worker_id("test-worker");
  req.set_wait_ms(2000);
  EXPECT_TRUE(worker.LeaseJob(Ctx(token).get(), req, lease).ok());
  EXPECT_TRUE(lease->leased());
  v1::FetchFramesRequest fetch;
  fetch.set_job_id(lease->job().job_id());
  fetch.set_lease_id(lease->lease_id());
  auto ctx = Ctx(token, 120);
  auto reader = worker.FetchFrames(ctx.get(), fetch);
  std::vector<v1::Frame> frames;
  v1::Frame f;
  while (reader->Read(&f)) frames.push_back(f);
  EXPECT_TRUE(reader->Finish().ok());
  return frames;
}

TEST_F(CaptureTest, UploadsRealFramesAndReadsThemBackIdentical) {
  StartServer();
  const auto& tum = TumFrames(kFrames);
  ASSERT_EQ(static_cast<int>(tum.size()), kFrames);
  std::string session = CreateSession(kFrames, client_token_, "upload-1");
  std::vector<v1::Frame> frames;
  for (int i = 0; i < kFrames; ++i) frames.push_back(ToFrame(session, i, tum[i]));
  auto result = Stream(*capture_, client_token_, frames);
  ASSERT_TRUE(result.status.ok()) << result.status.error_message();
  ASSERT_EQ(static_cast<int>(result.acks.size()), kFrames);
  for (const auto& ack : result.acks) {
    EXPECT_EQ(ack.result(), v1::FrameAck::RESULT_STORED) << ack.index() << " " << ack.message();
  }
  // A resend of an acknowledged frame is a duplicate, nothing changes.
  auto again = Stream(*capture_, client_token_, {frames[5]});
  ASSERT_EQ(again.acks.size(), 1u);
  EXPECT_EQ(again.acks[0].result(), v1::FrameAck::RESULT_DUPLICATE);

  v1::GetSessionRequest get;
  get.set_session_id(session);
  v1::SessionStatus status;
  ASSERT_TRUE(capture_->GetSession(Ctx(client_token_).get(), get, &status).ok());
  ASSERT_EQ(status.stored_size(), 1);
  EXPECT_EQ(status.stored(0).begin(), 0);
  EXPECT_EQ(status.stored(0).end(), kFrames);
  EXPECT_EQ(status.session().stored_frames(), kFrames);

  // The same client_key resumes the same session.
  EXPECT_EQ(CreateSession(kFrames, client_token_, "upload-1"), session);

  v1::CommitSessionRequest commit;
  commit.set_session_id(session);
  v1::CommitSessionResponse committed;
  ASSERT_TRUE(capture_->CommitSession(Ctx(client_token_).get(), commit, &committed).ok());
  EXPECT_FALSE(committed.job_id().empty());
  v1::CommitSessionResponse committed_again;
  ASSERT_TRUE(capture_->CommitSession(Ctx(client_token_).get(), commit, &committed_again).ok());
  EXPECT_EQ(committed_again.job_id(), committed.job_id());

  v1::LeaseJobResponse lease;
  auto back = FetchAll(*worker_, worker_token_, &lease);
  EXPECT_EQ(lease.job().job_id(), committed.job_id());
  EXPECT_EQ(lease.job().frames(), kFrames);
  EXPECT_EQ(lease.session().calibration().color().fx(), 517.3);
  ASSERT_EQ(static_cast<int>(back.size()), kFrames);
  for (int i = 0; i < kFrames; ++i) {
    ASSERT_EQ(back[i].index(), i);
    EXPECT_EQ(back[i].color(), tum[i].color) << i;  // byte-identical payloads
    EXPECT_EQ(back[i].depth(), tum[i].depth) << i;
    EXPECT_EQ(back[i].color_timestamp(), tum[i].color_timestamp);
    auto depth = codec::DecodeDepthImage(codec::DepthCodec::kRvl, back[i].depth(), 640, 480);
    ASSERT_TRUE(depth.ok());
    EXPECT_EQ(cv::norm(*depth, tum[i].depth_image, cv::NORM_INF), 0.0) << i;  // depth exact
  }
}

TEST_F(CaptureTest, EveryBadInputGetsItsStatusAndLeavesNothing) {
  ServerOptions options;
  options.ingest.max_payload_bytes = 1 << 20;
  StartServer(options);
  const auto& tum = TumFrames(4);
  std::string session = CreateSession(10, client_token_);

  auto good = ToFrame(session, 0, tum[0]);
  auto bad_checksum = ToFrame(session, 1, tum[1]);
  bad_checksum.set_depth_xxh64(bad_checksum.depth_xxh64() ^ 1);
  auto truncated = ToFrame(session, 2, tum[2]);
  truncated.set_depth(tum[2].depth.substr(0, tum[2].depth.size() / 2));
  truncated.set_depth_xxh64(codec::Xxh64(truncated.depth()));
  auto corrupt_color = ToFrame(session, 3, tum[3]);
  std::string garbage = tum[3].color;
  for (size_t i = 200; i < garbage.size(); i += 7) garbage[i] = static_cast<char>(garbage[i] ^ 0x5a);
  garbage.resize(garbage.size() / 3);
  corrupt_color.set_color(garbage);
  corrupt_color.set_color_xxh64(codec::Xxh64(garbage));
  auto too_big = ToFrame(session, 4, tum[1]);
  too_big.set_color(std::string((1 << 20) + 1, 'x'));
  too_big.set_color_xxh64(codec::Xxh64(too_big.color()));
  auto out_of_range = ToFrame(session, 10, tum[1]);
  auto negative = ToFrame(session, -1, tum[1]);
  auto conflict = ToFrame(session, 0, tum[1]);  // index 0 again, other content
  auto empty = ToFrame(session, 5, tum[1]);
  empty.set_depth("");
  empty.set_depth_xxh64(codec::Xxh64(""));

  auto result = Stream(*capture_, client_token_,
                       {good, bad_checksum, truncated, corrupt_color, too_big, out_of_range,
                        negative, conflict, empty});
  ASSERT_TRUE(result.status.ok()) << result.status.error_message();
  ASSERT_EQ(result.acks.size(), 9u);
  const std::vector<std::pair<v1::FrameAck::Result, grpc::StatusCode>> expected = {
      {v1::FrameAck::RESULT_STORED, grpc::StatusCode::OK},
      {v1::FrameAck::RESULT_REJECTED, grpc::StatusCode::DATA_LOSS},
      {v1::FrameAck::RESULT_REJECTED, grpc::StatusCode::INVALID_ARGUMENT},
      {v1::FrameAck::RESULT_REJECTED, grpc::StatusCode::INVALID_ARGUMENT},
      {v1::FrameAck::RESULT_REJECTED, grpc::StatusCode::RESOURCE_EXHAUSTED},
      {v1::FrameAck::RESULT_REJECTED, grpc::StatusCode::OUT_OF_RANGE},
      {v1::FrameAck::RESULT_REJECTED, grpc::StatusCode::OUT_OF_RANGE},
      {v1::FrameAck::RESULT_REJECTED, grpc::StatusCode::ALREADY_EXISTS},
      {v1::FrameAck::RESULT_REJECTED, grpc::StatusCode::INVALID_ARGUMENT},
  };
  for (size_t i = 0; i < expected.size(); ++i) {
    EXPECT_EQ(result.acks[i].result(), expected[i].first) << i << " " << result.acks[i].message();
    EXPECT_EQ(result.acks[i].code(), static_cast<int>(expected[i].second))
        << i << " " << result.acks[i].message();
    if (expected[i].first == v1::FrameAck::RESULT_REJECTED) {
      EXPECT_FALSE(result.acks[i].message().empty());
    }
  }
  // Only the good frame is stored: one row, one blob, no temporary files.
  v1::GetSessionRequest get;
  get.set_session_id(session);
  v1::SessionStatus status;
  ASSERT_TRUE(capture_->GetSession(Ctx(client_token_).get(), get, &status).ok());
  ASSERT_EQ(status.stored_size(), 1);
  EXPECT_EQ(status.stored(0).begin(), 0);
  EXPECT_EQ(status.stored(0).end(), 1);
  EXPECT_EQ(CountFiles("frames"), 1);

  // A session declaring another size refuses the real frames (decoded size differs).
  v1::CreateSessionRequest small = TumSessionRequest(5);
  small.mutable_calibration()->mutable_color()->set_width(320);
  small.mutable_calibration()->mutable_color()->set_height(240);
  small.mutable_calibration()->mutable_color()->set_cx(160);  // inside the smaller image
  small.mutable_calibration()->mutable_color()->set_cy(120);
  v1::Session small_session;
  ASSERT_TRUE(capture_->CreateSession(Ctx(client_token_).get(), small, &small_session).ok());
  auto wrong_size = Stream(*capture_, client_token_, {ToFrame(small_session.session_id(), 0, tum[0])});
  ASSERT_EQ(wrong_size.acks.size(), 1u);
  EXPECT_EQ(wrong_size.acks[0].code(), static_cast<int>(grpc::StatusCode::INVALID_ARGUMENT));
  EXPECT_EQ(CountFiles("frames"), 1);

  // Unknown session: the stream ends NOT_FOUND.
  auto unknown = Stream(*capture_, client_token_, {ToFrame("s-nope", 0, tum[0])});
  EXPECT_EQ(unknown.status.error_code(), grpc::StatusCode::NOT_FOUND);
  // Another client's session is unknown to this one.
  auto foreign = Stream(*capture_, other_token_, {ToFrame(session, 1, tum[1])});
  EXPECT_EQ(foreign.status.error_code(), grpc::StatusCode::NOT_FOUND);

  // Empty session: commit refused.
  v1::CommitSessionRequest commit;
  commit.set_session_id(small_session.session_id());
  v1::CommitSessionResponse committed;
  EXPECT_EQ(capture_->CommitSession(Ctx(client_token_).get(), commit, &committed).error_code(),
            grpc::StatusCode::FAILED_PRECONDITION);
  // Committed session: new frames refused, the stream ends FAILED_PRECONDITION.
  commit.set_session_id(session);
  ASSERT_TRUE(capture_->CommitSession(Ctx(client_token_).get(), commit, &committed).ok());
  auto late = Stream(*capture_, client_token_, {ToFrame(session, 1, tum[1])});
  EXPECT_EQ(late.status.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_EQ(CountFiles("frames"), 1);

  // The server still serves other streams.
  std::string next = CreateSession(2, client_token_);
  auto ok = Stream(*capture_, client_token_, {ToFrame(next, 0, tum[0]), ToFrame(next, 1, tum[1])});
  ASSERT_EQ(ok.acks.size(), 2u);
  EXPECT_EQ(ok.acks[1].result(), v1::FrameAck::RESULT_STORED);
}

TEST_F(CaptureTest, CreateSessionValidatesAndLimits) {
  ServerOptions options;
  options.ingest.max_frames_per_session = 1000;
  StartServer(options);
  v1::Session s;
  auto too_many = TumSessionRequest(1001);
  EXPECT_EQ(capture_->CreateSession(Ctx(client_token_).get(), too_many, &s).error_code(),
            grpc::StatusCode::RESOURCE_EXHAUSTED);
  auto no_frames = TumSessionRequest(0);
  EXPECT_EQ(capture_->CreateSession(Ctx(client_token_).get(), no_frames, &s).error_code(),
            grpc::StatusCode::INVALID_ARGUMENT);
  auto no_size = TumSessionRequest(10);
  no_size.mutable_calibration()->mutable_color()->set_width(0);
  EXPECT_EQ(capture_->CreateSession(Ctx(client_token_).get(), no_size, &s).error_code(),
            grpc::StatusCode::INVALID_ARGUMENT);
  auto no_codec = TumSessionRequest(10);
  no_codec.set_depth_codec(v1::DEPTH_CODEC_UNSPECIFIED);
  EXPECT_EQ(capture_->CreateSession(Ctx(client_token_).get(), no_codec, &s).error_code(),
            grpc::StatusCode::INVALID_ARGUMENT);
}

TEST_F(CaptureTest, AuthenticationAndOwnership) {
  StartServer();
  const auto& tum = TumFrames(1);
  v1::Session s;
  auto request = TumSessionRequest(3);
  EXPECT_EQ(capture_->CreateSession(Ctx("").get(), request, &s).error_code(),
            grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_EQ(capture_->CreateSession(Ctx("rgbd_not_a_token").get(), request, &s).error_code(),
            grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_EQ(capture_->CreateSession(Ctx(worker_token_).get(), request, &s).error_code(),
            grpc::StatusCode::PERMISSION_DENIED);

  std::string mine = CreateSession(3, client_token_);
  ASSERT_TRUE(Stream(*capture_, client_token_, {ToFrame(mine, 0, tum[0])}).status.ok());
  v1::CommitSessionRequest commit;
  commit.set_session_id(mine);
  v1::CommitSessionResponse committed;
  ASSERT_TRUE(capture_->CommitSession(Ctx(client_token_).get(), commit, &committed).ok());

  // Another client sees neither the session nor the job: NOT_FOUND, like a missing id.
  v1::GetSessionRequest get;
  get.set_session_id(mine);
  v1::SessionStatus status;
  EXPECT_EQ(capture_->GetSession(Ctx(other_token_).get(), get, &status).error_code(),
            grpc::StatusCode::NOT_FOUND);
  v1::GetJobRequest get_job;
  get_job.set_job_id(committed.job_id());
  v1::Job job;
  EXPECT_EQ(jobs_->GetJob(Ctx(other_token_).get(), get_job, &job).error_code(),
            grpc::StatusCode::NOT_FOUND);
  v1::CancelJobRequest cancel;
  cancel.set_job_id(committed.job_id());
  EXPECT_EQ(jobs_->CancelJob(Ctx(other_token_).get(), cancel, &job).error_code(),
            grpc::StatusCode::NOT_FOUND);
  EXPECT_TRUE(jobs_->GetJob(Ctx(client_token_).get(), get_job, &job).ok());
  EXPECT_EQ(job.state(), v1::JOB_STATE_QUEUED);
  EXPECT_TRUE(jobs_->GetJob(Ctx(admin_token_).get(), get_job, &job).ok());

  // Lists: a client sees its own, an admin everyone's.
  std::string theirs = CreateSession(3, other_token_);
  ASSERT_TRUE(Stream(*capture_, other_token_, {ToFrame(theirs, 0, tum[0])}).status.ok());
  commit.set_session_id(theirs);
  ASSERT_TRUE(capture_->CommitSession(Ctx(other_token_).get(), commit, &committed).ok());
  v1::ListJobsResponse list;
  ASSERT_TRUE(jobs_->ListJobs(Ctx(client_token_).get(), {}, &list).ok());
  EXPECT_EQ(list.jobs_size(), 1);
  ASSERT_TRUE(jobs_->ListJobs(Ctx(admin_token_).get(), {}, &list).ok());
  EXPECT_EQ(list.jobs_size(), 2);
  v1::ListSessionsResponse sessions;
  ASSERT_TRUE(capture_->ListSessions(Ctx(other_token_).get(), {}, &sessions).ok());
  ASSERT_EQ(sessions.sessions_size(), 1);
  EXPECT_EQ(sessions.sessions(0).session_id(), theirs);

  // Only worker (and admin) tokens lease.
  v1::LeaseJobResponse lease;
  EXPECT_EQ(worker_->LeaseJob(Ctx(client_token_).get(), {}, &lease).error_code(),
            grpc::StatusCode::PERMISSION_DENIED);
  EXPECT_TRUE(worker_->LeaseJob(Ctx(worker_token_).get(), {}, &lease).ok());
  EXPECT_TRUE(lease.leased());
  // Workers do not read the Jobs service.
  EXPECT_EQ(jobs_->ListJobs(Ctx(worker_token_).get(), {}, &list).error_code(),
            grpc::StatusCode::PERMISSION_DENIED);
}

}  // namespace
}  // namespace rgbd::server::testing
