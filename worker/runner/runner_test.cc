#include "worker/runner/runner.h"

#include <filesystem>
#include <fstream>
#include <thread>

#include <gtest/gtest.h>
#include <grpcpp/grpcpp.h>

#include "client/sdk/convert.h"
#include "client/sdk/upload.h"
#include "common/codec/frame_codec.h"
#include "rgbd/v1/rgbd.grpc.pb.h"

namespace rgbd::runner {
namespace {
namespace fs = std::filesystem;

const char kTum[] = "../shared/data/tum/rgbd_dataset_freiburg1_rpy";
constexpr int kFrames = 10;

// An in-process fake of the server's Worker service with one job over real TUM frames.
class FakeWorkerService final : public v1::Worker::Service {
 public:
  FakeWorkerService() {
    client::UploadOptions options;
    options.dataset.max_frames = kFrames;
    auto dataset = Dataset::Open(kTum, options.dataset);
    EXPECT_TRUE(dataset.ok()) << dataset.status();
    for (int i = 0; i < kFrames; ++i) {
      auto frame = dataset->LoadFrame(i);
      EXPECT_TRUE(frame.ok());
      auto encoded = client::EncodeFrame(*frame, i, options);
      EXPECT_TRUE(encoded.ok());
      frames.push_back(*encoded);
    }
    lease.mutable_job()->set_job_id("job-1");
    lease.mutable_job()->set_state(v1::JOB_STATE_RUNNING);
    lease.set_lease_id("lease-1");
    lease.set_lease_ms(3000);
    v1::Session* session = lease.mutable_session();
    session->set_session_id("session-1");
    *session->mutable_calibration() = client::ToProto(dataset->calibration());
    session->set_color_codec(v1::COLOR_CODEC_JPEG);
    session->set_depth_codec(static_cast<v1::DepthCodec>(codec::kDefaultDepthCodec));
    session->set_pipeline_options_json(R"({"depth_max": 3.0})");
    session->set_stored_frames(kFrames);
    session->set_committed(true);
    grpc::ServerBuilder builder;
    int port = 0;
    builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &port);
    builder.RegisterService(this);
    server_ = builder.BuildAndStart();
    address = "127.0.0.1:" + std::to_string(port);
  }
  ~FakeWorkerService() override { server_->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(1)); }

  grpc::Status LeaseJob(grpc::ServerContext* context, const v1::LeaseJobRequest* request,
                        v1::LeaseJobResponse* response) override {
    if (!Authorized(context)) return grpc::Status(grpc::StatusCode::UNAUTHENTICATED, "bad token");
    std::unique_lock<std::mutex> lock(mutex);
    worker_id = request->worker_id();
    if (cv.wait_for(lock, std::chrono::milliseconds(std::min(request->wait_ms(), 200)), [&] { return pending; })) {
      pending = false;
      *response = lease;
    }
    return grpc::Status::OK;
  }
  grpc::Status Heartbeat(grpc::ServerContext* context, const v1::HeartbeatRequest* request,
                         v1::HeartbeatResponse* response) override {
    std::lock_guard<std::mutex> lock(mutex);
    ++heartbeats;
    last_heartbeat = *request;
    EXPECT_EQ(request->lease_id(), "lease-1");
    response->set_cancel(cancel);
    response->set_lease_ms(3000);
    return grpc::Status::OK;
  }
  grpc::Status FetchFrames(grpc::ServerContext* context, const v1::FetchFramesRequest* request,
                           grpc::ServerWriter<v1::Frame>* writer) override {
    fetch_begins.push_back(request->begin());
    int sent = 0;
    for (const v1::Frame& frame : frames) {
      if (frame.index() < request->begin()) continue;
      if (drop_fetch_after >= 0 && sent >= drop_fetch_after) {
        drop_fetch_after = -1;
        return grpc::Status(grpc::StatusCode::UNAVAILABLE, "fake drop");
      }
      if (!writer->Write(frame)) break;
      ++sent;
    }
    return grpc::Status::OK;
  }
  grpc::Status UploadArtifact(grpc::ServerContext* context, grpc::ServerReader<v1::UploadArtifactRequest>* reader,
                              v1::UploadArtifactResponse* response) override {
    v1::UploadArtifactRequest request;
    std::string name, data;
    uint64_t xxh64 = 0;
    int messages = 0;
    while (reader->Read(&request)) {
      if (messages++ == 0) {
        name = request.name();
        if (request.lease_id() != "lease-1") return grpc::Status(grpc::StatusCode::FAILED_PRECONDITION, "lease");
      }
      data += request.data();
      if (request.xxh64() != 0) xxh64 = request.xxh64();
    }
    if (codec::Xxh64(data) != xxh64) return grpc::Status(grpc::StatusCode::DATA_LOSS, "checksum");
    std::lock_guard<std::mutex> lock(mutex);
    artifacts[name] = data;
    upload_messages[name] = messages;
    response->mutable_artifact()->set_name(name);
    response->mutable_artifact()->set_size(static_cast<int64_t>(data.size()));
    response->mutable_artifact()->set_xxh64(xxh64);
    return grpc::Status::OK;
  }
  grpc::Status CompleteJob(grpc::ServerContext* context, const v1::CompleteJobRequest* request,
                           v1::Job* response) override {
    std::lock_guard<std::mutex> lock(mutex);
    completed_report = request->report_json();
    ++completes;
    return grpc::Status::OK;
  }
  grpc::Status FailJob(grpc::ServerContext* context, const v1::FailJobRequest* request, v1::Job* response) override {
    std::lock_guard<std::mutex> lock(mutex);
    failed_error = request->error();
    failed_retryable = request->retryable();
    ++fails;
    return grpc::Status::OK;
  }

  bool Authorized(grpc::ServerContext* context) {
    auto it = context->client_metadata().find("authorization");
    return it != context->client_metadata().end() && std::string(it->second.data(), it->second.size()) == "Bearer w";
  }

  std::string address;
  std::vector<v1::Frame> frames;
  v1::LeaseJobResponse lease;
  std::mutex mutex;
  std::condition_variable cv;
  bool pending = true;
  bool cancel = false;
  int drop_fetch_after = -1;
  int heartbeats = 0;
  v1::HeartbeatRequest last_heartbeat;
  std::vector<int> fetch_begins;
  std::map<std::string, std::string> artifacts;
  std::map<std::string, int> upload_messages;
  std::string completed_report;
  int completes = 0;
  std::string failed_error;
  bool failed_retryable = false;
  int fails = 0;
  std::string worker_id;

 private:
  std::unique_ptr<grpc::Server> server_;
};

class RunnerTest : public ::testing::Test {
 protected:
  RunnerOptions Options() {
    RunnerOptions options;
    options.channel.server = service_.address;
    options.channel.token = "w";
    options.scratch_dir = (fs::temp_directory_path() / ("rgbd_runner_test_" + std::to_string(::getpid()))).string();
    options.lease_wait_ms = 200;
    options.heartbeat_period = std::chrono::milliseconds(100);
    options.upload_chunk_bytes = 1024;
    return options;
  }
  void TearDown() override { fs::remove_all(Options().scratch_dir); }
  FakeWorkerService service_;
  std::atomic<bool> stop_{false};
};

std::string WriteBytes(const fs::path& path, size_t n) {
  std::string bytes(n, '\0');
  for (size_t i = 0; i < n; ++i) bytes[i] = static_cast<char>((i * 131) ^ (i >> 3));
  std::ofstream(path, std::ios::binary).write(bytes.data(), static_cast<std::streamsize>(n));
  return bytes;
}

TEST_F(RunnerTest, RunsAJobOverTheSessionsFramesAndUploadsEveryArtifact) {
  service_.drop_fetch_after = 4;  // the frame stream drops once; the runner resumes at index 4
  std::string mesh;
  std::string seen_options;
  DatasetOptions dataset_options;
  dataset_options.max_frames = kFrames;
  auto dataset = Dataset::Open(kTum, dataset_options);
  ASSERT_TRUE(dataset.ok());
  Runner runner(Options(), [&](FrameSource& source, const std::string& options_json, const std::string& out,
                               const ProgressCallback& progress) -> absl::StatusOr<nlohmann::json> {
    seen_options = options_json;
    EXPECT_EQ(source.size(), static_cast<size_t>(kFrames));
    EXPECT_NEAR(source.calibration().color.fx, dataset->calibration().color.fx, 1e-9);
    for (size_t i = 0; i < source.size(); ++i) {
      auto frame = source.LoadFrame(i);
      if (!frame.ok()) return frame.status();
      auto original = dataset->LoadFrame(i);
      EXPECT_EQ(cv::norm(frame->depth, original->depth, cv::NORM_INF), 0.0) << "depth is lossless, frame " << i;
      EXPECT_EQ(frame->depth_timestamp, original->depth_timestamp);
      EXPECT_LT(cv::norm(frame->color, original->color, cv::NORM_L1) / (640.0 * 480 * 3), 3.0);
      if (!progress("odometry", (i + 1.0) / source.size(), 0.5 * (i + 1.0) / source.size())) {
        return absl::CancelledError("stopped");
      }
    }
    fs::create_directories(out);
    mesh = WriteBytes(fs::path(out) / "mesh.drc", 5000);
    std::ofstream(fs::path(out) / "report.json") << R"({"frames": 10})";
    return nlohmann::json{{"frames", 10}};
  });
  auto report = runner.RunOnce(stop_);
  ASSERT_TRUE(report.ok()) << report.status();
  ASSERT_TRUE(report->has_value());
  EXPECT_EQ((*report)->outcome, JobOutcome::kSucceeded) << (*report)->error;
  EXPECT_EQ((*report)->frames, kFrames);
  EXPECT_EQ((*report)->artifacts, 2);
  std::lock_guard<std::mutex> lock(service_.mutex);
  EXPECT_EQ(service_.fetch_begins, (std::vector<int>{0, 4}));
  EXPECT_EQ(seen_options, R"({"depth_max": 3.0})");
  EXPECT_EQ(service_.artifacts["mesh.drc"], mesh);
  EXPECT_EQ(service_.upload_messages["mesh.drc"], 5);  // 5000 bytes in 1024-byte chunks
  EXPECT_EQ(service_.artifacts["report.json"], R"({"frames": 10})");
  EXPECT_EQ(service_.completed_report, R"({"frames": 10})");
  EXPECT_EQ(service_.completes, 1);
  EXPECT_EQ(service_.fails, 0);
  EXPECT_GE(service_.heartbeats, 1);
  // The last heartbeat, sent before CompleteJob, reports every stage done.
  EXPECT_DOUBLE_EQ(service_.last_heartbeat.progress(), 1.0);
  EXPECT_EQ(service_.last_heartbeat.stage(), "upload");
  for (const v1::StageProgress& stage : service_.last_heartbeat.stages()) {
    EXPECT_DOUBLE_EQ(stage.fraction(), 1.0) << stage.name();
  }
  EXPECT_FALSE(service_.worker_id.empty());
  EXPECT_FALSE(fs::exists(fs::path(Options().scratch_dir) / "job-1-lease-1")) << "scratch is cleaned";
}

TEST_F(RunnerTest, ABadScanFailsTheJobWithoutRetryAndTheWorkerGoesOn) {
  Runner runner(Options(), [](FrameSource&, const std::string&, const std::string&,
                              const ProgressCallback&) -> absl::StatusOr<nlohmann::json> {
    return absl::InvalidArgumentError("too few frames with depth");
  });
  auto report = runner.RunOnce(stop_);
  ASSERT_TRUE(report.ok()) << report.status();
  ASSERT_TRUE(report->has_value());
  EXPECT_EQ((*report)->outcome, JobOutcome::kFailed);
  std::lock_guard<std::mutex> lock(service_.mutex);
  EXPECT_EQ(service_.fails, 1);
  EXPECT_FALSE(service_.failed_retryable);
  EXPECT_NE(service_.failed_error.find("too few frames with depth"), std::string::npos);
  EXPECT_EQ(service_.completes, 0);
  EXPECT_TRUE(service_.artifacts.empty());
}

TEST_F(RunnerTest, ATransientErrorFailsTheJobAsRetryable) {
  Runner runner(Options(), [](FrameSource&, const std::string&, const std::string&,
                              const ProgressCallback&) -> absl::StatusOr<nlohmann::json> {
    return absl::ResourceExhaustedError("out of memory");
  });
  auto report = runner.RunOnce(stop_);
  ASSERT_TRUE(report.ok());
  std::lock_guard<std::mutex> lock(service_.mutex);
  EXPECT_EQ(service_.fails, 1);
  EXPECT_TRUE(service_.failed_retryable);
}

TEST_F(RunnerTest, ACancelAtAHeartbeatStopsThePipelineAndUploadsNothing) {
  std::thread canceler([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    std::lock_guard<std::mutex> lock(service_.mutex);
    service_.cancel = true;
  });
  const auto start = std::chrono::steady_clock::now();
  Runner runner(Options(), [](FrameSource&, const std::string&, const std::string& out,
                              const ProgressCallback& progress) -> absl::StatusOr<nlohmann::json> {
    for (int i = 0; i < 1000; ++i) {
      if (!progress("fusion", i / 1000.0, i / 1000.0)) return absl::CancelledError("canceled");
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    fs::create_directories(out);
    std::ofstream(fs::path(out) / "report.json") << "{}";
    return nlohmann::json::object();
  });
  auto report = runner.RunOnce(stop_);
  canceler.join();
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  ASSERT_TRUE(report.ok());
  ASSERT_TRUE(report->has_value());
  EXPECT_EQ((*report)->outcome, JobOutcome::kCanceled);
  EXPECT_LT(seconds, 5.0);
  std::lock_guard<std::mutex> lock(service_.mutex);
  EXPECT_EQ(service_.completes, 0);
  EXPECT_EQ(service_.fails, 0);
  EXPECT_TRUE(service_.artifacts.empty());
}

TEST_F(RunnerTest, ALongStageWithoutCallbacksKeepsHeartbeating) {
  Runner runner(Options(), [](FrameSource&, const std::string&, const std::string& out,
                              const ProgressCallback& progress) -> absl::StatusOr<nlohmann::json> {
    progress("meshing", 0.0, 0.7);
    std::this_thread::sleep_for(std::chrono::milliseconds(800));
    fs::create_directories(out);
    std::ofstream(fs::path(out) / "report.json") << "{}";
    return nlohmann::json::object();
  });
  auto report = runner.RunOnce(stop_);
  ASSERT_TRUE(report.ok());
  EXPECT_EQ((*report)->outcome, JobOutcome::kSucceeded);
  std::lock_guard<std::mutex> lock(service_.mutex);
  EXPECT_GE(service_.heartbeats, 5);  // every 100 ms through the 800 ms stage
  ASSERT_GE(service_.last_heartbeat.stages_size(), 2);
  EXPECT_EQ(service_.last_heartbeat.stages(0).name(), "fetch");
  EXPECT_GE(service_.last_heartbeat.progress(), 0.7);
}

TEST_F(RunnerTest, RunStopsCleanlyWhenAskedAndRefusesABadToken) {
  {
    std::lock_guard<std::mutex> lock(service_.mutex);
    service_.pending = false;  // no job
  }
  Runner runner(Options(), [](FrameSource&, const std::string&, const std::string&,
                              const ProgressCallback&) -> absl::StatusOr<nlohmann::json> { return nlohmann::json{}; });
  std::thread stopper([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    stop_ = true;
  });
  EXPECT_TRUE(runner.Run(stop_).ok());
  stopper.join();
  EXPECT_EQ(runner.jobs_run(), 0);

  RunnerOptions bad = Options();
  bad.channel.token = "nope";
  std::atomic<bool> never{false};
  Runner refused(bad, [](FrameSource&, const std::string&, const std::string&,
                         const ProgressCallback&) -> absl::StatusOr<nlohmann::json> { return nlohmann::json{}; });
  EXPECT_EQ(refused.Run(never).code(), absl::StatusCode::kUnauthenticated);
}

}  // namespace
}  // namespace rgbd::runner
