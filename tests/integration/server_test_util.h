// Helpers for the server's integration tests: an in-process server on loopback (port 0) with
// tokens, gRPC stubs with a Bearer token, and the real TUM frames encoded with rgbd::codec.
#pragma once

#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "common/codec/frame_codec.h"
#include "common/codec/frame_codec_cv.h"
#include "common/dataset/dataset.h"
#include "proto/rgbd/v1/rgbd.grpc.pb.h"
#include "server/api/server_app.h"
#include "server/auth/auth.h"
#include "server/store/schema.h"

namespace rgbd::server::testing {

inline std::string SourceDir() {
  const char* env = std::getenv("RGBD_SOURCE_DIR");
  return env ? env : std::filesystem::current_path().string();
}
inline std::string TumDir() { return SourceDir() + "/../shared/data/tum/rgbd_dataset_freiburg1_rpy"; }
inline std::string BinaryDir() {
  const char* env = std::getenv("RGBD_BINARY_DIR");
  return env ? env : (std::filesystem::current_path() / "build").string();
}

// Runs a shell command and returns its standard output without the trailing newline (tokens
// printed by `rgbd-server token create`).
inline std::string RunCapture(const std::string& command) {
  std::string out;
  FILE* pipe = ::popen(command.c_str(), "r");
  if (!pipe) return out;
  char buffer[256];
  while (std::fgets(buffer, sizeof(buffer), pipe)) out += buffer;
  ::pclose(pipe);
  while (!out.empty() && (out.back() == '\n' || out.back() == '\r')) out.pop_back();
  return out;
}

inline std::filesystem::path FreshDir(const std::string& name) {
  auto dir = std::filesystem::temp_directory_path() / ("rgbd_it_" + name + "_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

// Creates a token in the database of `data_dir` (the server may be running).
inline std::string MakeToken(const std::string& data_dir, const std::string& name, Role role) {
  std::filesystem::create_directories(data_dir);
  auto db = SqliteDb::Open(data_dir + "/rgbd.db");
  EXPECT_TRUE(db.ok()) << db.status();
  EXPECT_TRUE((*db)->Migrate(ServerMigrations()).ok());
  SystemClock clock;
  auto store = NewSqliteMetadataStore(db->get(), &clock);
  Authenticator auth(store.get());
  auto token = auth.CreateToken(name, role);
  EXPECT_TRUE(token.ok()) << token.status();
  return *token;
}

// Adds `authorization: Bearer <token>` to a context.
inline std::unique_ptr<grpc::ClientContext> Ctx(const std::string& token, int timeout_s = 30) {
  auto ctx = std::make_unique<grpc::ClientContext>();
  if (!token.empty()) ctx->AddMetadata("authorization", "Bearer " + token);
  ctx->set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(timeout_s));
  return ctx;
}

struct EncodedFrame {
  double color_timestamp = 0.0;
  double depth_timestamp = 0.0;
  std::string color;
  std::string depth;
  cv::Mat depth_image;  // the dataset's depth, to compare after decoding
};

// The first `count` TUM frames, colour as JPEG (quality 90) and depth as RVL. Cached per process.
inline const std::vector<EncodedFrame>& TumFrames(int count) {
  static std::vector<EncodedFrame> frames;
  if (static_cast<int>(frames.size()) >= count) return frames;
  auto dataset = Dataset::Open(TumDir());
  EXPECT_TRUE(dataset.ok()) << dataset.status();
  frames.clear();
  for (int i = 0; i < count && i < static_cast<int>(dataset->size()); ++i) {
    auto frame = dataset->LoadFrame(i);
    EXPECT_TRUE(frame.ok()) << frame.status();
    EncodedFrame e;
    e.color_timestamp = frame->color_timestamp;
    e.depth_timestamp = frame->depth_timestamp;
    e.color = *codec::EncodeColor(codec::ColorCodec::kJpeg, frame->color, 90);
    e.depth = *codec::EncodeDepthImage(codec::DepthCodec::kRvl, frame->depth);
    e.depth_image = frame->depth.clone();
    frames.push_back(std::move(e));
  }
  return frames;
}

inline v1::CreateSessionRequest TumSessionRequest(int frames, const std::string& key = "") {
  v1::CreateSessionRequest r;
  r.set_name("fr1/rpy");
  r.set_device("kinect-v1");
  auto* color = r.mutable_calibration()->mutable_color();
  color->set_width(640);
  color->set_height(480);
  color->set_fx(517.3);
  color->set_fy(516.5);
  color->set_cx(318.6);
  color->set_cy(255.3);
  r.mutable_calibration()->set_depth_units_per_metre(5000);
  r.mutable_calibration()->set_depth_registered_to_color(true);
  r.set_expected_frames(frames);
  r.set_color_codec(v1::COLOR_CODEC_JPEG);
  r.set_depth_codec(v1::DEPTH_CODEC_RVL);
  r.set_client_key(key);
  return r;
}

inline v1::Frame ToFrame(const std::string& session, int index, const EncodedFrame& e) {
  v1::Frame f;
  f.set_session_id(session);
  f.set_index(index);
  f.set_color_timestamp(e.color_timestamp);
  f.set_depth_timestamp(e.depth_timestamp);
  f.set_color(e.color);
  f.set_depth(e.depth);
  f.set_color_xxh64(codec::Xxh64(e.color));
  f.set_depth_xxh64(codec::Xxh64(e.depth));
  return f;
}

// Streams `frames` in one StreamFrames call (writes from a thread while reading acks) and
// returns the acks in arrival order plus the final status.
struct StreamResult {
  std::vector<v1::FrameAck> acks;
  grpc::Status status;
};
inline StreamResult Stream(v1::Capture::Stub& stub, const std::string& token, const std::vector<v1::Frame>& frames) {
  auto ctx = Ctx(token, 120);
  auto stream = stub.StreamFrames(ctx.get());
  std::thread writer([&] {
    for (const auto& f : frames) {
      if (!stream->Write(f)) break;
    }
    stream->WritesDone();
  });
  StreamResult result;
  v1::FrameAck ack;
  while (stream->Read(&ack)) result.acks.push_back(ack);
  writer.join();
  result.status = stream->Finish();
  return result;
}

// An in-process server with a client, a second client, a worker and an admin token.
class ServerFixture : public ::testing::Test {
 protected:
  void StartServer(ServerOptions options = {}) {
    dir_ = FreshDir(::testing::UnitTest::GetInstance()->current_test_info()->name());
    client_token_ = MakeToken(dir_.string(), "client-a", Role::kClient);
    other_token_ = MakeToken(dir_.string(), "client-b", Role::kClient);
    worker_token_ = MakeToken(dir_.string(), "worker", Role::kWorker);
    admin_token_ = MakeToken(dir_.string(), "admin", Role::kAdmin);
    StartOnDataDir(std::move(options));
  }
  // Stops the server and starts a new one on the same data directory, with the same tokens (a
  // restart: recovery, freed space, new limits).
  void Restart(ServerOptions options) {
    capture_.reset();
    jobs_.reset();
    worker_.reset();
    app_.reset();
    StartOnDataDir(std::move(options));
  }
  void StartOnDataDir(ServerOptions options) {
    options.data_dir = dir_.string();
    options.listen = "127.0.0.1:0";
    options.http = "127.0.0.1:0";
    options.workers = 0;
    options.drain_seconds = 1;
    auto app = ServerApp::Start(options);
    ASSERT_TRUE(app.ok()) << app.status();
    app_ = std::move(*app);
    auto channel =
        grpc::CreateChannel("127.0.0.1:" + std::to_string(app_->grpc_port()), grpc::InsecureChannelCredentials());
    capture_ = v1::Capture::NewStub(channel);
    jobs_ = v1::Jobs::NewStub(channel);
    worker_ = v1::Worker::NewStub(channel);
  }
  void TearDown() override {
    capture_.reset();
    jobs_.reset();
    worker_.reset();
    app_.reset();
    std::filesystem::remove_all(dir_);
  }
  std::string CreateSession(int frames, const std::string& token, const std::string& key = "") {
    v1::Session session;
    auto status = capture_->CreateSession(Ctx(token).get(), TumSessionRequest(frames, key), &session);
    EXPECT_TRUE(status.ok()) << status.error_message();
    return session.session_id();
  }
  int CountFiles(const std::string& sub) {
    int n = 0;
    std::error_code ec;
    auto root = dir_ / "blobs" / sub;
    if (!std::filesystem::exists(root)) return 0;
    // The server's sweep may remove files and folders while this walks them (the lifecycle tests
    // poll it): advance with error codes, so a vanished entry is skipped instead of throwing.
    std::filesystem::recursive_directory_iterator it(root, ec), end;
    for (; !ec && it != end; it.increment(ec)) {
      std::error_code kind;
      if (it->is_regular_file(kind)) ++n;
    }
    return n;
  }

  std::filesystem::path dir_;
  std::string client_token_, other_token_, worker_token_, admin_token_;
  std::unique_ptr<ServerApp> app_;
  std::unique_ptr<v1::Capture::Stub> capture_;
  std::unique_ptr<v1::Jobs::Stub> jobs_;
  std::unique_ptr<v1::Worker::Stub> worker_;
};

}  // namespace rgbd::server::testing
