// Job dispatch and status latency on loopback (issue 4), against an in-process rgbd-server
// (durable SQLite + blobs in a temporary directory, gRPC and HTTP on 127.0.0.1 port 0, no local
// workers):
//   BM_Dispatch/4       500 trivial jobs (1-frame sessions, committed before timing) drained by
//                       4 benchmark threads acting as workers over the Worker service:
//                       LeaseJob -> CompleteJob. Reports the round trip per job (p50/p99, ms)
//                       and the dispatch overhead per job = wall time x workers / jobs.
//   BM_StatusGrpc/64/I  64 concurrent pollers calling Jobs.GetJob on random jobs of the 500,
//                       back to back (I = 0, saturation) or each every I ms (I = 20, 100).
//   RGBD_BENCH_NO_CACHE=1   turns the job status cache and the token cache off (the server
//                       before them), to compare on the same binary and machine.
//   BM_StatusHttp/64/I  64 concurrent pollers doing GET /v1/jobs/{id} (one keep-alive
//                       connection each). Target: p99 < 10 ms on loopback.
//   p50/p99 are over the steady-state polls; each poller's first call (which connects) is
//   reported apart as first_poll_*. All pollers, the server and the workers share the CPUs.
// Bounded: 500 jobs, 64 x 100 polls per iteration, one iteration each.
//   build/bench/jobs_benchmark
#include <benchmark/benchmark.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <random>
#include <thread>

#include "tests/integration/server_test_util.h"
// After the Eigen headers pulled in above (httplib.h brings macros that break them).
#include <httplib.h>

namespace rgbd::server::testing {
namespace {

constexpr int kJobs = 500;
constexpr int kPollsPerPoller = 100;
constexpr int kSize = 16;  // tiny frames: the jobs are trivial, what is timed is the service

using Clock = std::chrono::steady_clock;

double Ms(Clock::duration d) { return std::chrono::duration<double, std::milli>(d).count(); }

double Percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  size_t i = static_cast<size_t>(p * static_cast<double>(v.size() - 1) + 0.5);
  return v[std::min(i, v.size() - 1)];
}

v1::CreateSessionRequest TinySession(int i) {
  v1::CreateSessionRequest r;
  r.set_name("bench-" + std::to_string(i));
  auto* color = r.mutable_calibration()->mutable_color();
  color->set_width(kSize);
  color->set_height(kSize);
  color->set_fx(20);
  color->set_fy(20);
  color->set_cx(kSize / 2.0);
  color->set_cy(kSize / 2.0);
  r.mutable_calibration()->set_depth_units_per_metre(5000);
  r.set_expected_frames(1);
  r.set_color_codec(v1::COLOR_CODEC_PNG);
  r.set_depth_codec(v1::DEPTH_CODEC_RVL);
  return r;
}

// A server with kJobs queued jobs, shared by the benchmarks of one process run.
struct Bench {
  std::filesystem::path dir;
  std::string client_token, worker_token;
  std::unique_ptr<ServerApp> app;
  std::shared_ptr<grpc::Channel> channel;
  std::vector<std::string> jobs;
  std::string error;

  Bench() {
    dir = FreshDir("jobs_bench");
    client_token = MakeToken(dir.string(), "bench-client", Role::kClient);
    worker_token = MakeToken(dir.string(), "bench-worker", Role::kWorker);
    ServerOptions options;
    options.data_dir = dir.string();
    options.listen = "127.0.0.1:0";
    options.http = "127.0.0.1:0";
    options.workers = 0;
    options.drain_seconds = 1;
    // RGBD_BENCH_NO_CACHE=1: the server as it was before the status and token caches.
    if (const char* off = std::getenv("RGBD_BENCH_NO_CACHE"); off && std::string(off) == "1") {
      options.queue.status_cache = false;
      options.token_cache_ms = 0;
    }
    auto started = ServerApp::Start(options);
    if (!started.ok()) {
      error = std::string(started.status().message());
      return;
    }
    app = std::move(*started);
    channel = grpc::CreateChannel("127.0.0.1:" + std::to_string(app->grpc_port()),
                                  grpc::InsecureChannelCredentials());
  }
  ~Bench() {
    if (app) app->Shutdown();
    app.reset();
    std::filesystem::remove_all(dir);
  }

  // Creates, fills (one frame) and commits kJobs sessions, 4 at a time. Untimed setup.
  bool MakeJobs() {
    cv::Mat bgr(kSize, kSize, CV_8UC3, cv::Scalar(40, 80, 120));
    cv::Mat depth(kSize, kSize, CV_16UC1, cv::Scalar(5000));
    EncodedFrame e;
    e.color = *codec::EncodeColor(codec::ColorCodec::kPng, bgr, 90);
    e.depth = *codec::EncodeDepthImage(codec::DepthCodec::kRvl, depth);
    auto capture = v1::Capture::NewStub(channel);
    std::vector<std::string> ids(kJobs);
    std::atomic<int> next{0};
    std::atomic<bool> ok{true};
    std::vector<std::thread> threads;
    for (int t = 0; t < 4; ++t) {
      threads.emplace_back([&] {
        for (int i = next++; i < kJobs && ok; i = next++) {
          v1::Session session;
          if (!capture->CreateSession(Ctx(client_token).get(), TinySession(i), &session).ok()) {
            ok = false;
            return;
          }
          auto r = Stream(*capture, client_token, {ToFrame(session.session_id(), 0, e)});
          v1::CommitSessionRequest req;
          req.set_session_id(session.session_id());
          v1::CommitSessionResponse resp;
          if (r.acks.size() != 1 || r.acks[0].result() != v1::FrameAck::RESULT_STORED ||
              !capture->CommitSession(Ctx(client_token).get(), req, &resp).ok()) {
            ok = false;
            return;
          }
          ids[i] = resp.job_id();
        }
      });
    }
    for (auto& t : threads) t.join();
    jobs = std::move(ids);
    return ok;
  }
};

Bench& Shared() {
  static Bench* bench = [] {
    auto* b = new Bench();
    if (b->error.empty() && !b->MakeJobs()) b->error = "setup: could not create the jobs";
    return b;
  }();
  return *bench;
}

void BM_Dispatch(benchmark::State& state) {
  const int workers = static_cast<int>(state.range(0));
  Bench& b = Shared();
  if (!b.error.empty()) {
    state.SkipWithError(b.error.c_str());
    return;
  }
  std::vector<double> round_trip_ms, lease_ms;
  double wall_ms = 0.0;
  std::atomic<int> completed{0};
  for (auto _ : state) {
    std::vector<std::vector<double>> rt(workers), lt(workers);
    std::vector<std::thread> threads;
    auto start = Clock::now();
    for (int w = 0; w < workers; ++w) {
      threads.emplace_back([&, w] {
        auto stub = v1::Worker::NewStub(b.channel);
        for (;;) {
          auto t0 = Clock::now();
          v1::LeaseJobRequest lease_req;
          lease_req.set_worker_id("bench-" + std::to_string(w));
          lease_req.set_wait_ms(0);
          v1::LeaseJobResponse lease;
          if (!stub->LeaseJob(Ctx(b.worker_token).get(), lease_req, &lease).ok() ||
              !lease.leased()) {
            return;  // the queue is empty
          }
          auto t1 = Clock::now();
          v1::CompleteJobRequest done;
          done.set_job_id(lease.job().job_id());
          done.set_lease_id(lease.lease_id());
          done.set_report_json("{}");
          v1::Job job;
          if (stub->CompleteJob(Ctx(b.worker_token).get(), done, &job).ok() &&
              job.state() == v1::JOB_STATE_SUCCEEDED) {
            ++completed;
          }
          auto t2 = Clock::now();
          lt[w].push_back(Ms(t1 - t0));
          rt[w].push_back(Ms(t2 - t0));
        }
      });
    }
    for (auto& t : threads) t.join();
    wall_ms = Ms(Clock::now() - start);
    for (int w = 0; w < workers; ++w) {
      round_trip_ms.insert(round_trip_ms.end(), rt[w].begin(), rt[w].end());
      lease_ms.insert(lease_ms.end(), lt[w].begin(), lt[w].end());
    }
  }
  if (completed != kJobs) {
    state.SkipWithError(("completed " + std::to_string(completed.load()) + " of " +
                         std::to_string(kJobs) + " jobs").c_str());
    return;
  }
  state.counters["jobs"] = completed.load();
  state.counters["jobs/s"] = completed.load() / (wall_ms / 1e3);
  state.counters["overhead_ms/job"] = wall_ms * workers / completed.load();
  state.counters["lease_p50_ms"] = Percentile(lease_ms, 0.50);
  state.counters["rtt_p50_ms"] = Percentile(round_trip_ms, 0.50);
  state.counters["rtt_p99_ms"] = Percentile(round_trip_ms, 0.99);
}

// Runs `pollers` threads of kPollsPerPoller calls of `poll(thread, job id)`; reports p50/p99.
template <typename MakePoller>
void RunPollers(benchmark::State& state, Bench& b, MakePoller make_poller) {
  const int pollers = static_cast<int>(state.range(0));
  const int interval_ms = static_cast<int>(state.range(1));
  std::vector<double> all, connect_ms;
  std::atomic<int> failures{0};
  double wall_ms = 0.0;
  for (auto _ : state) {
    std::vector<std::vector<double>> lat(pollers);
    std::vector<double> first(pollers);
    std::vector<std::thread> threads;
    std::atomic<int> ready{0};
    std::atomic<bool> go{false};
    auto start = Clock::now();
    for (int p = 0; p < pollers; ++p) {
      threads.emplace_back([&, p] {
        auto poll = make_poller();
        std::mt19937 rng(p);
        std::uniform_int_distribution<int> pick(0, kJobs - 1);
        // The first call of a poller connects (TCP + HTTP/2 or HTTP keep-alive): timed apart.
        auto c0 = Clock::now();
        if (!poll(b.jobs[pick(rng)])) ++failures;
        first[p] = Ms(Clock::now() - c0);
        ++ready;
        while (!go) std::this_thread::yield();
        // Paced pollers (interval > 0) poll every `interval` ms from a random phase; closed
        // loop (0) poll back to back, which measures saturation (latency = pollers / rate).
        auto next = Clock::now() + std::chrono::microseconds(
                                       interval_ms > 0 ? rng() % (interval_ms * 1000) : 0);
        for (int i = 0; i < kPollsPerPoller; ++i) {
          const std::string& id = b.jobs[pick(rng)];
          if (interval_ms > 0) {
            std::this_thread::sleep_until(next);
            next += std::chrono::milliseconds(interval_ms);
          }
          auto t0 = Clock::now();
          if (!poll(id)) ++failures;
          lat[p].push_back(Ms(Clock::now() - t0));
        }
      });
    }
    while (ready < pollers) std::this_thread::yield();
    start = Clock::now();
    go = true;
    for (auto& t : threads) t.join();
    wall_ms = Ms(Clock::now() - start);
    for (auto& l : lat) all.insert(all.end(), l.begin(), l.end());
    connect_ms.insert(connect_ms.end(), first.begin(), first.end());
  }
  if (failures > 0) {
    state.SkipWithError((std::to_string(failures.load()) + " polls failed").c_str());
    return;
  }
  state.counters["polls"] = static_cast<double>(all.size());
  state.counters["polls/s"] = static_cast<double>(all.size()) / (wall_ms / 1e3);
  state.counters["p50_ms"] = Percentile(all, 0.50);
  state.counters["p99_ms"] = Percentile(all, 0.99);
  state.counters["max_ms"] = Percentile(all, 1.0);
  state.counters["first_poll_p50_ms"] = Percentile(connect_ms, 0.50);
  state.counters["first_poll_max_ms"] = Percentile(connect_ms, 1.0);
}

void BM_StatusGrpc(benchmark::State& state) {
  Bench& b = Shared();
  if (!b.error.empty()) {
    state.SkipWithError(b.error.c_str());
    return;
  }
  RunPollers(state, b, [&b] {
    auto stub = std::shared_ptr<v1::Jobs::Stub>(v1::Jobs::NewStub(b.channel));
    return [stub, &b](const std::string& id) {
      v1::GetJobRequest req;
      req.set_job_id(id);
      v1::Job job;
      return stub->GetJob(Ctx(b.client_token).get(), req, &job).ok() && job.job_id() == id;
    };
  });
}

void BM_StatusHttp(benchmark::State& state) {
  Bench& b = Shared();
  if (!b.error.empty()) {
    state.SkipWithError(b.error.c_str());
    return;
  }
  RunPollers(state, b, [&b] {
    auto client = std::make_shared<httplib::Client>("127.0.0.1", b.app->http_port());
    client->set_keep_alive(true);
    client->set_read_timeout(30, 0);
    httplib::Headers headers = {{"Authorization", "Bearer " + b.client_token}};
    return [client, headers](const std::string& id) {
      auto res = client->Get(("/v1/jobs/" + id).c_str(), headers);
      return res && res->status == 200 && res->body.find(id) != std::string::npos;
    };
  });
}

// Status first (the 500 jobs are queued), then dispatch drains them.
// Args: pollers, interval between a poller's polls in ms (0: back to back).
BENCHMARK(BM_StatusGrpc)->ArgNames({"pollers", "interval_ms"})->Args({64, 0})->Args({64, 20})->Args({64, 100})
    ->Iterations(1)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_StatusHttp)->ArgNames({"pollers", "interval_ms"})->Args({64, 0})->Args({64, 20})->Args({64, 100})
    ->Iterations(1)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Dispatch)->Arg(4)->Iterations(1)->UseRealTime()->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace rgbd::server::testing
