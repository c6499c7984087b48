// The client's upload against the real rgbd-server binary on loopback: frames read back through
// the worker's path (Worker.FetchFrames into SessionFrameSource) equal the dataset's, and an
// upload interrupted by kill -9 of the server resumes, sending only the missing frames.
// (Byte-level readback of the server's store is the server engineer's server_capture_test.)
#include <atomic>
#include <condition_variable>
#include <mutex>

#include <gtest/gtest.h>

#include "client/sdk/upload.h"
#include "common/codec/frame_codec_cv.h"
#include "common/dataset/dataset.h"
#include "rgbd/v1/rgbd.grpc.pb.h"
#include "tests/integration/client_e2e_util.h"
#include "worker/runner/session_source.h"

namespace rgbd::e2e {
namespace {

client::Connection Connect(const std::string& server, const std::string& token) {
  client::ChannelOptions options;
  options.server = server;
  options.token = token;
  auto connection = client::Connection::Open(options);
  EXPECT_TRUE(connection.ok()) << connection.status();
  return *std::move(connection);
}

// Leases the (only) queued job and reads its frames back as a worker would, comparing each with
// the dataset: depth exactly, colour exactly for PNG or within JPEG's error.
void ExpectSessionEqualsDataset(const std::string& server, const std::string& worker_token,
                                const std::string& job_id, const client::UploadOptions& options, bool exact_color) {
  client::Connection connection = Connect(server, worker_token);
  auto stub = v1::Worker::NewStub(connection.channel());
  v1::LeaseJobRequest request;
  request.set_worker_id("client-upload-test");
  request.set_wait_ms(5000);
  v1::LeaseJobResponse lease;
  auto context = connection.NewContext(std::chrono::seconds(20));
  ASSERT_TRUE(stub->LeaseJob(context.get(), request, &lease).ok());
  ASSERT_FALSE(lease.lease_id().empty()) << "no job to lease";
  EXPECT_EQ(lease.job().job_id(), job_id);
  const std::filesystem::path scratch = FreshDir("readback");
  auto source = runner::SessionFrameSource::Fetch(connection, lease, scratch.string());
  ASSERT_TRUE(source.ok()) << source.status();
  auto dataset = Dataset::Open(TumDir(), options.dataset);
  ASSERT_TRUE(dataset.ok());
  ASSERT_EQ((*source)->size(), dataset->size());
  EXPECT_NEAR((*source)->calibration().color.fx, dataset->calibration().color.fx, 1e-12);
  for (size_t i = 0; i < dataset->size(); ++i) {
    auto got = (*source)->LoadFrame(i);
    ASSERT_TRUE(got.ok()) << got.status();
    auto want = dataset->LoadFrame(i);
    ASSERT_TRUE(want.ok());
    ASSERT_EQ(cv::norm(got->depth, want->depth, cv::NORM_INF), 0.0) << "depth differs at frame " << i;
    EXPECT_EQ(got->depth_timestamp, want->depth_timestamp);
    EXPECT_EQ(got->color_timestamp, want->color_timestamp);
    if (exact_color) {
      ASSERT_EQ(cv::norm(got->color, want->color, cv::NORM_INF), 0.0) << "colour differs at frame " << i;
    } else {
      // Within the JPEG setting: exactly what encoding the original at that quality decodes to.
      auto jpeg = codec::EncodeColor(codec::ColorCodec::kJpeg, want->color, options.jpeg_quality);
      ASSERT_TRUE(jpeg.ok());
      auto expected = codec::DecodeColor(codec::ColorCodec::kJpeg, *jpeg, want->color.cols, want->color.rows);
      ASSERT_TRUE(expected.ok());
      ASSERT_EQ(cv::norm(got->color, *expected, cv::NORM_INF), 0.0) << "colour differs at frame " << i;
    }
  }
  std::filesystem::remove_all(scratch);
}

class ClientUploadTest : public ::testing::Test {
 protected:
  void SetUp() override {
    data_ = FreshDir(::testing::UnitTest::GetInstance()->current_test_info()->name());
    server_ = std::make_unique<ServerProcess>(data_);
    client_token_ = server_->Token("client", "client");
    worker_token_ = server_->Token("worker", "worker");
    ASSERT_TRUE(server_->Start({"--workers", "0"})) << server_->Log();
  }
  void TearDown() override {
    server_.reset();
    std::filesystem::remove_all(data_);
  }
  std::filesystem::path data_;
  std::unique_ptr<ServerProcess> server_;
  std::string client_token_, worker_token_;
};

TEST_F(ClientUploadTest, UploadedFramesReadBackAsTheDatasetsFrames) {
  client::UploadOptions options;
  options.dataset.max_frames = 40;
  options.color_codec = codec::ColorCodec::kPng;
  client::Connection connection = Connect(server_->grpc(), client_token_);
  auto result = client::Upload(connection, TumDir(), options);
  ASSERT_TRUE(result.ok()) << result.status() << "\n" << server_->Log();
  EXPECT_EQ(result->frames_sent, 40);
  EXPECT_EQ(result->frames_acknowledged, 40);
  EXPECT_FALSE(result->job_id.empty());
  // The same arguments again: the committed session's job, nothing sent.
  auto again = client::Upload(connection, TumDir(), options);
  ASSERT_TRUE(again.ok()) << again.status();
  EXPECT_EQ(again->job_id, result->job_id);
  EXPECT_EQ(again->frames_sent, 0);
  ExpectSessionEqualsDataset(server_->grpc(), worker_token_, result->job_id, options, /*exact_color=*/true);
}

TEST_F(ClientUploadTest, KillNineMidUploadThenTheSameUploadSendsOnlyTheMissingFrames) {
  client::UploadOptions options;  // all 200 frames, JPEG 95, the default depth codec
  options.max_retries = 1;
  options.initial_backoff = std::chrono::milliseconds(50);
  std::mutex mutex;
  std::condition_variable cv;
  int stored_at_kill = -1;
  int stored = 0;
  absl::StatusOr<client::UploadResult> first = absl::UnknownError("not run");
  {
    client::Connection connection = Connect(server_->grpc(), client_token_);
    std::thread upload([&] {
      first = client::Upload(connection, TumDir(), options, [&](const client::UploadProgress& p) {
        std::lock_guard<std::mutex> lock(mutex);
        stored = p.stored_frames;
        cv.notify_all();
      });
      std::lock_guard<std::mutex> lock(mutex);
      stored = 1 << 30;
      cv.notify_all();
    });
    {
      std::unique_lock<std::mutex> lock(mutex);
      cv.wait(lock, [&] { return stored >= 70; });
      stored_at_kill = stored;
    }
    server_->Kill(SIGKILL);
    upload.join();
  }
  ASSERT_LT(stored_at_kill, 200) << "the upload finished before the kill";
  ASSERT_FALSE(first.ok()) << "the upload cannot finish with its server dead";

  ASSERT_TRUE(server_->Start({"--workers", "0"})) << server_->Log();
  client::Connection connection = Connect(server_->grpc(), client_token_);
  options.max_retries = 8;
  auto second = client::Upload(connection, TumDir(), options);
  ASSERT_TRUE(second.ok()) << second.status() << "\n" << server_->Log();
  EXPECT_TRUE(second->resumed);
  // Every acknowledged frame survived the kill; only the others were sent again.
  EXPECT_GE(second->frames_already_stored, stored_at_kill);
  EXPECT_LT(second->frames_already_stored, 200);
  EXPECT_EQ(second->frames_sent, 200 - second->frames_already_stored);
  EXPECT_EQ(second->total_frames, 200);
  ExpectSessionEqualsDataset(server_->grpc(), worker_token_, second->job_id, options, /*exact_color=*/false);
}

TEST_F(ClientUploadTest, AnUploadRidesOutAServerRestartByItself) {
  client::UploadOptions options;
  options.dataset.max_frames = 120;
  options.max_retries = 20;
  options.initial_backoff = std::chrono::milliseconds(100);
  options.max_backoff = std::chrono::milliseconds(500);
  const int port = server_->grpc_port();
  client::Connection connection = Connect(server_->grpc(), client_token_);
  std::atomic<bool> killed{false};
  std::atomic<int> stored{0};
  absl::StatusOr<client::UploadResult> result = absl::UnknownError("not run");
  std::thread upload([&] {
    result = client::Upload(connection, TumDir(), options, [&](const client::UploadProgress& p) {
      stored = p.stored_frames;
    });
  });
  while (stored.load() < 40 && result.status().code() == absl::StatusCode::kUnknown) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  server_->Kill(SIGKILL);
  killed = true;
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  ASSERT_TRUE(server_->Start({"--workers", "0"}, port)) << server_->Log();
  upload.join();
  ASSERT_TRUE(result.ok()) << result.status() << "\n" << server_->Log();
  EXPECT_GE(result->retries, 1);
  // At most the unacknowledged window (and the frames being encoded) is sent twice.
  EXPECT_GE(result->frames_sent, 120);
  EXPECT_LE(result->frames_sent, 120 + options.window + 1);
  ExpectSessionEqualsDataset(server_->grpc(), worker_token_, result->job_id, options, /*exact_color=*/false);
}

}  // namespace
}  // namespace rgbd::e2e

namespace rgbd::e2e {
namespace {

TEST(ClientTlsTest, UploadsOverTlsWithTheServersCertificateAndFailsWithout) {
  const std::filesystem::path dir = FreshDir("tls");
  const std::string key = (dir / "key.pem").string(), cert = (dir / "cert.pem").string();
  RunResult openssl = RunProgram({"/usr/bin/openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", key,
                                  "-out", cert, "-days", "2", "-subj", "/CN=localhost", "-addext",
                                  "subjectAltName=IP:127.0.0.1,DNS:localhost"});
  ASSERT_EQ(openssl.code, 0) << "openssl could not make a test certificate";
  ServerProcess server(dir / "data");
  std::filesystem::create_directories(dir / "data");
  const std::string token = server.Token("client", "client");
  ASSERT_TRUE(server.Start({"--workers", "0", "--tls-cert", cert, "--tls-key", key})) << server.Log();

  client::ChannelOptions channel;
  channel.server = server.grpc();
  channel.token = token;
  channel.tls_ca_file = cert;
  auto connection = client::Connection::Open(channel);
  ASSERT_TRUE(connection.ok()) << connection.status();
  client::UploadOptions options;
  options.dataset.max_frames = 5;
  auto result = client::Upload(*connection, TumDir(), options);
  ASSERT_TRUE(result.ok()) << result.status() << "\n" << server.Log();
  EXPECT_EQ(result->frames_sent, 5);

  channel.tls_ca_file.clear();  // plain text to a TLS port
  auto plain = client::Connection::Open(channel);
  ASSERT_TRUE(plain.ok());
  options.max_retries = 0;
  options.call_timeout = std::chrono::milliseconds(3000);
  EXPECT_FALSE(client::Upload(*plain, TumDir(), options).ok());
  server.Kill(SIGTERM);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace rgbd::e2e
