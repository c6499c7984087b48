// Input hardening of the server (issue 26) over gRPC on loopback, with the real TUM frames:
// each stored frame is acknowledged as soon as it is durable (not when the next frame arrives),
// frame timestamps must be finite seconds in range, CreateSession refuses what docs/api.md
// forbids, and local workers get their token through the environment, never argv.
#include <sys/stat.h>

#include <chrono>
#include <fstream>
#include <functional>
#include <limits>
#include <thread>

#include "tests/integration/server_test_util.h"

namespace rgbd::server::testing {
namespace {

constexpr double kNan = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

class InputsTest : public ServerFixture {};

std::string ReadFile(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

TEST_F(InputsTest, EachFrameIsAcknowledgedOnceDurableWithoutWaitingForTheNext) {
  StartServer();
  const auto& tum = TumFrames(2);
  const std::string session = CreateSession(2, client_token_);
  // A window of one: the client sends nothing more until it has the ack. Before, the ack of a
  // stored frame went out only with the next frame or the half-close, so this Read() waited
  // until the deadline.
  auto ctx = Ctx(client_token_, 10);
  auto stream = capture_->StreamFrames(ctx.get());
  v1::GetSessionRequest get;
  get.set_session_id(session);
  for (int i = 0; i < 2; ++i) {
    ASSERT_TRUE(stream->Write(ToFrame(session, i, tum[i])));
    v1::FrameAck ack;
    const auto start = std::chrono::steady_clock::now();
    ASSERT_TRUE(stream->Read(&ack)) << "no ack for frame " << i << " while the stream stays open";
    EXPECT_LT(std::chrono::steady_clock::now() - start, std::chrono::seconds(5));
    EXPECT_EQ(ack.index(), i);
    EXPECT_EQ(ack.result(), v1::FrameAck::RESULT_STORED) << ack.message();
    // Acknowledged means durable: the session lists it while the stream is still open.
    v1::SessionStatus status;
    ASSERT_TRUE(capture_->GetSession(Ctx(client_token_).get(), get, &status).ok());
    EXPECT_EQ(status.session().stored_frames(), i + 1);
  }
  // A paused capture: nothing more is sent for a while, and nothing is owed either.
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  stream->WritesDone();
  v1::FrameAck extra;
  EXPECT_FALSE(stream->Read(&extra));
  EXPECT_TRUE(stream->Finish().ok());
}

TEST_F(InputsTest, TimestampsMustBeFiniteSecondsInRange) {
  StartServer();
  const auto& tum = TumFrames(2);
  const std::string session = CreateSession(10, client_token_);
  std::vector<v1::Frame> frames;
  const std::vector<std::pair<double, double>> bad = {{kNan, 1.0},   {1.0, kNan},  {kInf, 1.0}, {1.0, -kInf},
                                                      {-1e300, 1.0}, {1.0, 1e300}, {-0.5, 1.0}};
  for (size_t i = 0; i < bad.size(); ++i) {
    v1::Frame f = ToFrame(session, static_cast<int>(i) + 1, tum[1]);
    f.set_color_timestamp(bad[i].first);
    f.set_depth_timestamp(bad[i].second);
    frames.push_back(f);
  }
  frames.push_back(ToFrame(session, 0, tum[0]));  // a good frame after them is stored
  v1::Frame conflict = ToFrame(session, 0, tum[1]);
  frames.push_back(conflict);
  auto result = Stream(*capture_, client_token_, frames);
  ASSERT_TRUE(result.status.ok()) << result.status.error_message();
  ASSERT_EQ(result.acks.size(), frames.size());
  for (size_t i = 0; i < bad.size(); ++i) {
    const v1::FrameAck& ack = result.acks[i];
    EXPECT_EQ(ack.result(), v1::FrameAck::RESULT_REJECTED) << i;
    EXPECT_EQ(ack.code(), static_cast<int>(grpc::StatusCode::INVALID_ARGUMENT)) << i << " " << ack.message();
    EXPECT_NE(ack.message().find("timestamp"), std::string::npos) << ack.message();
    EXPECT_EQ(ack.message().find("sqlite"), std::string::npos) << ack.message();
  }
  EXPECT_EQ(result.acks[bad.size()].result(), v1::FrameAck::RESULT_STORED) << result.acks[bad.size()].message();
  // A duplicate index with other content is still ALREADY_EXISTS, in our words.
  const v1::FrameAck& again = result.acks.back();
  EXPECT_EQ(again.code(), static_cast<int>(grpc::StatusCode::ALREADY_EXISTS)) << again.message();
  EXPECT_NE(again.message().find("already stored"), std::string::npos) << again.message();
  EXPECT_EQ(again.message().find("sqlite"), std::string::npos) << again.message();
  EXPECT_EQ(CountFiles("frames"), 1);
}

TEST_F(InputsTest, CreateSessionRefusesWhatTheApiForbidsNamingTheField) {
  StartServer();
  struct Case {
    const char* field;
    std::function<void(v1::CreateSessionRequest&)> change;
  };
  const std::vector<Case> cases = {
      {"pipeline_options_json", [](auto& r) { r.set_pipeline_options_json("[1, 2, 3]"); }},
      {"pipeline_options_json", [](auto& r) { r.set_pipeline_options_json("{no json"); }},
      {"calibration.color.distortion",
       [](auto& r) {
         for (int i = 0; i < 100; ++i) r.mutable_calibration()->mutable_color()->add_distortion(0.0);
       }},
      {"calibration.depth_to_color_affine",
       [](auto& r) {
         for (int i = 0; i < 7; ++i) r.mutable_calibration()->add_depth_to_color_affine(i == 0 || i == 4 ? 1.0 : 0.0);
       }},
      {"calibration.color.fx", [](auto& r) { r.mutable_calibration()->mutable_color()->set_fx(kNan); }},
      {"calibration.color.fy", [](auto& r) { r.mutable_calibration()->mutable_color()->set_fy(-1.0); }},
      {"calibration.color.cx", [](auto& r) { r.mutable_calibration()->mutable_color()->set_cx(-3.0); }},
      {"calibration.depth_units_per_metre", [](auto& r) { r.mutable_calibration()->set_depth_units_per_metre(0); }},
      {"calibration.color.width",
       [](auto& r) {
         r.mutable_calibration()->mutable_color()->set_width(16384);
         r.mutable_calibration()->mutable_color()->set_height(16384);
       }},
  };
  for (const Case& c : cases) {
    v1::CreateSessionRequest request = TumSessionRequest(10);
    c.change(request);
    v1::Session session;
    const grpc::Status status = capture_->CreateSession(Ctx(client_token_).get(), request, &session);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << c.field << ": " << status.error_message();
    EXPECT_NE(status.error_message().find(c.field), std::string::npos) << c.field << ": " << status.error_message();
  }
  // Nothing was created, and the fixture's own request still passes.
  v1::ListSessionsResponse list;
  ASSERT_TRUE(capture_->ListSessions(Ctx(client_token_).get(), {}, &list).ok());
  EXPECT_EQ(list.sessions_size(), 0);
  EXPECT_FALSE(CreateSession(10, client_token_).empty());
}

TEST_F(InputsTest, LocalWorkersGetTheTokenThroughTheEnvironmentNotArgv) {
  // A stand-in for rgbd-worker that records how it was started, then waits to be stopped.
  const auto bin = FreshDir("InputsTestWorkerBin");
  const auto script = bin / "fake-worker";
  std::ofstream(script) << "#!/bin/sh\n"
                        << "tr '\\000' ' ' < /proc/$$/cmdline > '" << (bin / "cmdline.tmp").string() << "'\n"
                        << "printf '%s' \"$RGBD_TOKEN\" > '" << (bin / "token.tmp").string() << "'\n"
                        << "mv '" << (bin / "cmdline.tmp").string() << "' '" << (bin / "cmdline").string() << "'\n"
                        << "mv '" << (bin / "token.tmp").string() << "' '" << (bin / "token").string() << "'\n"
                        << "exec sleep 60\n";
  ASSERT_EQ(::chmod(script.c_str(), 0755), 0);
  ServerOptions options;
  StartServer(options);  // first without workers: the fixture's tokens and directory
  app_.reset();
  options.data_dir = dir_.string();
  options.listen = "127.0.0.1:0";
  options.http = "";
  options.workers = 1;
  options.worker_binary = script.string();
  options.drain_seconds = 1;
  auto app = ServerApp::Start(options);
  ASSERT_TRUE(app.ok()) << app.status();
  app_ = std::move(*app);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  while (!std::filesystem::exists(bin / "token") && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ASSERT_TRUE(std::filesystem::exists(bin / "token")) << "the fake worker did not start";
  const std::string cmdline = ReadFile(bin / "cmdline");
  const std::string token = ReadFile(bin / "token");
  // What every local user sees in /proc/PID/cmdline: the server's address, no token.
  EXPECT_NE(cmdline.find("--server 127.0.0.1:" + std::to_string(app_->grpc_port())), std::string::npos) << cmdline;
  // The environment carries a worker token the server accepts, and argv does not.
  ASSERT_EQ(token.rfind("rgbd_", 0), 0u) << "RGBD_TOKEN='" << token << "'";
  EXPECT_EQ(cmdline.find("--token"), std::string::npos) << cmdline;
  EXPECT_EQ(cmdline.find(token), std::string::npos) << cmdline;
  auto channel =
      grpc::CreateChannel("127.0.0.1:" + std::to_string(app_->grpc_port()), grpc::InsecureChannelCredentials());
  auto worker = v1::Worker::NewStub(channel);
  v1::LeaseJobRequest lease;
  lease.set_wait_ms(0);
  v1::LeaseJobResponse leased;
  const grpc::Status status = worker->LeaseJob(Ctx(token).get(), lease, &leased);
  EXPECT_TRUE(status.ok()) << status.error_message();
  EXPECT_FALSE(leased.leased());
  app_.reset();  // stops the fake worker (SIGTERM)
  std::filesystem::remove_all(bin);
}

}  // namespace
}  // namespace rgbd::server::testing
