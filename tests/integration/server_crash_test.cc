// Issue 11's crash test: 8 concurrent uploads of real TUM frames to the
// rgbd-server binary, the server kill -9'd at random points several times and
// restarted on the same port and data directory, the uploads resuming from the
// server's acknowledgements each time. Afterwards: every frame acknowledged
// before a kill is stored after the restart, every upload completes (committed,
// all frames present), every stored frame is byte-identical to what was sent
// (read back through a worker lease), no temporary or unreferenced blob is
// left, and SQLite's `PRAGMA integrity_check` is `ok`. Bounded: 8 x 40 frames,
// 4 kills, a 100 s deadline.
#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <cstdio>
#include <mutex>
#include <random>
#include <set>

#include "tests/integration/server_test_util.h"
#include "tests/integration/subprocess.h"

namespace rgbd::server::testing {
namespace {

constexpr int kUploads = 8;
constexpr int kFrames = 40;
constexpr int kKills = 4;

std::string ServerBinary() { return BinaryDir() + "/bin/rgbd-server"; }

// The rgbd-server binary as a child; killed (SIGKILL) and reaped by the
// destructor.
class ServerChild {
 public:
  // Starts on `port` (0: a free one); returns the port it listens on, 0 on
  // failure (including no `listening` line within 60 s: a start that hangs
  // fails the test instead of running into ctest's timeout).
  int Start(const std::string& data_dir, int port) {
    process_ = std::make_unique<subprocess::Process>();
    const std::vector<std::string> argv = {
        ServerBinary(), "--data", data_dir,    "--listen", "127.0.0.1:" + std::to_string(port),
        "--http",       "",       "--workers", "0"};
    if (!process_->Start(argv, data_dir + "/../server.log")) return 0;
    std::string line;
    int bound = 0;
    if (process_->ReadLine(&line, std::chrono::seconds(60))) {
      std::sscanf(line.c_str(), "listening grpc=127.0.0.1:%d", &bound);
    }
    if (bound == 0) Kill();
    return bound;
  }
  void Kill() {
    if (process_) process_->Kill(SIGKILL);
    process_.reset();
  }
  // SIGTERM (drain) and the exit code.
  int Stop() {
    if (!process_) return -1;
    process_->Kill(SIGTERM);
    const int code = process_->Wait();
    process_.reset();
    return code;
  }

 private:
  std::unique_ptr<subprocess::Process> process_;
};

std::set<int> StoredIndices(v1::Capture::Stub& capture, const std::string& token, const std::string& session,
                            grpc::Status* status) {
  v1::GetSessionRequest get;
  get.set_session_id(session);
  v1::SessionStatus response;
  *status = capture.GetSession(Ctx(token, 10).get(), get, &response);
  std::set<int> out;
  for (const auto& r : response.stored()) {
    for (int i = r.begin(); i < r.end(); ++i) out.insert(i);
  }
  return out;
}

// One upload: resumes until every frame is acknowledged and the session is
// committed.
struct Upload {
  std::mutex mutex;
  std::string session;
  std::set<int> acked;  // STORED or DUPLICATE acknowledgements received
  bool committed = false;
  int attempts = 0;
};

void RunUpload(int which, const std::string& token, const std::atomic<int>& port, const std::atomic<bool>& give_up,
               Upload* upload) {
  const auto& tum = TumFrames(kFrames);
  while (!give_up) {
    ++upload->attempts;
    auto channel = grpc::CreateChannel("127.0.0.1:" + std::to_string(port.load()), grpc::InsecureChannelCredentials());
    auto capture = v1::Capture::NewStub(channel);
    v1::Session session;
    if (!capture
             ->CreateSession(Ctx(token, 5).get(), TumSessionRequest(kFrames, "crash-" + std::to_string(which)),
                             &session)
             .ok()) {
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
      continue;
    }
    {
      std::lock_guard lock(upload->mutex);
      upload->session = session.session_id();
    }
    grpc::Status got;
    std::set<int> stored = StoredIndices(*capture, token, session.session_id(), &got);
    if (!got.ok()) continue;
    std::vector<v1::Frame> missing;
    for (int i = 0; i < kFrames; ++i) {
      if (!stored.count(i)) missing.push_back(ToFrame(session.session_id(), i, tum[i]));
    }
    if (!missing.empty()) {
      auto ctx = Ctx(token, 30);
      auto stream = capture->StreamFrames(ctx.get());
      std::thread writer([&] {
        for (const auto& f : missing) {
          if (!stream->Write(f)) break;
        }
        stream->WritesDone();
      });
      v1::FrameAck ack;
      while (stream->Read(&ack)) {
        if (ack.result() == v1::FrameAck::RESULT_STORED || ack.result() == v1::FrameAck::RESULT_DUPLICATE) {
          std::lock_guard lock(upload->mutex);
          upload->acked.insert(ack.index());
        }
      }
      writer.join();
      if (!stream->Finish().ok()) continue;  // the server went away: resume
      continue;                              // check what is stored, then commit
    }
    v1::CommitSessionRequest commit;
    commit.set_session_id(session.session_id());
    v1::CommitSessionResponse committed;
    if (capture->CommitSession(Ctx(token, 5).get(), commit, &committed).ok()) {
      std::lock_guard lock(upload->mutex);
      upload->committed = true;
      return;
    }
  }
}

TEST(ServerCrashTest, EightUploadsSurviveRepeatedKillNine) {
  ASSERT_EQ(::access(ServerBinary().c_str(), X_OK), 0) << ServerBinary();
  const auto& tum = TumFrames(kFrames);
  ASSERT_EQ(static_cast<int>(tum.size()), kFrames);
  const auto root = FreshDir("crash");
  const std::string data = (root / "data").string();
  std::filesystem::create_directories(data);
  const std::string client =
      RunCapture(ServerBinary() + " token create --data " + data + " --name phone --role client");
  const std::string worker = RunCapture(ServerBinary() + " token create --data " + data + " --name w --role worker");
  ASSERT_EQ(client.rfind("rgbd_", 0), 0u) << client;

  ServerChild server;
  std::atomic<int> port{server.Start(data, 0)};
  ASSERT_GT(port.load(), 0);
  std::atomic<bool> give_up{false};
  std::vector<Upload> uploads(kUploads);
  std::vector<std::thread> threads;
  for (int i = 0; i < kUploads; ++i) {
    threads.emplace_back([&, i] { RunUpload(i, client, port, give_up, &uploads[i]); });
  }
  // Join the threads whatever happens below.
  struct Joiner {
    std::vector<std::thread>& threads;
    std::atomic<bool>& give_up;
    ~Joiner() {
      give_up = true;
      for (auto& t : threads) {
        if (t.joinable()) t.join();
      }
    }
  } joiner{threads, give_up};

  std::mt19937 rng(std::random_device{}());
  int kills = 0;
  int total_acked_at_kills = 0;
  for (int k = 0; k < kKills; ++k) {
    // A random point of the upload: 100 ms to 1.2 s after the (re)start.
    std::this_thread::sleep_for(std::chrono::milliseconds(100 + rng() % 1100));
    server.Kill();
    ++kills;
    // What was acknowledged before the kill: the server is dead, nothing more
    // can arrive.
    std::vector<std::set<int>> acked(kUploads);
    std::vector<std::string> sessions(kUploads);
    for (int i = 0; i < kUploads; ++i) {
      std::lock_guard lock(uploads[i].mutex);
      acked[i] = uploads[i].acked;
      sessions[i] = uploads[i].session;
      total_acked_at_kills += static_cast<int>(acked[i].size());
    }
    const int restarted = server.Start(data, port.load());
    ASSERT_EQ(restarted, port.load()) << "restart " << k << " could not listen on the same port";
    // Every acknowledged frame survived the kill.
    auto capture = v1::Capture::NewStub(
        grpc::CreateChannel("127.0.0.1:" + std::to_string(port.load()), grpc::InsecureChannelCredentials()));
    for (int i = 0; i < kUploads; ++i) {
      if (sessions[i].empty()) continue;
      grpc::Status status;
      const std::set<int> stored = StoredIndices(*capture, client, sessions[i], &status);
      ASSERT_TRUE(status.ok()) << status.error_message();
      for (int index : acked[i]) {
        EXPECT_TRUE(stored.count(index)) << "upload " << i << ": acknowledged frame " << index << " lost by kill " << k;
      }
    }
  }

  // Every upload completes on resume.
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(100);
  for (;;) {
    int done = 0;
    for (auto& u : uploads) {
      std::lock_guard lock(u.mutex);
      done += u.committed ? 1 : 0;
    }
    if (done == kUploads || std::chrono::steady_clock::now() > deadline) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  give_up = true;
  for (auto& t : threads) t.join();
  int attempts = 0;
  for (int i = 0; i < kUploads; ++i) {
    EXPECT_TRUE(uploads[i].committed) << "upload " << i << " did not complete";
    attempts += uploads[i].attempts;
  }
  EXPECT_EQ(kills, kKills);
  // The kills hit the uploads while frames were in flight (some acknowledged,
  // not all).
  EXPECT_GT(attempts, kUploads) << "no upload was interrupted";
  std::printf(
      "crash test: %d kills, %d acknowledged frames checked after "
      "kills, %d upload attempts\n",
      kills, total_acked_at_kills, attempts);

  // Byte-identical: lease each job and read its frames back as a worker does.
  auto channel = grpc::CreateChannel("127.0.0.1:" + std::to_string(port.load()), grpc::InsecureChannelCredentials());
  auto worker_stub = v1::Worker::NewStub(channel);
  std::set<std::string> sessions_read;
  for (int j = 0; j < kUploads; ++j) {
    v1::LeaseJobRequest request;
    request.set_wait_ms(2000);
    v1::LeaseJobResponse lease;
    ASSERT_TRUE(worker_stub->LeaseJob(Ctx(worker).get(), request, &lease).ok());
    ASSERT_TRUE(lease.leased()) << "job " << j << " of " << kUploads << " is missing";
    EXPECT_EQ(lease.job().frames(), kFrames);
    sessions_read.insert(lease.session().session_id());
    v1::FetchFramesRequest fetch;
    fetch.set_job_id(lease.job().job_id());
    fetch.set_lease_id(lease.lease_id());
    auto ctx = Ctx(worker, 60);
    auto reader = worker_stub->FetchFrames(ctx.get(), fetch);
    v1::Frame f;
    int n = 0;
    while (reader->Read(&f)) {
      ASSERT_EQ(f.index(), n);
      EXPECT_EQ(f.color(), tum[n].color) << "frame " << n;
      EXPECT_EQ(f.depth(), tum[n].depth) << "frame " << n;
      ++n;
    }
    EXPECT_TRUE(reader->Finish().ok());
    EXPECT_EQ(n, kFrames);
  }
  EXPECT_EQ(sessions_read.size(), static_cast<size_t>(kUploads));
  EXPECT_EQ(server.Stop(), 0);

  // SQLite intact; one blob per stored frame, no temporaries, no orphans.
  auto db = SqliteDb::Open(data + "/rgbd.db");
  ASSERT_TRUE(db.ok());
  {
    std::lock_guard lock((*db)->mutex());
    Statement check(**db, "PRAGMA integrity_check");
    ASSERT_TRUE(*check.Step());
    EXPECT_EQ(check.Text(0), "ok");
  }
  int temps = 0, blobs = 0;
  for (auto& e : std::filesystem::recursive_directory_iterator(std::filesystem::path(data) / "blobs")) {
    if (!e.is_regular_file()) continue;
    ++blobs;
    if (e.path().extension() == ".tmp") ++temps;
  }
  EXPECT_EQ(temps, 0);
  EXPECT_EQ(blobs, kUploads * kFrames);
  std::filesystem::remove_all(root);
}

}  // namespace
}  // namespace rgbd::server::testing
