// TSDF integration and raycast per 640x480 frame on the real TUM fr1/rpy depth frames with their
// ground-truth poses (1 cm voxels, 4 cm truncation unless stated). Run: build/bench/tsdf_volume_benchmark
#include <benchmark/benchmark.h>

#include "worker/fusion/internal/tum_frames.h"
#include "worker/fusion/tsdf_volume.h"

namespace rgbd {
namespace {

constexpr int kFrames = 30;

const std::vector<internal::TumFrame>& Frames() {
  static const std::vector<internal::TumFrame> frames = internal::LoadTumRpy(kFrames, 2);
  return frames;
}

TsdfOptions BenchOptions(double voxel) {
  TsdfOptions options;
  options.voxel_size = voxel;
  options.truncation = 4.0 * voxel;
  options.depth_max = 4.0;
  return options;
}

// Integration into a volume that already holds the sequence's surfaces (the steady state).
void BM_Integrate(benchmark::State& state) {
  const auto& frames = Frames();
  if (frames.empty()) {
    state.SkipWithError("TUM fr1/rpy not found");
    return;
  }
  const PinholeCamera camera = internal::Freiburg1Camera();
  TsdfVolume volume(BenchOptions(state.range(0) / 1000.0));
  const bool with_color = state.range(1) != 0;
  for (const auto& frame : frames) {
    volume.Integrate(frame.depth_m, with_color ? frame.color_bgr : cv::Mat(), camera, frame.world_from_camera);
  }
  size_t i = 0;
  for (auto _ : state) {
    const auto& frame = frames[i++ % frames.size()];
    volume.Integrate(frame.depth_m, with_color ? frame.color_bgr : cv::Mat(), camera, frame.world_from_camera);
  }
  state.counters["blocks"] = static_cast<double>(volume.num_blocks());
  state.counters["MB"] = volume.memory_bytes() / 1048576.0;
}
BENCHMARK(BM_Integrate)->ArgsProduct({{10, 20}, {0, 1}})->Unit(benchmark::kMillisecond)->MeasureProcessCPUTime()->UseRealTime();

// Integration of the first frame into an empty volume (allocation included).
void BM_IntegrateFirstFrame(benchmark::State& state) {
  const auto& frames = Frames();
  if (frames.empty()) {
    state.SkipWithError("TUM fr1/rpy not found");
    return;
  }
  const PinholeCamera camera = internal::Freiburg1Camera();
  size_t blocks = 0;
  for (auto _ : state) {
    TsdfVolume volume(BenchOptions(0.01));
    volume.Integrate(frames[0].depth_m, frames[0].color_bgr, camera, frames[0].world_from_camera);
    blocks = volume.num_blocks();
  }
  state.counters["blocks"] = static_cast<double>(blocks);
}
BENCHMARK(BM_IntegrateFirstFrame)->Unit(benchmark::kMillisecond)->MeasureProcessCPUTime()->UseRealTime();

void BM_Raycast(benchmark::State& state) {
  const auto& frames = Frames();
  if (frames.empty()) {
    state.SkipWithError("TUM fr1/rpy not found");
    return;
  }
  const PinholeCamera full = internal::Freiburg1Camera();
  TsdfVolume volume(BenchOptions(state.range(0) / 1000.0));
  for (const auto& frame : frames) {
    volume.Integrate(frame.depth_m, frame.color_bgr, full, frame.world_from_camera);
  }
  const bool with_color = state.range(1) != 0;
  // range(2): pyramid level of the raycast camera (0 = 640x480, 1 = 320x240).
  const PinholeCamera camera = full.Scaled(static_cast<int>(state.range(2)));
  size_t i = 0;
  double valid = 0;
  for (auto _ : state) {
    const auto& frame = frames[i++ % frames.size()];
    const RaycastResult result = volume.Raycast(camera, frame.world_from_camera, with_color);
    benchmark::DoNotOptimize(result.vertex_map.data);
    state.PauseTiming();
    const cv::Mat z = result.vertex_map.reshape(1);
    valid += cv::countNonZero(z == z) / 3.0 / (camera.width * camera.height);
    state.ResumeTiming();
  }
  state.counters["valid_share"] = valid / state.iterations();
}
BENCHMARK(BM_Raycast)->ArgsProduct({{10, 20}, {0, 1}, {0}})->Unit(benchmark::kMillisecond)->MeasureProcessCPUTime()->UseRealTime();
BENCHMARK(BM_Raycast)->Args({10, 0, 1})->Unit(benchmark::kMillisecond)->MeasureProcessCPUTime()->UseRealTime();

}  // namespace
}  // namespace rgbd

BENCHMARK_MAIN();
