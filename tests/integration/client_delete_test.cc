// `rgbd delete JOB|SESSION` (docs/CONTRACT.md) against the real rgbd-server on loopback, no
// worker: --json shape, the frames and the job gone, the blobs gone from the data folder, a
// second delete failing with a one-line NOT_FOUND on stderr, and a session deleted by its id.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <algorithm>

#include "tests/integration/client_e2e_util.h"

namespace rgbd::e2e {
namespace {

std::string ReadFile(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

int CountFiles(const std::filesystem::path& root) {
  int n = 0;
  std::error_code ec;
  if (!std::filesystem::exists(root)) return 0;
  for (auto& e : std::filesystem::recursive_directory_iterator(root, ec)) n += e.is_regular_file() ? 1 : 0;
  return n;
}

TEST(ClientDeleteTest, DeletesAJobOrASessionWithItsFrames) {
  const auto dir = FreshDir("client_delete");
  ServerProcess server(dir / "data");
  std::filesystem::create_directories(dir / "data");
  const std::string token = server.Token("client", "client");
  ASSERT_TRUE(server.Start({"--workers", "0"})) << server.Log();
  const std::string err = (dir / "err.txt").string();
  auto cli = [&](std::vector<std::string> args) {
    std::vector<std::string> argv = {Bin("rgbd")};
    argv.insert(argv.end(), args.begin(), args.end());
    argv.insert(argv.end(), {"--server", server.grpc(), "--token", token});
    std::filesystem::remove(err);
    return RunProgram(argv, err);
  };

  RunResult upload = cli({"upload", TumDir(), "--max-frames", "4", "--quiet", "--json"});
  ASSERT_EQ(upload.code, 0) << ReadFile(err);
  const nlohmann::json uploaded = nlohmann::json::parse(upload.out);
  const std::string job = uploaded.at("job");
  const std::string session = uploaded.at("session");
  EXPECT_EQ(CountFiles(dir / "data/blobs/frames"), 4);

  RunResult deleted = cli({"delete", job, "--json"});
  ASSERT_EQ(deleted.code, 0) << ReadFile(err);
  const nlohmann::json out = nlohmann::json::parse(deleted.out);
  EXPECT_EQ(out.at("job"), job);
  EXPECT_EQ(out.at("session"), session);
  EXPECT_EQ(out.at("frames"), 4);
  EXPECT_GT(out.at("bytes").get<int64_t>(), 0);
  EXPECT_EQ(out.at("canceled"), true);  // no worker: the job was still queued
  EXPECT_EQ(CountFiles(dir / "data/blobs/frames"), 0);
  EXPECT_NE(cli({"status", job}).code, 0);

  // Again: non-zero, one line naming the reason.
  RunResult again = cli({"delete", job});
  EXPECT_NE(again.code, 0);
  const std::string reason = ReadFile(err);
  EXPECT_NE(reason.find("NOT_FOUND"), std::string::npos) << reason;
  EXPECT_EQ(std::count(reason.begin(), reason.end(), '\n'), 1) << reason;

  // By the session's id, in text mode.
  upload = cli({"upload", TumDir(), "--max-frames", "2", "--quiet", "--json", "--name", "second"});
  ASSERT_EQ(upload.code, 0) << ReadFile(err);
  const std::string second = nlohmann::json::parse(upload.out).at("session");
  deleted = cli({"delete", second});
  ASSERT_EQ(deleted.code, 0) << ReadFile(err);
  EXPECT_NE(deleted.out.find("deleted session " + second), std::string::npos) << deleted.out;
  EXPECT_EQ(CountFiles(dir / "data/blobs/frames"), 0);
  server.Kill(SIGTERM);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace rgbd::e2e
