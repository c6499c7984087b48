// ICP per frame on real frames of TUM fr1/rpy (../shared/data): preprocessing of one frame, the
// alignment of consecutive frames, and the whole DepthOdometry::Track() of a frame.
//   build/bench/icp_benchmark [--benchmark_repetitions=5]
// Arg = IcpOptions::threads (0 = automatic). Skips (reports an error) without the dataset.
#include <cstdlib>
#include <string>

#include <benchmark/benchmark.h>

#include "common/dataset/dataset.h"
#include "worker/depth/depth_preprocessing.h"
#include "worker/odometry/depth_odometry.h"
#include "worker/odometry/icp.h"

namespace rgbd {
namespace {

std::string DatasetPath() {
  const char* root = std::getenv("RGBD_SOURCE_DIR");
  return std::string(root != nullptr ? root : ".") + "/../shared/data/tum/rgbd_dataset_freiburg1_rpy";
}

struct Frames {
  absl::StatusOr<Dataset> dataset = absl::UnknownError("not loaded");
  std::vector<RgbdFrame> frames;
};

const Frames& LoadFrames() {
  static Frames* frames = [] {
    auto* loaded = new Frames;
    DatasetOptions options;
    options.max_frames = 40;
    loaded->dataset = Dataset::Open(DatasetPath(), options);
    if (loaded->dataset.ok()) {
      for (size_t i = 0; i < loaded->dataset->size(); ++i) {
        auto frame = loaded->dataset->LoadFrame(i);
        if (frame.ok()) loaded->frames.push_back(*frame);
      }
    }
    return loaded;
  }();
  return *frames;
}

void BM_Preprocess(benchmark::State& state) {
  const Frames& data = LoadFrames();
  if (data.frames.size() < 2) return state.SkipWithError("fr1/rpy not found");
  auto preprocessor = DepthPreprocessor::Create(data.dataset->calibration(), {});
  DepthPyramid pyramid;
  size_t i = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(preprocessor->Process(data.frames[i++ % data.frames.size()], &pyramid));
  }
}
BENCHMARK(BM_Preprocess)->Unit(benchmark::kMillisecond)->UseRealTime();

// Alignment alone of frame i+1 to frame i (pyramids precomputed).
void BM_AlignPointToPlane(benchmark::State& state) {
  const Frames& data = LoadFrames();
  if (data.frames.size() < 2) return state.SkipWithError("fr1/rpy not found");
  auto preprocessor = DepthPreprocessor::Create(data.dataset->calibration(), {});
  std::vector<DepthPyramid> pyramids(data.frames.size());
  for (size_t i = 0; i < data.frames.size(); ++i) {
    if (!preprocessor->Process(data.frames[i], &pyramids[i]).ok()) return state.SkipWithError("bad frame");
  }
  IcpOptions options;
  options.threads = static_cast<int>(state.range(0));
  size_t i = 0;
  for (auto _ : state) {
    const size_t k = i++ % (pyramids.size() - 1);
    benchmark::DoNotOptimize(AlignPointToPlane(pyramids[k + 1], pyramids[k], Rigid3d::Identity(), options));
  }
}
BENCHMARK(BM_AlignPointToPlane)->Arg(0)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

// Everything a frame costs the odometry: preprocessing + alignment + checks (default options).
void BM_Track(benchmark::State& state) {
  const Frames& data = LoadFrames();
  if (data.frames.size() < 2) return state.SkipWithError("fr1/rpy not found");
  DepthOdometryOptions options;
  options.icp.threads = static_cast<int>(state.range(0));
  DepthOdometry odometry(data.dataset->calibration(), options);
  size_t i = 0;
  for (auto _ : state) {
    if (i % data.frames.size() == 0) odometry.Reset();
    benchmark::DoNotOptimize(odometry.Track(data.frames[i++ % data.frames.size()]));
  }
}
BENCHMARK(BM_Track)->Arg(0)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace rgbd

BENCHMARK_MAIN();
