// The worker runner against the real rgbd-server binary: a worker killed with -9 mid-job loses
// its lease and the job succeeds on another worker; a canceled running job stops within seconds
// and its worker takes the next job.
//
// The workers are this test binary re-executed (env RGBD_TEST_WORKER_SERVER set) running the real
// rgbd_runner with a slow stand-in pipeline, so these checks of the lease protocol do not depend on
// the reconstruction pipeline; e2e_jobs_test runs the real rgbd-worker with the real pipeline.
#include <cstdlib>

#include <gtest/gtest.h>

#include "client/sdk/convert.h"
#include "client/sdk/jobs.h"
#include "client/sdk/upload.h"
#include "tests/integration/client_e2e_util.h"
#include "worker/runner/runner.h"

namespace rgbd::e2e {
namespace {

// The stand-in pipeline: reads every frame, then advances 10 % every 200 ms (2 s in all),
// writes mesh.drc and report.json.
absl::StatusOr<nlohmann::json> SlowPipeline(FrameSource& source, const std::string&, const std::string& out,
                                            const ProgressCallback& progress) {
  for (size_t i = 0; i < source.size(); ++i) {
    auto frame = source.LoadFrame(i);
    if (!frame.ok()) return frame.status();
  }
  for (int step = 1; step <= 10; ++step) {
    if (!progress("fusion", step / 10.0, step / 10.0)) return absl::CancelledError("stopped");
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  std::filesystem::create_directories(out);
  std::ofstream(std::filesystem::path(out) / "mesh.drc") << "not really a mesh";
  nlohmann::json report = {{"frames", source.size()}};
  std::ofstream(std::filesystem::path(out) / "report.json") << report.dump();
  return report;
}

// Runs as a worker process instead of the tests when the parent asked for one.
int RunAsWorkerIfAsked() {
  const char* server = std::getenv("RGBD_TEST_WORKER_SERVER");
  if (server == nullptr) return 0;
  runner::RunnerOptions options;
  options.channel.server = server;
  options.channel.token = std::getenv("RGBD_TEST_WORKER_TOKEN");
  options.worker_id = std::getenv("RGBD_TEST_WORKER_ID");
  options.lease_wait_ms = 500;
  options.heartbeat_period = std::chrono::milliseconds(200);
  runner::Runner runner(options, SlowPipeline);
  std::atomic<bool> never{false};
  const absl::Status status = runner.Run(never);
  std::fprintf(stderr, "worker ended: %s\n", status.ToString().c_str());
  std::_Exit(status.ok() ? 0 : 1);
}
const int kRunAsWorker = RunAsWorkerIfAsked();

class ClientWorkerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    data_ = FreshDir(::testing::UnitTest::GetInstance()->current_test_info()->name());
    server_ = std::make_unique<ServerProcess>(data_);
    client_token_ = server_->Token("client", "client");
    worker_token_ = server_->Token("worker", "worker");
    ASSERT_TRUE(server_->Start({"--workers", "0", "--lease-ms", "1500", "--max-attempts", "3"})) << server_->Log();
    client::ChannelOptions channel;
    channel.server = server_->grpc();
    channel.token = client_token_;
    connection_ = std::make_unique<client::Connection>(*client::Connection::Open(channel));
    jobs_ = std::make_unique<client::JobsClient>(*connection_);
  }
  void TearDown() override {
    workers_.clear();
    server_.reset();
    std::filesystem::remove_all(data_);
  }
  Process& StartWorker(const std::string& id) {
    ::setenv("RGBD_TEST_WORKER_SERVER", server_->grpc().c_str(), 1);
    ::setenv("RGBD_TEST_WORKER_TOKEN", worker_token_.c_str(), 1);
    ::setenv("RGBD_TEST_WORKER_ID", id.c_str(), 1);
    workers_.push_back(std::make_unique<Process>());
    EXPECT_TRUE(workers_.back()->Start({"/proc/self/exe"}, (data_ / (id + ".log")).string()));
    ::unsetenv("RGBD_TEST_WORKER_SERVER");
    return *workers_.back();
  }
  std::string UploadJob(int frames) {
    client::UploadOptions options;
    options.dataset.max_frames = frames;
    auto result = client::Upload(*connection_, TumDir(), options);
    EXPECT_TRUE(result.ok()) << result.status();
    return result.ok() ? result->job_id : "";
  }
  // Polls the job until `until` holds or `seconds` pass; returns the last version.
  v1::Job WaitFor(const std::string& job_id, const std::function<bool(const v1::Job&)>& until, double seconds) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
    v1::Job job;
    while (std::chrono::steady_clock::now() < deadline) {
      auto got = jobs_->GetJob(job_id);
      if (got.ok()) {
        job = *got;
        if (until(job)) break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    return job;
  }

  std::filesystem::path data_;
  std::unique_ptr<ServerProcess> server_;
  std::string client_token_, worker_token_;
  std::unique_ptr<client::Connection> connection_;
  std::unique_ptr<client::JobsClient> jobs_;
  std::vector<std::unique_ptr<Process>> workers_;
};

TEST_F(ClientWorkerTest, AWorkerKilledMidJobLosesItsLeaseAndTheJobSucceedsOnAnother) {
  const std::string job_id = UploadJob(20);
  ASSERT_FALSE(job_id.empty());
  Process& first = StartWorker("worker-a");
  v1::Job running = WaitFor(job_id, [](const v1::Job& j) { return j.progress() >= 0.2; }, 30);
  ASSERT_EQ(running.state(), v1::JOB_STATE_RUNNING) << client::JobToJson(running).dump();
  EXPECT_EQ(running.worker(), "worker-a");
  first.Kill(SIGKILL);
  const auto killed = std::chrono::steady_clock::now();
  StartWorker("worker-b");
  v1::Job done = WaitFor(job_id, [](const v1::Job& j) { return client::IsTerminal(j.state()); }, 30);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - killed).count();
  ASSERT_EQ(done.state(), v1::JOB_STATE_SUCCEEDED) << client::JobToJson(done).dump() << "\n" << server_->Log();
  EXPECT_EQ(done.worker(), "worker-b");
  EXPECT_EQ(done.attempts(), 2);
  EXPECT_LT(seconds, 1.5 + 10.0) << "lease (1.5 s) + run time";
  const std::filesystem::path out = data_ / "fetched";
  auto fetched = jobs_->Fetch(job_id, out.string());
  ASSERT_TRUE(fetched.ok()) << fetched.status();
  std::ifstream report(out / "report.json");
  EXPECT_EQ(nlohmann::json::parse(report)["frames"], 20);
}

TEST_F(ClientWorkerTest, ACanceledRunningJobStopsWithinSecondsAndItsWorkerTakesTheNext) {
  const std::string job_id = UploadJob(10);
  ASSERT_FALSE(job_id.empty());
  StartWorker("worker-c");
  v1::Job running = WaitFor(job_id, [](const v1::Job& j) { return j.progress() >= 0.2; }, 30);
  ASSERT_EQ(running.state(), v1::JOB_STATE_RUNNING) << client::JobToJson(running).dump();
  const auto cancel_time = std::chrono::steady_clock::now();
  auto canceled = jobs_->CancelJob(job_id);
  ASSERT_TRUE(canceled.ok()) << canceled.status();
  v1::Job after = WaitFor(job_id, [](const v1::Job& j) { return j.state() == v1::JOB_STATE_CANCELED; }, 5);
  EXPECT_EQ(after.state(), v1::JOB_STATE_CANCELED);
  // The worker stops at its next heartbeat and takes the next job (it would still be busy with the
  // canceled one for about 1.6 s if it did not stop).
  const std::string next_id = UploadJob(12);
  v1::Job next = WaitFor(next_id, [](const v1::Job& j) { return j.state() != v1::JOB_STATE_QUEUED; }, 10);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - cancel_time).count();
  EXPECT_EQ(next.worker(), "worker-c");
  EXPECT_LT(seconds, 5.0);
  v1::Job done = WaitFor(next_id, [](const v1::Job& j) { return client::IsTerminal(j.state()); }, 30);
  EXPECT_EQ(done.state(), v1::JOB_STATE_SUCCEEDED) << client::JobToJson(done).dump();
  auto artifacts = jobs_->ListArtifacts(job_id);
  ASSERT_TRUE(artifacts.ok());
  EXPECT_TRUE(artifacts->empty()) << "a canceled job uploads nothing";
  auto final_state = jobs_->GetJob(job_id);
  ASSERT_TRUE(final_state.ok());
  EXPECT_EQ(final_state->state(), v1::JOB_STATE_CANCELED);
}

}  // namespace
}  // namespace rgbd::e2e
