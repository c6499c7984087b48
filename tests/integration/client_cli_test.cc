// The `rgbd` job commands (upload, status, watch, list, cancel, fetch) against the real
// rgbd-server on loopback, with no worker: exit codes, the --json shapes of docs/CONTRACT.md,
// resume by rerunning the same upload, one-line reasons on stderr, RGBD_SERVER / RGBD_TOKEN.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "tests/integration/client_e2e_util.h"

namespace rgbd::e2e {
namespace {

std::string ReadFile(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

class ClientCliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = FreshDir(::testing::UnitTest::GetInstance()->current_test_info()->name());
    server_ = std::make_unique<ServerProcess>(dir_ / "data");
    std::filesystem::create_directories(dir_ / "data");
    token_ = server_->Token("client", "client");
    ASSERT_TRUE(server_->Start({"--workers", "0"})) << server_->Log();
  }
  void TearDown() override {
    server_.reset();
    std::filesystem::remove_all(dir_);
  }
  // Runs `rgbd ARGS --server S --token T`; stderr goes to err_.
  RunResult Cli(std::vector<std::string> args, bool auth = true) {
    std::vector<std::string> argv = {Bin("rgbd")};
    argv.insert(argv.end(), args.begin(), args.end());
    if (auth) {
      argv.insert(argv.end(), {"--server", server_->grpc(), "--token", token_});
    }
    std::filesystem::remove(dir_ / "err.txt");
    return RunProgram(argv, (dir_ / "err.txt").string());
  }
  std::string Err() { return ReadFile(dir_ / "err.txt"); }

  std::filesystem::path dir_;
  std::unique_ptr<ServerProcess> server_;
  std::string token_;
};

TEST_F(ClientCliTest, UploadStatusListCancelFetchWatch) {
  RunResult upload = Cli({"upload", TumDir(), "--max-frames", "30", "--every", "2", "--depth-max", "3.5", "--json"});
  ASSERT_EQ(upload.code, 0) << Err();
  const nlohmann::json uploaded = nlohmann::json::parse(upload.out);
  const std::string job = uploaded.at("job");
  ASSERT_FALSE(job.empty());
  EXPECT_FALSE(uploaded.at("session").get<std::string>().empty());
  EXPECT_EQ(uploaded.at("frames_sent"), 30);
  EXPECT_NE(Err().find("30/30 frames"), std::string::npos) << "a plain progress line when not on a terminal: " << Err();

  // The same arguments again: the same job, nothing sent; text mode prints the job id.
  RunResult again = Cli({"upload", TumDir(), "--max-frames", "30", "--every", "2", "--depth-max", "3.5"});
  ASSERT_EQ(again.code, 0) << Err();
  EXPECT_EQ(Trim(again.out), job);

  RunResult status = Cli({"status", job, "--json"});
  ASSERT_EQ(status.code, 0) << Err();
  const nlohmann::json job_json = nlohmann::json::parse(status.out);
  for (const char* key : {"job", "state", "stage", "progress", "error"}) EXPECT_TRUE(job_json.contains(key)) << key;
  EXPECT_EQ(job_json.at("job"), job);
  EXPECT_EQ(job_json.at("state"), "queued");
  EXPECT_EQ(job_json.at("frames"), 30);

  RunResult list = Cli({"list", "--json"});
  ASSERT_EQ(list.code, 0) << Err();
  const nlohmann::json jobs = nlohmann::json::parse(list.out).at("jobs");
  ASSERT_EQ(jobs.size(), 1u);
  EXPECT_EQ(jobs[0].at("job"), job);

  RunResult cancel = Cli({"cancel", job, "--json"});
  ASSERT_EQ(cancel.code, 0) << Err();
  EXPECT_EQ(nlohmann::json::parse(cancel.out).at("state"), "canceled");

  // watch exits non-zero for a job that did not succeed, with the reason on stderr.
  RunResult watch = Cli({"watch", job, "--json"});
  EXPECT_EQ(watch.code, 1);
  EXPECT_EQ(nlohmann::json::parse(watch.out).at("state"), "canceled");
  EXPECT_NE(Err().find("rgbd watch: job " + job + " canceled"), std::string::npos) << Err();

  RunResult fetch = Cli({"fetch", job, "--out", (dir_ / "out").string(), "--json"});
  ASSERT_EQ(fetch.code, 0) << Err();
  EXPECT_TRUE(nlohmann::json::parse(fetch.out).at("artifacts").empty());
}

TEST_F(ClientCliTest, FailuresExitNonZeroWithOneLineOnStderr) {
  RunResult missing = Cli({"status", "no-such-job"});
  EXPECT_EQ(missing.code, 1);
  const std::string err = Err();
  EXPECT_EQ(err.rfind("rgbd status: ", 0), 0u) << err;
  EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;

  RunResult bad_token = RunProgram({Bin("rgbd"), "list", "--server", server_->grpc(), "--token", "wrong"},
                            (dir_ / "err.txt").string());
  EXPECT_EQ(bad_token.code, 1);
  EXPECT_NE(Err().find("UNAUTHENTICATED"), std::string::npos) << Err();

  RunResult no_dataset = Cli({"upload", (dir_ / "nowhere").string()});
  EXPECT_EQ(no_dataset.code, 1);
  EXPECT_NE(Err().find("rgbd upload: "), std::string::npos);

  RunResult no_server = RunProgram({Bin("rgbd"), "list"}, (dir_ / "err.txt").string());
  EXPECT_NE(no_server.code, 0);
  EXPECT_NE(Err().find("server"), std::string::npos) << Err();

  RunResult help = Cli({"upload", "--help"}, /*auth=*/false);
  EXPECT_EQ(help.code, 0);
  for (const char* flag : {"--format", "--every", "--max-frames", "--calibration", "--name", "--wait", "--live", "--rate",
                           "--depth-min", "--depth-max", "--no-rgb", "--server", "--token", "--json"}) {
    EXPECT_NE(help.out.find(flag), std::string::npos) << flag;
  }
}

TEST_F(ClientCliTest, ServerAndTokenFromTheEnvironment) {
  ::setenv("RGBD_SERVER", server_->grpc().c_str(), 1);
  ::setenv("RGBD_TOKEN", token_.c_str(), 1);
  RunResult list = Cli({"list", "--json"}, /*auth=*/false);
  ::unsetenv("RGBD_SERVER");
  ::unsetenv("RGBD_TOKEN");
  ASSERT_EQ(list.code, 0) << Err();
  EXPECT_TRUE(nlohmann::json::parse(list.out).at("jobs").empty());
}

}  // namespace
}  // namespace rgbd::e2e
