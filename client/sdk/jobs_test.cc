#include "client/sdk/jobs.h"

#include <filesystem>
#include <fstream>
#include <random>
#include <thread>

#include <gtest/gtest.h>

#include "client/sdk/convert.h"
#include "client/sdk/fake_server.h"

namespace rgbd::client {
namespace {
namespace fs = std::filesystem;

std::string ReadFile(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

class JobsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ChannelOptions channel;
    channel.server = server_.address();
    channel.token = "secret";
    auto connection = Connection::Open(channel);
    ASSERT_TRUE(connection.ok());
    connection_ = std::make_unique<Connection>(*std::move(connection));
    client_ = std::make_unique<JobsClient>(*connection_);
    dir_ = fs::temp_directory_path() / ("rgbd_jobs_test_" + std::to_string(::getpid()) + "_" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    std::mt19937 rng(7);
    std::string big(25'000, '\0');
    for (char& c : big) c = static_cast<char>(rng());
    std::lock_guard<std::mutex> lock(server_.mutex);
    v1::Job job;
    job.set_job_id("j1");
    job.set_state(v1::JOB_STATE_QUEUED);
    server_.jobs["j1"] = job;
    server_.artifacts["j1"]["mesh.drc"] = big;
    server_.artifacts["j1"]["report.json"] = R"({"frames": 30})";
  }
  void TearDown() override { fs::remove_all(dir_); }

  testing::FakeServer server_;
  std::unique_ptr<Connection> connection_;
  std::unique_ptr<JobsClient> client_;
  fs::path dir_;
};

TEST_F(JobsTest, FetchWritesEveryArtifactVerified) {
  auto result = client_->Fetch("j1", dir_.string());
  ASSERT_TRUE(result.ok()) << result.status();
  ASSERT_EQ(result->artifacts.size(), 2u);
  EXPECT_EQ(ReadFile(dir_ / "mesh.drc"), server_.artifacts["j1"]["mesh.drc"]);
  EXPECT_EQ(ReadFile(dir_ / "report.json"), R"({"frames": 30})");
  EXPECT_FALSE(fs::exists(dir_ / ".mesh.drc.part"));
  // Fetching again downloads nothing.
  auto again = client_->Fetch("j1", dir_.string());
  ASSERT_TRUE(again.ok());
  for (const FetchedArtifact& artifact : again->artifacts) EXPECT_EQ(artifact.bytes_downloaded, 0) << artifact.name;
}

TEST_F(JobsTest, FetchResumesADroppedDownloadAtItsOffset) {
  server_.drop_fetch_after_chunks = 7;  // 7 of the 25 chunks of mesh.drc, then the stream drops
  FetchOptions options;
  options.initial_backoff = std::chrono::milliseconds(5);
  options.only = {"mesh.drc"};
  auto result = client_->Fetch("j1", dir_.string(), options);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->retries, 1);
  ASSERT_EQ(result->artifacts.size(), 1u);
  EXPECT_EQ(result->artifacts[0].bytes_downloaded, 25'000);  // nothing downloaded twice
  EXPECT_EQ(ReadFile(dir_ / "mesh.drc"), server_.artifacts["j1"]["mesh.drc"]);
  EXPECT_FALSE(fs::exists(dir_ / "report.json"));
}

TEST_F(JobsTest, FetchRefusesACorruptPartialFileAndRecoversOnRerun) {
  fs::create_directories(dir_);
  {
    std::ofstream part(dir_ / ".mesh.drc.part", std::ios::binary);
    part << "garbage that is not the artifact's prefix";
  }
  auto result = client_->Fetch("j1", dir_.string());
  ASSERT_FALSE(result.ok());
  EXPECT_EQ(result.status().code(), absl::StatusCode::kDataLoss);
  EXPECT_FALSE(fs::exists(dir_ / ".mesh.drc.part"));
  EXPECT_FALSE(fs::exists(dir_ / "mesh.drc"));
  auto rerun = client_->Fetch("j1", dir_.string());
  ASSERT_TRUE(rerun.ok()) << rerun.status();
  EXPECT_EQ(ReadFile(dir_ / "mesh.drc"), server_.artifacts["j1"]["mesh.drc"]);
}

TEST_F(JobsTest, FetchRefusesUnsafeNames) {
  {
    std::lock_guard<std::mutex> lock(server_.mutex);
    server_.artifacts["j1"]["../escape"] = "x";
  }
  auto result = client_->Fetch("j1", dir_.string());
  ASSERT_FALSE(result.ok());
  EXPECT_EQ(result.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_FALSE(fs::exists(dir_.parent_path() / "escape"));
}

TEST_F(JobsTest, WatchFollowsTheJobToItsEnd) {
  std::thread driver([&] {
    for (v1::JobState state : {v1::JOB_STATE_RUNNING, v1::JOB_STATE_SUCCEEDED}) {
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
      std::lock_guard<std::mutex> lock(server_.mutex);
      server_.jobs["j1"].set_state(state);
      server_.jobs["j1"].set_progress(state == v1::JOB_STATE_SUCCEEDED ? 1.0 : 0.5);
    }
  });
  std::vector<v1::JobState> seen;
  auto last = client_->WatchJob("j1", [&](const v1::Job& job) {
    seen.push_back(job.state());
    return true;
  });
  driver.join();
  ASSERT_TRUE(last.ok()) << last.status();
  EXPECT_EQ(last->state(), v1::JOB_STATE_SUCCEEDED);
  ASSERT_GE(seen.size(), 2u);
  EXPECT_EQ(seen.front(), v1::JOB_STATE_QUEUED);
  EXPECT_EQ(seen.back(), v1::JOB_STATE_SUCCEEDED);
}

TEST_F(JobsTest, GetListCancel) {
  auto job = client_->GetJob("j1");
  ASSERT_TRUE(job.ok());
  EXPECT_EQ(JobToJson(*job)["state"], "queued");
  EXPECT_EQ(client_->GetJob("nope").status().code(), absl::StatusCode::kNotFound);
  auto canceled = client_->CancelJob("j1");
  ASSERT_TRUE(canceled.ok());
  EXPECT_EQ(canceled->state(), v1::JOB_STATE_CANCELED);
  auto list = client_->ListJobs(10, v1::JOB_STATE_CANCELED);
  ASSERT_TRUE(list.ok());
  ASSERT_EQ(list->size(), 1u);
  EXPECT_EQ((*list)[0].job_id(), "j1");
  auto none = client_->ListJobs(10, v1::JOB_STATE_RUNNING);
  ASSERT_TRUE(none.ok());
  EXPECT_TRUE(none->empty());
}

// Unary calls carry a deadline (issue 11): a server that does not answer is DEADLINE_EXCEEDED
// after the client's call_timeout, not a hang.
TEST_F(JobsTest, UnaryCallsEndAtTheirDeadline) {
  server_.get_job_delay_ms = 30'000;
  JobsClient quick(*connection_, std::chrono::milliseconds(200));
  EXPECT_EQ(quick.GetJob("j1").status().code(), absl::StatusCode::kDeadlineExceeded);
  server_.get_job_delay_ms = 0;
  EXPECT_TRUE(quick.GetJob("j1").ok());
}

TEST(ConvertTest, CalibrationRoundTrips) {
  RgbdCalibration calibration;
  calibration.color.fx = 517.3;
  calibration.color.distortion = {0.26, -0.95, -0.005, 0.002, 1.16};
  calibration.depth.width = 320;
  calibration.depth_units_per_metre = 1000;
  calibration.depth_registered_to_color = false;
  calibration.color_from_depth = MakeRigid3d(Eigen::Quaterniond(Eigen::AngleAxisd(0.1, Eigen::Vector3d::UnitY())),
                                             Eigen::Vector3d(0.025, 0, 0));
  calibration.source = "published";
  calibration.source_detail = "TUM RGB-D Freiburg 2";
  auto back = FromProto(ToProto(calibration));
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->color.fx, 517.3);
  EXPECT_EQ(back->color.distortion, calibration.color.distortion);
  EXPECT_EQ(back->depth.width, 320);
  EXPECT_EQ(back->depth_units_per_metre, 1000);
  EXPECT_FALSE(back->depth_registered_to_color);
  EXPECT_TRUE(back->color_from_depth.isApprox(calibration.color_from_depth, 1e-12));
  EXPECT_EQ(back->source, "published");  // the job's report.json says where the numbers came from
  EXPECT_EQ(back->source_detail, "TUM RGB-D Freiburg 2");
  v1::SensorCalibration empty;
  EXPECT_FALSE(FromProto(empty).ok());
  EXPECT_EQ(JobStateFromName("canceled"), v1::JOB_STATE_CANCELED);
  EXPECT_EQ(JobStateFromName("bogus"), v1::JOB_STATE_UNSPECIFIED);
}

}  // namespace
}  // namespace rgbd::client
