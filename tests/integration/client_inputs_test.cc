// The `rgbd` CLI against bad or hostile input, with the real rgbd-server on loopback (no worker):
// an upload with a window of one finishes (each frame acknowledged once durable), a PNG whose
// header claims 100000x100000 pixels fails the upload with one line on stderr and no session
// (it aborted with SIGABRT before), and names and errors from the server are printed with their
// control characters escaped, while --json stays valid JSON.
#include <gtest/gtest.h>

#include <chrono>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "client/sdk/channel.h"
#include "rgbd/v1/rgbd.grpc.pb.h"
#include "tests/integration/client_e2e_util.h"

namespace rgbd::e2e {
namespace {

std::string ReadFile(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

void PutBigEndian32(std::string* out, uint32_t v) {
  for (int shift = 24; shift >= 0; shift -= 8) out->push_back(static_cast<char>((v >> shift) & 0xFF));
}

uint32_t Crc32(const std::string& bytes) {
  uint32_t crc = 0xFFFFFFFFu;
  for (unsigned char b : bytes) {
    crc ^= b;
    for (int k = 0; k < 8; ++k) crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
  }
  return crc ^ 0xFFFFFFFFu;
}

// A PNG with a valid header (CRC included) claiming width x height RGB pixels and a few bytes of data.
std::string PngClaiming(uint32_t width, uint32_t height) {
  std::string png("\x89PNG\r\n\x1a\n", 8);
  auto chunk = [&](const std::string& type, const std::string& body) {
    PutBigEndian32(&png, static_cast<uint32_t>(body.size()));
    png += type + body;
    PutBigEndian32(&png, Crc32(type + body));
  };
  std::string header;
  PutBigEndian32(&header, width);
  PutBigEndian32(&header, height);
  header += std::string("\x08\x02\x00\x00\x00", 5);
  chunk("IHDR", header);
  chunk("IDAT", std::string("\x78\x9c\x63\x00\x00\x00\x01\x00\x01", 9));
  chunk("IEND", "");
  return png;
}

// A small TUM-layout dataset of `frames` 640x480 frames (the default calibration's size).
void WriteTumDataset(const std::filesystem::path& dir, int frames) {
  std::filesystem::create_directories(dir / "rgb");
  std::filesystem::create_directories(dir / "depth");
  std::ofstream rgb(dir / "rgb.txt"), depth(dir / "depth.txt");
  for (int i = 0; i < frames; ++i) {
    const std::string stamp = std::to_string(1.0 + i / 30.0);
    rgb << stamp << " rgb/" << i << ".png\n";
    depth << stamp << " depth/" << i << ".png\n";
    cv::imwrite((dir / "rgb" / (std::to_string(i) + ".png")).string(),
                cv::Mat(480, 640, CV_8UC3, cv::Scalar(20 * i, 40, 60)));
    cv::imwrite((dir / "depth" / (std::to_string(i) + ".png")).string(),
                cv::Mat(480, 640, CV_16UC1, cv::Scalar(5000 + 100 * i)));
  }
}

class ClientInputsTest : public ::testing::Test {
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
  RunResult Cli(std::vector<std::string> args) {
    std::vector<std::string> argv = {Bin("rgbd")};
    argv.insert(argv.end(), args.begin(), args.end());
    argv.insert(argv.end(), {"--server", server_->grpc(), "--token", token_});
    std::filesystem::remove(dir_ / "err.txt");
    return RunProgram(argv, (dir_ / "err.txt").string());
  }
  std::string Err() { return ReadFile(dir_ / "err.txt"); }
  int Sessions() {
    client::ChannelOptions options;
    options.server = server_->grpc();
    options.token = token_;
    auto connection = client::Connection::Open(options);
    EXPECT_TRUE(connection.ok()) << connection.status();
    auto stub = v1::Capture::NewStub(connection->channel());
    v1::ListSessionsResponse list;
    auto context = connection->NewContext(std::chrono::seconds(10));
    EXPECT_TRUE(stub->ListSessions(context.get(), {}, &list).ok());
    return list.sessions_size();
  }

  std::filesystem::path dir_;
  std::unique_ptr<ServerProcess> server_;
  std::string token_;
};

TEST_F(ClientInputsTest, UploadWithAWindowOfOneFinishes) {
  WriteTumDataset(dir_ / "scan", 4);
  const auto start = std::chrono::steady_clock::now();
  // --retries 0: before, each ack waited for the next frame, the full window stalled for the 30 s
  // ack timeout and the upload gave up.
  RunResult upload = Cli({"upload", (dir_ / "scan").string(), "--window", "1", "--retries", "0", "--json"});
  ASSERT_EQ(upload.code, 0) << Err();
  EXPECT_LT(std::chrono::steady_clock::now() - start, std::chrono::seconds(20));
  const nlohmann::json out = nlohmann::json::parse(upload.out);
  EXPECT_EQ(out.at("frames_sent"), 4);
  EXPECT_EQ(out.at("retries"), 0);
  EXPECT_FALSE(out.at("job").get<std::string>().empty());
}

TEST_F(ClientInputsTest, AHugePngHeaderFailsTheUploadWithOneLineAndNoSession) {
  const auto scan = dir_ / "scan";
  WriteTumDataset(scan, 3);
  std::ofstream(scan / "rgb" / "1.png", std::ios::binary) << PngClaiming(100000, 100000);
  RunResult upload = Cli({"upload", scan.string()});
  EXPECT_EQ(upload.code, 1) << "134 = SIGABRT; stderr: " << Err();
  const std::string err = Err();
  EXPECT_EQ(err.rfind("rgbd upload: ", 0), 0u) << err;
  EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;
  EXPECT_NE(err.find("100000x100000"), std::string::npos) << err;
  EXPECT_NE(err.find("rgb/1.png"), std::string::npos) << err;
  EXPECT_EQ(Sessions(), 0) << "the images are checked before the session is created";
}

TEST_F(ClientInputsTest, NamesAndErrorsFromTheServerArePrintedEscaped) {
  WriteTumDataset(dir_ / "scan", 2);
  const std::string evil = "evil\x1b[2J\x1b]0;owned\x07\u009b31m";
  RunResult upload = Cli({"upload", (dir_ / "scan").string(), "--name", evil, "--json"});
  ASSERT_EQ(upload.code, 0) << Err();

  RunResult list = Cli({"list"});
  ASSERT_EQ(list.code, 0) << Err();
  EXPECT_EQ(list.out.find('\x1b'), std::string::npos) << list.out;
  EXPECT_EQ(list.out.find('\x07'), std::string::npos) << list.out;
  EXPECT_EQ(list.out.find("\xc2\x9b"), std::string::npos) << list.out;
  EXPECT_NE(list.out.find("evil\\x1b[2J\\x1b]0;owned\\x07\\u009b31m"), std::string::npos) << list.out;

  // --json: valid JSON with the name exactly as given, and still no raw control character.
  RunResult json = Cli({"list", "--json"});
  ASSERT_EQ(json.code, 0) << Err();
  for (char c : json.out) {
    const auto byte = static_cast<unsigned char>(c);
    EXPECT_TRUE((byte >= 0x20 && byte != 0x7f) || byte == '\n') << "raw byte " << int(byte);
  }
  EXPECT_EQ(json.out.find("\xc2\x9b"), std::string::npos) << json.out;
  const nlohmann::json jobs = nlohmann::json::parse(json.out).at("jobs");
  ASSERT_EQ(jobs.size(), 1u);
  EXPECT_EQ(jobs[0].at("name"), evil);

  // An error message quoting what the client sent comes back escaped too, on one line.
  RunResult missing = Cli({"status", "job\x1b[2J\nnext"});
  EXPECT_EQ(missing.code, 1);
  const std::string err = Err();
  EXPECT_EQ(err.find('\x1b'), std::string::npos) << err;
  EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;
  EXPECT_NE(err.find("\\x1b[2J"), std::string::npos) << err;
}

}  // namespace
}  // namespace rgbd::e2e
