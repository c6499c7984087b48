// Issue 11's load test (a benchmark, not a test; bounded in count and time,
// loopback only): 32 clients against the real rgbd-server binary (`--workers
// 0`, fresh data directory, port 0), each uploading and polling at once for 60
// s:
//   - an uploader thread: sessions of 10 real TUM fr1/rpy frames (JPEG + RVL,
//   ~110 KB each)
//     streamed and committed back to back; every 50th frame is sent with a
//     wrong checksum (the injected error, which must come back REJECTED /
//     DATA_LOSS and nothing else);
//   - a poller thread: Jobs.GetJob of the client's newest job every 100 ms (a
//   realistic
//     `rgbd watch`-like rate), timed.
// Reports stored frames/s and MB/s, sessions committed, status-call
// p50/p99/max, the server's peak RSS (VmHWM from /proc), and every error that
// was not injected (must be 0).
//   build/bench/load_benchmark                       # 60 s
//   RGBD_LOAD_SECONDS=10 build/bench/load_benchmark  # shorter, for a quick
//   look
#include <benchmark/benchmark.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <mutex>
#include <thread>

#include "tests/integration/server_test_util.h"
#include "tests/integration/subprocess.h"

namespace rgbd::server::testing {
namespace {

constexpr int kClients = 32;
constexpr int kFramesPerSession = 10;
constexpr int kInjectEvery = 50;

using Clock = std::chrono::steady_clock;

double Percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  size_t i = static_cast<size_t>(p * static_cast<double>(v.size() - 1) + 0.5);
  return v[std::min(i, v.size() - 1)];
}

// Peak resident set of a process, MiB (VmHWM).
double PeakRssMb(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  std::string key;
  while (in >> key) {
    if (key == "VmHWM:") {
      double kb = 0;
      in >> kb;
      return kb / 1024.0;
    }
    std::string rest;
    std::getline(in, rest);
  }
  return 0.0;
}

void BM_Load(benchmark::State& state) {
  const char* env = std::getenv("RGBD_LOAD_SECONDS");
  const double seconds = env ? std::atof(env) : 60.0;
  const auto& tum = TumFrames(kFramesPerSession);
  if (static_cast<int>(tum.size()) < kFramesPerSession) {
    state.SkipWithError("no TUM frames in ../shared/data");
    return;
  }
  const auto dir = FreshDir("load");
  const std::string bin = BinaryDir() + "/bin/rgbd-server";
  std::vector<std::string> tokens;
  for (int c = 0; c < kClients; ++c) {
    tokens.push_back(RunCapture(bin + " token create --data " + dir.string() + " --name load-" + std::to_string(c) +
                                " --role client"));
  }
  subprocess::Process server;  // fork-safe start: see subprocess.h
  int port = 0;
  if (server.Start({bin, "--data", dir.string(), "--listen", "127.0.0.1:0", "--http", "", "--workers", "0"},
                   dir.string() + "/server.log")) {
    std::string line;
    if (server.ReadLine(&line, std::chrono::seconds(60)))
      std::sscanf(line.c_str(), "listening grpc=127.0.0.1:%d", &port);
  }
  if (port <= 0) {
    server.Kill(SIGKILL);
    state.SkipWithError("the server did not start");
    return;
  }
  const pid_t pid = server.pid();

  std::atomic<bool> stop{false};
  std::atomic<int64_t> stored{0}, stored_bytes{0}, sessions{0}, injected{0}, injected_seen{0}, errors{0};
  std::mutex lat_mutex;
  std::vector<double> status_ms;
  std::mutex error_mutex;
  std::string first_error;
  auto error = [&](const std::string& what) {
    ++errors;
    std::lock_guard lock(error_mutex);
    if (first_error.empty()) first_error = what;
  };
  for (auto _ : state) {
    std::vector<std::thread> threads;
    const auto start = Clock::now();
    for (int c = 0; c < kClients; ++c) {
      auto channel = grpc::CreateChannel("127.0.0.1:" + std::to_string(port), grpc::InsecureChannelCredentials());
      auto latest = std::make_shared<std::string>();
      auto latest_mutex = std::make_shared<std::mutex>();
      threads.emplace_back([&, c, channel, latest, latest_mutex] {
        auto capture = v1::Capture::NewStub(channel);
        int sent = 0;
        while (!stop) {
          v1::Session session;
          grpc::Status s = capture->CreateSession(Ctx(tokens[c]).get(), TumSessionRequest(kFramesPerSession), &session);
          if (!s.ok()) {
            error("CreateSession: " + s.error_message());
            continue;
          }
          std::vector<v1::Frame> frames;
          std::vector<bool> bad;
          for (int i = 0; i < kFramesPerSession; ++i) {
            frames.push_back(ToFrame(session.session_id(), i, tum[i]));
            bad.push_back(++sent % kInjectEvery == 0);
            if (bad.back()) {
              frames.back().set_color_xxh64(frames.back().color_xxh64() ^ 1);
              ++injected;
            }
          }
          auto result = Stream(*capture, tokens[c], frames);
          if (!result.status.ok()) error("StreamFrames: " + result.status.error_message());
          std::vector<v1::Frame> resend;
          for (const auto& ack : result.acks) {
            if (ack.result() == v1::FrameAck::RESULT_STORED) {
              ++stored;
              stored_bytes += static_cast<int64_t>(tum[ack.index()].color.size() + tum[ack.index()].depth.size());
            } else if (bad[ack.index()] && ack.code() == static_cast<int>(grpc::StatusCode::DATA_LOSS)) {
              ++injected_seen;
              resend.push_back(ToFrame(session.session_id(), ack.index(), tum[ack.index()]));
            } else {
              error("frame " + std::to_string(ack.index()) + ": " + ack.message());
            }
          }
          if (!resend.empty()) {
            auto again = Stream(*capture, tokens[c], resend);
            for (const auto& ack : again.acks) {
              if (ack.result() == v1::FrameAck::RESULT_STORED) {
                ++stored;
                stored_bytes += static_cast<int64_t>(tum[ack.index()].color.size() + tum[ack.index()].depth.size());
              } else {
                error("resent frame: " + ack.message());
              }
            }
          }
          v1::CommitSessionRequest commit;
          commit.set_session_id(session.session_id());
          v1::CommitSessionResponse committed;
          s = capture->CommitSession(Ctx(tokens[c]).get(), commit, &committed);
          if (!s.ok()) {
            if (!stop) error("CommitSession: " + s.error_message());
            continue;
          }
          ++sessions;
          std::lock_guard lock(*latest_mutex);
          *latest = committed.job_id();
        }
      });
      threads.emplace_back([&, c, channel, latest, latest_mutex] {
        auto jobs = v1::Jobs::NewStub(channel);
        std::vector<double> mine;
        auto next = Clock::now();
        while (!stop) {
          next += std::chrono::milliseconds(100);
          std::this_thread::sleep_until(next);
          std::string id;
          {
            std::lock_guard lock(*latest_mutex);
            id = *latest;
          }
          if (id.empty()) continue;
          v1::GetJobRequest req;
          req.set_job_id(id);
          v1::Job job;
          const auto t0 = Clock::now();
          grpc::Status s = jobs->GetJob(Ctx(tokens[c]).get(), req, &job);
          mine.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
          if (!s.ok() || job.job_id() != id) error("GetJob: " + s.error_message());
        }
        std::lock_guard lock(lat_mutex);
        status_ms.insert(status_ms.end(), mine.begin(), mine.end());
      });
    }
    std::this_thread::sleep_for(std::chrono::duration<double>(seconds));
    stop = true;
    for (auto& t : threads) t.join();
    const double wall = std::chrono::duration<double>(Clock::now() - start).count();
    state.counters["seconds"] = wall;
    state.counters["frames/s"] = static_cast<double>(stored.load()) / wall;
    state.counters["MB/s"] = static_cast<double>(stored_bytes.load()) / 1e6 / wall;
    state.counters["sessions"] = static_cast<double>(sessions.load());
  }
  state.counters["status_calls"] = static_cast<double>(status_ms.size());
  state.counters["status_p50_ms"] = Percentile(status_ms, 0.50);
  state.counters["status_p99_ms"] = Percentile(status_ms, 0.99);
  state.counters["status_max_ms"] = Percentile(status_ms, 1.0);
  state.counters["server_peak_rss_mb"] = PeakRssMb(pid);
  state.counters["injected"] = static_cast<double>(injected.load());
  state.counters["injected_answered"] = static_cast<double>(injected_seen.load());
  state.counters["errors"] = static_cast<double>(errors.load());
  if (!first_error.empty()) std::fprintf(stderr, "first error: %s\n", first_error.c_str());
  server.Kill(SIGTERM);
  server.Wait();
  std::filesystem::remove_all(dir);
}

BENCHMARK(BM_Load)->Iterations(1)->UseRealTime()->Unit(benchmark::kSecond);

}  // namespace
}  // namespace rgbd::server::testing
