// Cost of the dense matching per key frame (docs/dense.md, docs/benchmarks.md): one reference
// against 4 neighbours at half resolution (320x240) on the synthetic corridor, for the sweep's
// plane count as the baselines give it; and one photometric pose refinement.
#include <benchmark/benchmark.h>

#include "tests/testing/synthetic_scene.h"
#include "worker/dense/dense_enhancement.h"
#include "worker/dense/plane_sweep.h"
#include "worker/dense/pose_refinement.h"

namespace rgbd {
namespace {

Rigid3d LookingAlongX(const Eigen::Vector3d& position) {
  Eigen::Matrix3d axes;
  axes.col(0) = Eigen::Vector3d(0, -1, 0);
  axes.col(1) = Eigen::Vector3d(0, 0, -1);
  axes.col(2) = Eigen::Vector3d(1, 0, 0);
  Rigid3d pose = Rigid3d::Identity();
  pose.linear() = axes;
  pose.translation() = position;
  return pose;
}

std::vector<DenseView> Views(double baseline) {
  testing::SyntheticSceneOptions options;
  options.room_min = Eigen::Vector3d(-1.0, -1.5, 0.0);
  options.room_max = Eigen::Vector3d(6.0, 1.5, 2.5);
  options.texture_scale = 0.3;
  options.texture_octaves = 4;
  options.max_depth = 3.0;
  const testing::SyntheticScene scene(options);
  std::vector<DenseView> views;
  const std::vector<Eigen::Vector3d> offsets = {{0, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
  for (size_t i = 0; i < offsets.size(); ++i) {
    const Rigid3d pose = LookingAlongX(Eigen::Vector3d(0, 0, 1.25) + baseline * offsets[i]);
    const RgbdFrame frame = scene.Render(pose, static_cast<int>(i));
    views.push_back(*PrepareDenseView({0.0, frame.color, frame.depth, pose}, scene.calibration(), 1, 3.0));
  }
  return views;
}

// range(0): baseline in millimetres (the plane count grows with it).
void BM_PlaneSweep(benchmark::State& state) {
  const std::vector<DenseView> views = Views(state.range(0) / 1000.0);
  const std::vector<const DenseView*> neighbours = {&views[1], &views[2], &views[3], &views[4]};
  PlaneSweepOptions options;
  options.use_depth_prior = state.range(1) != 0;
  PlaneSweepWorkspace workspace;
  int planes = 0;
  for (auto _ : state) {
    absl::StatusOr<DenseDepthMap> map = PlaneSweepDepth(views[0], neighbours, options, &workspace);
    planes = map->planes;
    benchmark::DoNotOptimize(map->matched_pixels);
  }
  state.counters["planes"] = planes;
}
BENCHMARK(BM_PlaneSweep)->Args({50, 1})->Args({100, 1})->Args({200, 1})->Unit(benchmark::kMillisecond);

void BM_PoseRefinement(benchmark::State& state) {
  const std::vector<DenseView> views = Views(0.1);
  const Rigid3d n_from_r = views[1].world_from_camera.inverse() * views[0].world_from_camera;
  for (auto _ : state) {
    benchmark::DoNotOptimize(RefineRelativePose(views[0], views[1], n_from_r, PoseRefinementOptions()));
  }
}
BENCHMARK(BM_PoseRefinement)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace rgbd

BENCHMARK_MAIN();
