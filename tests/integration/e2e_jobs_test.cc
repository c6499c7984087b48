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

}  // namespace
}  // namespace rgbd::e2e
