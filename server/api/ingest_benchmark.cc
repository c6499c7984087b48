// Ingest throughput on loopback (issue 3): frames/s and MB/s for 1 and 8 concurrent uploads of
// the TUM sample (200 frames, JPEG q90 + RVL) into an in-process server with durable storage,
// with and without group commit (IngestLimits::group_commit).
//   build/bench/ingest_benchmark --benchmark_min_time=1
#include <benchmark/benchmark.h>

#include <atomic>

#include "tests/integration/server_test_util.h"

namespace rgbd::server::testing {
namespace {

void BM_Ingest(benchmark::State& state) {
  const int streams = static_cast<int>(state.range(0));
  const bool group_commit = state.range(1) != 0;
  constexpr int kFrames = 200;
  const auto& tum = TumFrames(kFrames);
  auto dir = FreshDir("ingest_bench");
  std::string token = MakeToken(dir.string(), "bench", Role::kClient);
  ServerOptions options;
  options.data_dir = dir.string();
  options.listen = "127.0.0.1:0";
  options.http = "";
  options.workers = 0;
  options.ingest.group_commit = group_commit;
  auto app = ServerApp::Start(options);
  if (!app.ok()) {
    state.SkipWithError(std::string(app.status().message()).c_str());
    return;
  }
  int64_t bytes_per_upload = 0;
  for (const auto& f : tum) bytes_per_upload += f.color.size() + f.depth.size();
  int64_t frames_done = 0;
  for (auto _ : state) {
    std::vector<std::thread> threads;
    std::atomic<int> stored{0};
    for (int s = 0; s < streams; ++s) {
      threads.emplace_back([&] {
        // Each upload on its own connection, as separate `rgbd upload` processes would be.
        grpc::ChannelArguments args;
        args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);
        auto own = grpc::CreateCustomChannel(
            "127.0.0.1:" + std::to_string((*app)->grpc_port()), grpc::InsecureChannelCredentials(),
            args);
        auto stub = v1::Capture::NewStub(own);
        v1::Session session;
        stub->CreateSession(Ctx(token).get(), TumSessionRequest(kFrames), &session);
        std::vector<v1::Frame> frames;
        for (int i = 0; i < kFrames; ++i) frames.push_back(ToFrame(session.session_id(), i, tum[i]));
        auto r = Stream(*stub, token, frames);
        for (const auto& a : r.acks) stored += a.result() == v1::FrameAck::RESULT_STORED;
      });
    }
    for (auto& t : threads) t.join();
    if (stored != streams * kFrames) state.SkipWithError("not every frame was stored");
    frames_done += streams * kFrames;
  }
  state.counters["frames/s"] = benchmark::Counter(frames_done, benchmark::Counter::kIsRate);
  state.counters["MB/s"] = benchmark::Counter(
      static_cast<double>(frames_done) / kFrames * bytes_per_upload / 1e6, benchmark::Counter::kIsRate);
  (*app)->Shutdown();
  app->reset();
  std::filesystem::remove_all(dir);
}
// Args: concurrent uploads, group commit (1) or one fsync'ed transaction per frame (0).
BENCHMARK(BM_Ingest)->ArgNames({"streams", "group"})->Args({1, 0})->Args({1, 1})->Args({8, 0})
    ->Args({8, 1})->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(2);

}  // namespace
}  // namespace rgbd::server::testing
