#include "client/sdk/upload.h"

#include <gtest/gtest.h>

#include <fstream>
#include <opencv2/imgcodecs.hpp>

#include "client/sdk/fake_server.h"

namespace rgbd::client {
namespace {

const char kTum[] = "../shared/data/tum/rgbd_dataset_freiburg1_rpy";

class UploadTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ChannelOptions channel;
    channel.server = server_.address();
    channel.token = "secret";
    auto connection = Connection::Open(channel);
    ASSERT_TRUE(connection.ok()) << connection.status();
    connection_ = std::make_unique<Connection>(*std::move(connection));
    options_.dataset.max_frames = 30;
    options_.initial_backoff = std::chrono::milliseconds(10);
  }
  int StoredFrames(const std::string& session) {
    std::lock_guard<std::mutex> lock(server_.mutex);
    return static_cast<int>(server_.frames[session].size());
  }

  testing::FakeServer server_;
  std::unique_ptr<Connection> connection_;
  UploadOptions options_;
};

TEST_F(UploadTest, StoresEveryFrameDecodableToTheDatasetAndCommits) {
  auto result = Upload(*connection_, kTum, options_);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->total_frames, 30);
  EXPECT_EQ(result->frames_sent, 30);
  EXPECT_EQ(result->frames_acknowledged, 30);
  EXPECT_EQ(result->frames_already_stored, 0);
  EXPECT_FALSE(result->job_id.empty());
  ASSERT_EQ(StoredFrames(result->session_id), 30);

  auto dataset = Dataset::Open(kTum, options_.dataset);
  ASSERT_TRUE(dataset.ok());
  std::lock_guard<std::mutex> lock(server_.mutex);
  const v1::Session& session = server_.sessions.at(result->session_id);
  EXPECT_EQ(session.calibration().color().width(), 640);
  EXPECT_NEAR(session.calibration().color().fx(), dataset->calibration().color.fx, 1e-9);
  EXPECT_EQ(session.depth_codec(), static_cast<v1::DepthCodec>(codec::kDefaultDepthCodec));
  for (int i : {0, 17, 29}) {
    auto frame = dataset->LoadFrame(i);
    ASSERT_TRUE(frame.ok());
    const v1::Frame& stored = server_.frames[result->session_id].at(i);
    EXPECT_DOUBLE_EQ(stored.depth_timestamp(), frame->depth_timestamp);
    std::vector<uint16_t> depth;
    ASSERT_TRUE(codec::DecodeDepth(codec::kDefaultDepthCodec, stored.depth(), 640, 480, &depth).ok());
    EXPECT_EQ(0, std::memcmp(depth.data(), frame->depth.ptr<uint16_t>(), depth.size() * 2)) << "frame " << i;
    cv::Mat color = cv::imdecode(std::vector<uchar>(stored.color().begin(), stored.color().end()), cv::IMREAD_COLOR);
    ASSERT_EQ(color.size(), frame->color.size());
    const double mean_abs = cv::norm(color, frame->color, cv::NORM_L1) / (640.0 * 480 * 3);
    EXPECT_LT(mean_abs, 3.0) << "JPEG 95 should stay close to the original";
  }
}

TEST_F(UploadTest, PngColourIsExact) {
  options_.color_codec = codec::ColorCodec::kPng;
  options_.dataset.max_frames = 3;
  auto result = Upload(*connection_, kTum, options_);
  ASSERT_TRUE(result.ok()) << result.status();
  auto dataset = Dataset::Open(kTum, options_.dataset);
  ASSERT_TRUE(dataset.ok());
  auto frame = dataset->LoadFrame(2);
  ASSERT_TRUE(frame.ok());
  std::lock_guard<std::mutex> lock(server_.mutex);
  const v1::Frame& stored = server_.frames[result->session_id].at(2);
  cv::Mat color = cv::imdecode(std::vector<uchar>(stored.color().begin(), stored.color().end()), cv::IMREAD_COLOR);
  EXPECT_EQ(cv::norm(color, frame->color, cv::NORM_INF), 0.0);
}

TEST_F(UploadTest, DroppedStreamIsRetriedAndSendsOnlyTheMissingFrames) {
  server_.drop_stream_after = 10;  // stores 10, drops the stream on the 11th
  auto result = Upload(*connection_, kTum, options_);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_GE(result->retries, 1);
  EXPECT_EQ(StoredFrames(result->session_id), 30);
  // 11 frames reached the server in the first stream, the other 20 (including the dropped 11th) in the next.
  EXPECT_EQ(server_.frames_received.load(), 31);
  EXPECT_EQ(server_.streams_opened.load(), 2);
}

TEST_F(UploadTest, RerunWithTheSameArgumentsResumesTheSession) {
  server_.drop_stream_after = 12;
  options_.max_retries = 0;  // the first run gives up at the drop, like an interrupted upload
  auto first = Upload(*connection_, kTum, options_);
  ASSERT_FALSE(first.ok());
  EXPECT_EQ(first.status().code(), absl::StatusCode::kUnavailable);

  options_.max_retries = 8;
  auto second = Upload(*connection_, kTum, options_);
  ASSERT_TRUE(second.ok()) << second.status();
  EXPECT_TRUE(second->resumed);
  EXPECT_EQ(second->frames_already_stored, 12);
  EXPECT_EQ(second->frames_sent, 18);
  EXPECT_EQ(StoredFrames(second->session_id), 30);

  // A third run finds the session committed: same job, nothing sent.
  auto third = Upload(*connection_, kTum, options_);
  ASSERT_TRUE(third.ok()) << third.status();
  EXPECT_EQ(third->job_id, second->job_id);
  EXPECT_EQ(third->frames_sent, 0);
}

TEST_F(UploadTest, DifferentArgumentsMakeADifferentSession) {
  const std::string key = UploadClientKey(kTum, options_);
  EXPECT_EQ(key, UploadClientKey(std::string(kTum) + "/", options_));
  UploadOptions other = options_;
  other.dataset.every = 2;
  EXPECT_NE(key, UploadClientKey(kTum, other));
  other = options_;
  other.pipeline_options_json = R"({"depth_max": 1.5})";
  EXPECT_NE(key, UploadClientKey(kTum, other));
}

TEST_F(UploadTest, LiveSessionsArePacedAtTheRate) {
  options_.dataset.max_frames = 5;
  options_.live = true;
  options_.rate_hz = 10.0;
  const auto start = std::chrono::steady_clock::now();
  auto result = Upload(*connection_, kTum, options_);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_GE(seconds, 0.4) << "5 frames at 10 Hz span 4 periods (unpaced they take about 0.1 s)";
  std::lock_guard<std::mutex> lock(server_.mutex);
  EXPECT_TRUE(server_.sessions.at(result->session_id).live());
  EXPECT_EQ(server_.frames[result->session_id].size(), 5u);
}

TEST_F(UploadTest, WrongTokenFailsWithoutRetrying) {
  ChannelOptions channel;
  channel.server = server_.address();
  channel.token = "wrong";
  auto connection = Connection::Open(channel);
  ASSERT_TRUE(connection.ok());
  auto result = Upload(*connection, kTum, options_);
  ASSERT_FALSE(result.ok());
  EXPECT_EQ(result.status().code(), absl::StatusCode::kUnauthenticated);
}

TEST_F(UploadTest, RejectsBadOptionsAndMissingDatasets) {
  options_.jpeg_quality = 0;
  EXPECT_EQ(Upload(*connection_, kTum, options_).status().code(), absl::StatusCode::kInvalidArgument);
  options_.jpeg_quality = 95;
  options_.pipeline_options_json = "[1, 2]";
  EXPECT_EQ(Upload(*connection_, kTum, options_).status().code(), absl::StatusCode::kInvalidArgument);
  options_.pipeline_options_json = "";
  EXPECT_FALSE(Upload(*connection_, "../shared/data/no-such-dataset", options_).ok());
}

TEST_F(UploadTest, AMalformedCalibrationFileIsAnErrorNotACrash) {
  // An input the calibration fuzzer found (server/fuzz/findings/calibration): OpenCV throws
  // from inside ReadCalibration on it; the upload reports it instead of terminating.
  const std::string path = ::testing::TempDir() + "/bad_calibration.json";
  {
    std::ofstream out(path);
    out << R"({"color": {"width": 640, "height": 480, "fx": 500, "fy": 500, "cx": 320, "cy": 240}, )"
        << R"("color_from_depth": [1, 2, 3]})";
  }
  options_.dataset.calibration_file = path;
  auto result = Upload(*connection_, kTum, options_);
  EXPECT_FALSE(result.ok());
  EXPECT_EQ(StoredFrames(result.ok() ? result->session_id : ""), 0);
}

TEST(ChannelTest, ChecksTheServerAddress) {
  ChannelOptions options;
  std::string why;
  EXPECT_FALSE(options.Check(&why));
  options.server = "localhost";
  EXPECT_FALSE(options.Check(&why));
  options.server = "localhost:1";
  EXPECT_TRUE(options.Check(&why)) << why;
  options.tls_ca_file = "/no/such/ca.pem";
  EXPECT_EQ(Connection::Open(options).status().code(), absl::StatusCode::kNotFound);
}

TEST(BackoffTest, DoublesUpToTheCap) {
  Backoff backoff(std::chrono::milliseconds(100), std::chrono::milliseconds(350));
  EXPECT_EQ(backoff.Next().count(), 100);
  EXPECT_EQ(backoff.Next().count(), 200);
  EXPECT_EQ(backoff.Next().count(), 350);
  EXPECT_EQ(backoff.Next().count(), 350);
}

}  // namespace
}  // namespace rgbd::client
