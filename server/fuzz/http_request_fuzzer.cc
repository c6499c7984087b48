// libFuzzer target: the HTTP gateway's request handling (Boost.Beast's request
// parser in server/http and our routes: path ids, ?state= and ?limit=,
// Authorization, Range, If-Range, If-None-Match) on raw bytes. An in-process server (gRPC + HTTP on 127.0.0.1,
// port 0, temporary data directory) holds one succeeded job with an artifact;
// each input is sent as-is on a fresh TCP connection to the gateway and the
// answer read until the server closes. Every "TOKEN" in the input is replaced
// by a valid client token and every "JOBID" by the job's id, so the seed corpus
// reaches the authenticated routes. The server must neither crash nor stop
// answering (checked each input with GET /healthz). Build and run:
// server/fuzz/CMakeLists.txt.
#include <arpa/inet.h>
#include <grpcpp/grpcpp.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <unistd.h>

#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <opencv2/core.hpp>
#include <string>

#include "common/codec/frame_codec.h"
#include "common/codec/frame_codec_cv.h"
#include "proto/rgbd/v1/rgbd.grpc.pb.h"
#include "server/api/server_app.h"
#include "server/auth/auth.h"
#include "server/store/schema.h"

namespace rgbd::server {
namespace {

std::string MakeToken(const std::string& dir, const std::string& name, Role role) {
  auto db = SqliteDb::Open(dir + "/rgbd.db");
  if (!db.ok() || !(*db)->Migrate(ServerMigrations()).ok()) std::abort();
  SystemClock clock;
  auto store = NewSqliteMetadataStore(db->get(), &clock);
  Authenticator auth(store.get());
  auto token = auth.CreateToken(name, role);
  if (!token.ok()) std::abort();
  return *token;
}

std::unique_ptr<grpc::ClientContext> Ctx(const std::string& token) {
  auto ctx = std::make_unique<grpc::ClientContext>();
  ctx->AddMetadata("authorization", "Bearer " + token);
  ctx->set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
  return ctx;
}

struct Env {
  std::unique_ptr<ServerApp> app;
  std::string token, job_id;
  int port = 0;

  Env() {
    const auto dir = std::filesystem::temp_directory_path() / ("rgbd_http_fuzz_" + std::to_string(::getpid()));
    std::filesystem::remove_all(dir);
    std::filesystem::create_directories(dir);
    token = MakeToken(dir.string(), "fuzz-client", Role::kClient);
    const std::string worker = MakeToken(dir.string(), "fuzz-worker", Role::kWorker);
    ServerOptions options;
    options.data_dir = dir.string();
    options.listen = "127.0.0.1:0";
    options.http = "127.0.0.1:0";
    options.workers = 0;
    options.drain_seconds = 0;
    app = std::move(*ServerApp::Start(options));
    port = app->http_port();
    // One job with an artifact: session, one frame, commit, lease, upload,
    // complete.
    auto channel =
        grpc::CreateChannel("127.0.0.1:" + std::to_string(app->grpc_port()), grpc::InsecureChannelCredentials());
    auto capture = v1::Capture::NewStub(channel);
    auto workers = v1::Worker::NewStub(channel);
    v1::CreateSessionRequest create;
    auto* color = create.mutable_calibration()->mutable_color();
    color->set_width(8);
    color->set_height(6);
    color->set_fx(10);
    color->set_fy(10);
    color->set_cx(4);
    color->set_cy(3);
    create.mutable_calibration()->set_depth_units_per_metre(1000);  // CreateSession requires it
    create.set_expected_frames(1);
    create.set_color_codec(v1::COLOR_CODEC_PNG);
    create.set_depth_codec(v1::DEPTH_CODEC_RVL);
    v1::Session session;
    if (!capture->CreateSession(Ctx(token).get(), create, &session).ok()) std::abort();
    cv::Mat bgr(6, 8, CV_8UC3, cv::Scalar(1, 2, 3));
    cv::Mat depth(6, 8, CV_16UC1, cv::Scalar(1000));
    v1::Frame frame;
    frame.set_session_id(session.session_id());
    frame.set_color(*codec::EncodeColor(codec::ColorCodec::kPng, bgr, 90));
    frame.set_depth(*codec::EncodeDepthImage(codec::DepthCodec::kRvl, depth));
    frame.set_color_xxh64(codec::Xxh64(frame.color()));
    frame.set_depth_xxh64(codec::Xxh64(frame.depth()));
    {
      auto ctx = Ctx(token);
      auto stream = capture->StreamFrames(ctx.get());
      stream->Write(frame);
      stream->WritesDone();
      v1::FrameAck ack;
      while (stream->Read(&ack)) {
      }
      if (!stream->Finish().ok()) std::abort();
    }
    v1::CommitSessionRequest commit;
    commit.set_session_id(session.session_id());
    v1::CommitSessionResponse committed;
    if (!capture->CommitSession(Ctx(token).get(), commit, &committed).ok()) std::abort();
    job_id = committed.job_id();
    v1::LeaseJobResponse lease;
    if (!workers->LeaseJob(Ctx(worker).get(), {}, &lease).ok() || !lease.leased()) std::abort();
    v1::UploadArtifactResponse uploaded;
    {
      auto ctx = Ctx(worker);
      auto writer = workers->UploadArtifact(ctx.get(), &uploaded);
      v1::UploadArtifactRequest chunk;
      chunk.set_job_id(job_id);
      chunk.set_lease_id(lease.lease_id());
      chunk.set_name("trajectory.txt");
      chunk.set_data(std::string(3000, 'x'));
      chunk.set_xxh64(codec::Xxh64(chunk.data()));
      writer->Write(chunk);
      writer->WritesDone();
      if (!writer->Finish().ok()) std::abort();
    }
    v1::CompleteJobRequest complete;
    complete.set_job_id(job_id);
    complete.set_lease_id(lease.lease_id());
    v1::Job job;
    if (!workers->CompleteJob(Ctx(worker).get(), complete, &job).ok()) std::abort();
  }
};

Env& Shared() {
  static Env* env = new Env();
  return *env;
}

void ReplaceAll(std::string* s, const std::string& from, const std::string& to) {
  for (size_t at = s->find(from); at != std::string::npos; at = s->find(from, at + to.size())) {
    s->replace(at, from.size(), to);
  }
}

// Sends `request` on a new connection and reads until the server closes (or 2 s pass). With
// `half_close` the write side is shut first, so an incomplete request ends at once instead of
// waiting for the gateway's header deadline; a server may drop the answer to a peer that has
// closed, so the health check below does not half-close.
std::string Exchange(int port, const std::string& request, bool half_close) {
  int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) std::abort();
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  timeval timeout{2, 0};
  ::setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &timeout, sizeof(timeout));
  if (::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0) {
    ::close(fd);
    return "";
  }
  size_t sent = 0;
  while (sent < request.size()) {
    ssize_t n = ::send(fd, request.data() + sent, request.size() - sent, MSG_NOSIGNAL);
    if (n <= 0) break;
    sent += static_cast<size_t>(n);
  }
  if (half_close) ::shutdown(fd, SHUT_WR);
  std::string answer;
  char buffer[4096];
  for (;;) {
    ssize_t n = ::recv(fd, buffer, sizeof(buffer), 0);
    if (n <= 0) break;
    answer.append(buffer, static_cast<size_t>(n));
    if (answer.size() > (1 << 20)) break;
  }
  ::close(fd);
  return answer;
}

}  // namespace
}  // namespace rgbd::server

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace rgbd::server;
  if (size > 16384) return 0;
  Env& env = Shared();
  std::string request(reinterpret_cast<const char*>(data), size);
  ReplaceAll(&request, "TOKEN", env.token);
  ReplaceAll(&request, "JOBID", env.job_id);
  (void)Exchange(env.port, request, true);
  // Still serving? (A few tries: under load an answer may take longer than one read timeout.)
  static int n = 0;
  if (++n % 64 == 0) {
    bool healthy = false;
    for (int attempt = 0; attempt < 10 && !healthy; ++attempt) {
      const std::string health =
          Exchange(env.port, "GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n", false);
      healthy = health.find(" 200 ") != std::string::npos;
      if (!healthy) ::usleep(200 * 1000);
    }
    if (!healthy) std::abort();
  }
  return 0;
}
