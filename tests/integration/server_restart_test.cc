// Durability across a crash: the rgbd-server binary is kill -9'd in the middle of an upload and
// restarted on the same data directory; every acknowledged frame is still there, the upload
// resumes with only the missing frames, and the stored sequence is complete and identical.
// Also: `token create` prints a usable token, SIGTERM drains and exits 0, SQLite stays intact.
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <memory>
#include <set>

#include "tests/integration/server_test_util.h"
#include "tests/integration/subprocess.h"

namespace rgbd::server::testing {
namespace {

std::string ServerBinary() { return BinaryDir() + "/bin/rgbd-server"; }

// The rgbd-server binary as a child (fork-safe start, see subprocess.h) and the port it
// printed.
struct ServerProcess {
  std::unique_ptr<subprocess::Process> process;
  int grpc_port = 0;
};

ServerProcess Spawn(const std::string& data_dir) {
  ServerProcess p;
  p.process = std::make_unique<subprocess::Process>();
  EXPECT_TRUE(p.process->Start(
      {ServerBinary(), "--data", data_dir, "--listen", "127.0.0.1:0", "--http", "127.0.0.1:0", "--workers", "0"}));
  std::string line;
  // Bounded: a start that hangs fails here, not at ctest's timeout.
  if (p.process->ReadLine(&line, std::chrono::seconds(60))) {
    std::sscanf(line.c_str(), "listening grpc=127.0.0.1:%d", &p.grpc_port);
  }
  EXPECT_GT(p.grpc_port, 0) << "no listening line: " << line;
  return p;
}

std::set<int> StoredIndices(v1::Capture::Stub& capture, const std::string& token, const std::string& session) {
  v1::GetSessionRequest get;
  get.set_session_id(session);
  v1::SessionStatus status;
  EXPECT_TRUE(capture.GetSession(Ctx(token).get(), get, &status).ok());
  std::set<int> out;
  for (const auto& r : status.stored()) {
    for (int i = r.begin(); i < r.end(); ++i) out.insert(i);
  }
  return out;
}

TEST(ServerRestartTest, KillNineMidUploadKeepsAcknowledgedFramesAndResumes) {
  ASSERT_EQ(::access(ServerBinary().c_str(), X_OK), 0) << ServerBinary();
  constexpr int kFrames = 200;
  const auto& tum = TumFrames(kFrames);
  auto dir = FreshDir("restart");
  std::string client =
      RunCapture(ServerBinary() + " token create --data " + dir.string() + " --name phone --role client");
  std::string worker = RunCapture(ServerBinary() + " token create --data " + dir.string() + " --name w --role worker");
  ASSERT_EQ(client.rfind("rgbd_", 0), 0u) << client;

  ServerProcess server = Spawn(dir.string());
  auto channel =
      grpc::CreateChannel("127.0.0.1:" + std::to_string(server.grpc_port), grpc::InsecureChannelCredentials());
  auto capture = v1::Capture::NewStub(channel);
  v1::Session session;
  ASSERT_TRUE(capture->CreateSession(Ctx(client).get(), TumSessionRequest(kFrames, "scan-1"), &session).ok());

  // Upload and kill -9 the server after 60 acknowledgements, while frames are in flight.
  std::set<int> acked;
  {
    auto ctx = Ctx(client, 60);
    auto stream = capture->StreamFrames(ctx.get());
    std::thread writer([&] {
      for (int i = 0; i < kFrames; ++i) {
        if (!stream->Write(ToFrame(session.session_id(), i, tum[i]))) break;
      }
      stream->WritesDone();
    });
    v1::FrameAck ack;
    while (stream->Read(&ack)) {
      EXPECT_EQ(ack.result(), v1::FrameAck::RESULT_STORED);
      acked.insert(ack.index());
      if (acked.size() == 60) ::kill(server.process->pid(), SIGKILL);
    }
    writer.join();
    EXPECT_FALSE(stream->Finish().ok());
  }
  ASSERT_EQ(server.process->Wait(), 128 + SIGKILL);
  ASSERT_GE(acked.size(), 60u);
  ASSERT_LT(acked.size(), static_cast<size_t>(kFrames));

  // Restart on the same directory: every acknowledged frame is there.
  server = Spawn(dir.string());
  channel = grpc::CreateChannel("127.0.0.1:" + std::to_string(server.grpc_port), grpc::InsecureChannelCredentials());
  capture = v1::Capture::NewStub(channel);
  v1::Session resumed;
  ASSERT_TRUE(capture->CreateSession(Ctx(client).get(), TumSessionRequest(kFrames, "scan-1"), &resumed).ok());
  ASSERT_EQ(resumed.session_id(), session.session_id());
  std::set<int> stored = StoredIndices(*capture, client, session.session_id());
  for (int i : acked) EXPECT_TRUE(stored.count(i)) << "acknowledged frame " << i << " lost";

  // Resume: send only the missing frames.
  std::vector<v1::Frame> missing;
  for (int i = 0; i < kFrames; ++i) {
    if (!stored.count(i)) missing.push_back(ToFrame(session.session_id(), i, tum[i]));
  }
  auto result = Stream(*capture, client, missing);
  ASSERT_TRUE(result.status.ok()) << result.status.error_message();
  for (const auto& ack : result.acks) EXPECT_EQ(ack.result(), v1::FrameAck::RESULT_STORED);
  EXPECT_EQ(StoredIndices(*capture, client, session.session_id()).size(), static_cast<size_t>(kFrames));

  v1::CommitSessionRequest commit;
  commit.set_session_id(session.session_id());
  v1::CommitSessionResponse committed;
  ASSERT_TRUE(capture->CommitSession(Ctx(client).get(), commit, &committed).ok());
  auto worker_stub = v1::Worker::NewStub(channel);
  v1::LeaseJobResponse lease;
  ASSERT_TRUE(worker_stub->LeaseJob(Ctx(worker).get(), {}, &lease).ok());
  ASSERT_TRUE(lease.leased());
  v1::FetchFramesRequest fetch;
  fetch.set_job_id(lease.job().job_id());
  fetch.set_lease_id(lease.lease_id());
  auto ctx = Ctx(worker, 60);
  auto reader = worker_stub->FetchFrames(ctx.get(), fetch);
  v1::Frame f;
  int n = 0;
  while (reader->Read(&f)) {
    ASSERT_EQ(f.index(), n);
    EXPECT_EQ(f.color(), tum[n].color);
    EXPECT_EQ(f.depth(), tum[n].depth);
    ++n;
  }
  EXPECT_TRUE(reader->Finish().ok());
  EXPECT_EQ(n, kFrames);

  // SIGTERM drains and exits 0; the database is intact and no temporary file is left.
  server.process->Kill(SIGTERM);
  EXPECT_EQ(server.process->Wait(), 0);
  auto db = SqliteDb::Open((dir / "rgbd.db").string());
  ASSERT_TRUE(db.ok());
  {
    std::lock_guard lock((*db)->mutex());
    Statement check(**db, "PRAGMA integrity_check");
    ASSERT_TRUE(*check.Step());
    EXPECT_EQ(check.Text(0), "ok");
  }
  int temps = 0, blobs = 0;
  for (auto& e : std::filesystem::recursive_directory_iterator(dir / "blobs")) {
    if (!e.is_regular_file()) continue;
    ++blobs;
    if (e.path().extension() == ".tmp") ++temps;
  }
  EXPECT_EQ(temps, 0);
  EXPECT_EQ(blobs, kFrames);  // one blob per stored frame, no orphans
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace rgbd::server::testing
