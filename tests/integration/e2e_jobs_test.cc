// End to end with the real programs on loopback: `rgbd-server --workers 1` (which starts a real
// rgbd-worker running the real pipeline), `rgbd upload`, `rgbd watch`, `rgbd fetch`, `rgbd eval`
// on the real TUM fr1/rpy frames. mesh.drc must decode with Draco and trajectory.txt must evaluate
// against the ground truth.
#include <draco/compression/decode.h>
#include <draco/core/decoder_buffer.h>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "tests/integration/client_e2e_util.h"

namespace rgbd::e2e {
namespace {

std::string ReadFile(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

TEST(E2eJobsTest, UploadWatchFetchEval) {
  const std::filesystem::path dir = FreshDir("jobs");
  ServerProcess server(dir / "data");
  std::filesystem::create_directories(dir / "data");
  const std::string token = server.Token("client", "client");
  ASSERT_TRUE(server.Start({"--workers", "1"})) << server.Log();
  const std::vector<std::string> auth = {"--server", server.grpc(), "--token", token};
  auto cli = [&](std::vector<std::string> args) {
    std::vector<std::string> argv = {Bin("rgbd")};
    argv.insert(argv.end(), args.begin(), args.end());
    argv.insert(argv.end(), auth.begin(), auth.end());
    return RunProgram(argv, (dir / "cli.log").string());
  };

  RunResult upload = cli({"upload", TumDir(), "--max-frames", "60", "--json"});
  ASSERT_EQ(upload.code, 0) << ReadFile(dir / "cli.log");
  const nlohmann::json uploaded = nlohmann::json::parse(upload.out);
  const std::string job = uploaded.at("job");
  EXPECT_FALSE(uploaded.at("session").get<std::string>().empty());
  EXPECT_EQ(uploaded.at("frames_sent"), 60);

  RunResult watch = cli({"watch", job, "--json"});
  ASSERT_EQ(watch.code, 0) << ReadFile(dir / "cli.log") << "\n" << server.Log();
  EXPECT_EQ(nlohmann::json::parse(watch.out).at("state"), "succeeded");

  RunResult status = cli({"status", job, "--json"});
  ASSERT_EQ(status.code, 0);
  const nlohmann::json job_json = nlohmann::json::parse(status.out);
  EXPECT_EQ(job_json.at("state"), "succeeded");
  EXPECT_DOUBLE_EQ(job_json.at("progress").get<double>(), 1.0);
  EXPECT_EQ(job_json.at("error"), "");

  const std::filesystem::path out = dir / "fetched";
  RunResult fetch = cli({"fetch", job, "--out", out.string(), "--json"});
  ASSERT_EQ(fetch.code, 0) << ReadFile(dir / "cli.log");
  for (const char* name : {"mesh.drc", "mesh.ply", "mesh_depth_only.drc", "trajectory.txt", "report.json"}) {
    EXPECT_TRUE(std::filesystem::exists(out / name)) << name;
  }

  // mesh.drc decodes with Draco into a mesh with faces.
  const std::string drc = ReadFile(out / "mesh.drc");
  draco::DecoderBuffer buffer;
  buffer.Init(drc.data(), drc.size());
  draco::Decoder decoder;
  auto mesh = decoder.DecodeMeshFromBuffer(&buffer);
  ASSERT_TRUE(mesh.ok()) << mesh.status().error_msg_string();
  EXPECT_GT(mesh.value()->num_faces(), 100u);

  // trajectory.txt evaluates against the ground truth.
  RunResult eval = RunProgram({Bin("rgbd"), "eval", "--gt", TumDir() + "/groundtruth.txt", "--est", (out / "trajectory.txt").string(),
                        "--json"},
                       (dir / "cli.log").string());
  ASSERT_EQ(eval.code, 0) << ReadFile(dir / "cli.log");
  const nlohmann::json ate = nlohmann::json::parse(eval.out);
  EXPECT_GE(ate.at("pairs").get<int>(), 50);
  EXPECT_LT(ate.at("ate").at("rmse").get<double>(), 0.15) << "metres, 60 frames of fr1/rpy";

  const nlohmann::json report = nlohmann::json::parse(ReadFile(out / "report.json"));
  EXPECT_EQ(report.at("frames"), 60);

  server.Kill(SIGTERM);
  std::filesystem::remove_all(dir);
}

// The real rgbd-worker, started and killed by the test, against a server with short leases.
class E2eWorkerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = FreshDir(::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::create_directories(dir_ / "data");
    server_ = std::make_unique<ServerProcess>(dir_ / "data");
    client_token_ = server_->Token("client", "client");
    worker_token_ = server_->Token("worker", "worker");
    ASSERT_TRUE(server_->Start({"--workers", "0", "--lease-ms", "3000", "--max-attempts", "3"})) << server_->Log();
  }
  void TearDown() override {
    workers_.clear();
    server_.reset();
    std::filesystem::remove_all(dir_);
  }
  Process& StartWorker(const std::string& id) {
    workers_.push_back(std::make_unique<Process>());
    EXPECT_TRUE(workers_.back()->Start({Bin("rgbd-worker"), "--server", server_->grpc(), "--token", worker_token_,
                                        "--worker-id", id, "--scratch", (dir_ / id).string(), "--lease-wait-ms",
                                        "1000"},
                                       (dir_ / (id + ".log")).string()));
    return *workers_.back();
  }
  RunResult Cli(std::vector<std::string> args) {
    std::vector<std::string> argv = {Bin("rgbd")};
    argv.insert(argv.end(), args.begin(), args.end());
    argv.insert(argv.end(), {"--server", server_->grpc(), "--token", client_token_});
    return RunProgram(argv, (dir_ / "cli.log").string());
  }
  nlohmann::json Status(const std::string& job) {
    RunResult status = Cli({"status", job, "--json"});
    EXPECT_EQ(status.code, 0);
    return status.code == 0 ? nlohmann::json::parse(status.out) : nlohmann::json::object();
  }
  // Polls `rgbd status` until `until` holds or `seconds` pass.
  nlohmann::json WaitFor(const std::string& job, const std::function<bool(const nlohmann::json&)>& until,
                         double seconds) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
    nlohmann::json last;
    while (std::chrono::steady_clock::now() < deadline) {
      last = Status(job);
      if (!last.empty() && until(last)) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    return last;
  }
  std::string Upload(int frames) {
    RunResult upload = Cli({"upload", TumDir(), "--max-frames", std::to_string(frames), "--json", "--quiet"});
    EXPECT_EQ(upload.code, 0) << ReadFile(dir_ / "cli.log");
    return upload.code == 0 ? nlohmann::json::parse(upload.out).at("job").get<std::string>() : "";
  }

  std::filesystem::path dir_;
  std::unique_ptr<ServerProcess> server_;
  std::string client_token_, worker_token_;
  std::vector<std::unique_ptr<Process>> workers_;
};

TEST_F(E2eWorkerTest, KillNineAWorkerMidJobAndTheJobStillSucceeds) {
  const std::string job = Upload(60);
  ASSERT_FALSE(job.empty());
  Process& first = StartWorker("worker-a");
  nlohmann::json running = WaitFor(job, [](const nlohmann::json& j) { return j.value("progress", 0.0) > 0.05; }, 120);
  ASSERT_EQ(running.value("state", ""), "running") << running.dump();
  first.Kill(SIGKILL);
  StartWorker("worker-b");
  RunResult watch = Cli({"watch", job, "--json", "--quiet"});
  ASSERT_EQ(watch.code, 0) << ReadFile(dir_ / "cli.log") << "\n" << server_->Log();
  const nlohmann::json done = nlohmann::json::parse(watch.out);
  EXPECT_EQ(done.at("state"), "succeeded");
  EXPECT_EQ(done.at("worker"), "worker-b");
  EXPECT_EQ(done.at("attempts"), 2);
}

TEST_F(E2eWorkerTest, CancelARunningJobAndItsWorkerTakesTheNext) {
  const std::string job = Upload(60);
  ASSERT_FALSE(job.empty());
  StartWorker("worker-c");
  nlohmann::json running = WaitFor(job, [](const nlohmann::json& j) { return j.value("progress", 0.0) > 0.05; }, 120);
  ASSERT_EQ(running.value("state", ""), "running") << running.dump();
  const auto cancel_time = std::chrono::steady_clock::now();
  ASSERT_EQ(Cli({"cancel", job}).code, 0);
  nlohmann::json canceled = WaitFor(job, [](const nlohmann::json& j) { return j.value("state", "") == "canceled"; }, 5);
  EXPECT_EQ(canceled.value("state", ""), "canceled");
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - cancel_time).count(), 5.0);
  // The worker stops the canceled pipeline and leases the next job within seconds.
  const std::string next = Upload(20);
  nlohmann::json taken = WaitFor(next, [](const nlohmann::json& j) { return j.value("state", "") != "queued"; }, 15);
  EXPECT_EQ(taken.value("worker", ""), "worker-c") << taken.dump();
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - cancel_time).count(), 15.0);
  RunResult watch = Cli({"watch", next, "--json", "--quiet"});
  EXPECT_EQ(watch.code, 0) << ReadFile(dir_ / "cli.log");
}

}  // namespace
}  // namespace rgbd::e2e
