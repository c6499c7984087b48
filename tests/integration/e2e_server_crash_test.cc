// Issue 4, "Kill -9 the server mid-job and restart it: the job still succeeds;
// no job is lost or run twice concurrently", with the real programs on
// loopback: `rgbd-server --workers 0`, two real `rgbd-worker` processes running
// the real pipeline on TUM fr1/rpy frames, `rgbd upload|status| watch|list`.
//
// - Restart within the lease: the worker's heartbeats fail while the server is
// away, resume after
//   the restart (same port, same data directory), the lease in SQLite is still
//   live, so the job finishes under its first lease (attempts 1) and the other
//   worker never leases it.
// - Restart after the lease expired: the first heartbeat after the restart
// finds the lease
//   overdue, the job is re-queued and leased again (attempts 2); the first
//   holder is told `lease_lost`, uploads nothing and never completes it.
// In both: the job succeeds, it is the only job, and it has exactly the
// artifacts of one run.
#include <gtest/gtest.h>

#include <functional>
#include <nlohmann/json.hpp>
#include <regex>

#include "tests/integration/client_e2e_util.h"

namespace rgbd::e2e {
namespace {

std::string ReadFile(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

int CountOccurrences(const std::string& text, const std::string& what) {
  int n = 0;
  for (size_t at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) ++n;
  return n;
}

class E2eServerCrashTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = FreshDir(::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::create_directories(dir_ / "data");
    server_ = std::make_unique<ServerProcess>(dir_ / "data");
    client_token_ = server_->Token("client", "client");
    worker_token_ = server_->Token("worker", "worker");
  }
  void TearDown() override {
    workers_.clear();  // SIGKILL + wait, also when an assertion failed
    server_.reset();
    std::filesystem::remove_all(dir_);
  }
  // (Re)starts the server; after the first start it reuses the first port, as a
  // supervisor would (the workers know the server by its address).
  bool StartServer(int lease_ms) {
    const bool ok =
        server_->Start({"--workers", "0", "--lease-ms", std::to_string(lease_ms), "--max-attempts", "3"}, port_);
    if (ok) port_ = server_->grpc_port();
    return ok;
  }
  void StartWorker(const std::string& id) {
    // The worker logs to stdout (spdlog): through a shell into its log file, so the pipe of
    // Process never fills up and the test can read what the worker did.
    const std::string command = "exec " + Bin("rgbd-worker") + " --server 127.0.0.1:" + std::to_string(port_) +
                                " --token " + worker_token_ + " --worker-id " + id + " --scratch " +
                                (dir_ / id).string() + " --lease-wait-ms 1000 --heartbeat-ms 300 --threads 2 >> " +
                                (dir_ / (id + ".log")).string() + " 2>&1";
    workers_.push_back(std::make_unique<Process>());
    ASSERT_TRUE(workers_.back()->Start({"/bin/sh", "-c", command}));
  }
  std::string WorkerLog(const std::string& id) { return ReadFile(dir_ / (id + ".log")); }
  RunResult Cli(std::vector<std::string> args) {
    std::vector<std::string> argv = {Bin("rgbd")};
    argv.insert(argv.end(), args.begin(), args.end());
    argv.insert(argv.end(), {"--server", "127.0.0.1:" + std::to_string(port_), "--token", client_token_});
    return RunProgram(argv, (dir_ / "cli.log").string());
  }
  nlohmann::json WaitFor(const std::string& job, const std::function<bool(const nlohmann::json&)>& until,
                         double seconds) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
    nlohmann::json last;
    while (std::chrono::steady_clock::now() < deadline) {
      RunResult status = Cli({"status", job, "--json"});
      if (status.code == 0) {
        last = nlohmann::json::parse(status.out, nullptr, false);
        if (!last.is_discarded() && until(last)) break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    return last;
  }
  std::string Upload(int frames) {
    RunResult upload = Cli({"upload", TumDir(), "--max-frames", std::to_string(frames), "--json", "--quiet"});
    EXPECT_EQ(upload.code, 0) << ReadFile(dir_ / "cli.log");
    return upload.code == 0 ? nlohmann::json::parse(upload.out).at("job").get<std::string>() : "";
  }
  // Runs one job through a server crash: upload, two workers, kill -9 the
  // server once the pipeline is under way, keep it down `down_ms`, restart it
  // on the same port and data, watch the job to its end. Returns the final job
  // JSON.
  nlohmann::json RunThroughCrash(int lease_ms, int down_ms, std::string* job) {
    EXPECT_TRUE(StartServer(lease_ms)) << server_->Log();
    *job = Upload(30);
    if (job->empty()) return {};
    StartWorker("worker-a");
    StartWorker("worker-b");
    nlohmann::json running = WaitFor(
        *job, [](const nlohmann::json& j) { return j.value("progress", 0.0) > 0.05; }, 120);
    EXPECT_EQ(running.value("state", ""), "running") << running.dump();
    server_->Kill(SIGKILL);
    std::this_thread::sleep_for(std::chrono::milliseconds(down_ms));
    EXPECT_TRUE(StartServer(lease_ms)) << server_->Log();
    RunResult watch = Cli({"watch", *job, "--json", "--quiet"});
    EXPECT_EQ(watch.code, 0) << ReadFile(dir_ / "cli.log") << "\n"
                             << server_->Log() << "\n"
                             << WorkerLog("worker-a") << WorkerLog("worker-b");
    nlohmann::json done = nlohmann::json::parse(watch.out, nullptr, false);
    if (done.is_discarded()) return {};
    // No job lost and none made up: the list has exactly this one.
    RunResult list = Cli({"list", "--json"});
    EXPECT_EQ(list.code, 0);
    const nlohmann::json listed = nlohmann::json::parse(list.out, nullptr, false);
    EXPECT_FALSE(listed.is_discarded()) << list.out;
    if (!listed.is_discarded()) {
      const nlohmann::json& jobs = listed.is_array() ? listed : listed.value("jobs", nlohmann::json::array());
      EXPECT_EQ(jobs.size(), 1u) << list.out;
    }
    // One artifact per name: a stale lease uploaded nothing extra.
    RunResult fetch = Cli({"fetch", *job, "--out", (dir_ / "fetched").string(), "--json"});
    EXPECT_EQ(fetch.code, 0) << ReadFile(dir_ / "cli.log");
    for (const char* name : {"mesh.drc", "mesh.ply", "trajectory.txt", "report.json"}) {
      EXPECT_TRUE(std::filesystem::exists(dir_ / "fetched" / name)) << name;
    }
    return done;
  }

  std::filesystem::path dir_;
  std::unique_ptr<ServerProcess> server_;
  std::string client_token_, worker_token_;
  std::vector<std::unique_ptr<Process>> workers_;
  int port_ = 0;
};

TEST_F(E2eServerCrashTest, KillNineTheServerMidJobRestartWithinTheLease) {
  std::string job;
  // Lease 8 s, server away ~1 s: the lease outlives the crash.
  const nlohmann::json done = RunThroughCrash(8000, 1000, &job);
  ASSERT_FALSE(job.empty());
  EXPECT_EQ(done.value("state", ""), "succeeded") << done.dump();
  EXPECT_EQ(done.value("attempts", 0), 1) << "the job was leased again although its lease was live";
  const std::string holder = done.value("worker", "");
  const std::string other = holder == "worker-a" ? "worker-b" : "worker-a";
  const std::string holder_log = WorkerLog(holder);
  EXPECT_EQ(CountOccurrences(holder_log, "job " + job + ": leased"), 1) << holder_log;
  EXPECT_EQ(CountOccurrences(holder_log, "job " + job + ": succeeded"), 1) << holder_log;
  EXPECT_EQ(CountOccurrences(WorkerLog(other), "job " + job + ":"), 0) << WorkerLog(other);
  // The holder noticed the outage (failed heartbeats) and carried on.
  EXPECT_NE(holder_log.find("heartbeat failed"), std::string::npos) << holder_log;
}

TEST_F(E2eServerCrashTest, KillNineTheServerMidJobRestartAfterTheLeaseExpired) {
  std::string job;
  // Lease 1.5 s, server away 3 s: the lease is overdue when the server comes
  // back.
  const nlohmann::json done = RunThroughCrash(1500, 3000, &job);
  ASSERT_FALSE(job.empty());
  EXPECT_EQ(done.value("state", ""), "succeeded") << done.dump();
  EXPECT_EQ(done.value("attempts", 0), 2) << done.dump();
  // Exactly two leases of the job in all, exactly one success; the first lease
  // ended as lost.
  const std::string logs = WorkerLog("worker-a") + WorkerLog("worker-b");
  EXPECT_EQ(CountOccurrences(logs, "job " + job + ": leased"), 2) << logs;
  EXPECT_EQ(CountOccurrences(logs, "job " + job + ": succeeded"), 1) << logs;
  EXPECT_EQ(CountOccurrences(logs, "job " + job + ": lease_lost"), 1) << logs;
}

}  // namespace
}  // namespace rgbd::e2e
