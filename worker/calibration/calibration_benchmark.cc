// Time of one calibration (corners given): 20 synthetic views of a 9x6 board, with and without the
// covariance. Run: build/bench/calibration_benchmark
#include <random>

#include <benchmark/benchmark.h>
#include <Eigen/Geometry>

#include "worker/calibration/camera_calibration.h"

namespace rgbd::calibration {
namespace {

std::vector<std::vector<Eigen::Vector2d>> Views(int count) {
  PinholeCamera camera;
  camera.distortion = {-0.2, 0.08, 0.001, -0.001, -0.02};
  BoardGeometry board;
  board.square_size = 0.025;
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> tilt(-0.5, 0.5), depth(0.35, 0.55);
  std::normal_distribution<double> noise(0.0, 0.2);
  std::vector<std::vector<Eigen::Vector2d>> views;
  while (static_cast<int>(views.size()) < count) {
    Rigid3d camera_from_board = Rigid3d::Identity();
    camera_from_board.linear() = (Eigen::AngleAxisd(tilt(rng), Eigen::Vector3d::UnitX()) *
                                  Eigen::AngleAxisd(tilt(rng), Eigen::Vector3d::UnitY()))
                                     .toRotationMatrix();
    camera_from_board.translation() = Eigen::Vector3d(0, 0, depth(rng)) - camera_from_board.linear() *
                                                                              Eigen::Vector3d(0.1, 0.0625, 0);
    std::vector<Eigen::Vector2d> pixels;
    for (const Eigen::Vector3d& corner : board.CornersInBoard()) {
      pixels.push_back(camera.Project(camera_from_board * corner) + Eigen::Vector2d(noise(rng), noise(rng)));
    }
    views.push_back(std::move(pixels));
  }
  return views;
}

void BM_CalibrateCamera(benchmark::State& state) {
  const auto views = Views(20);
  BoardGeometry board;
  board.square_size = 0.025;
  CalibrationOptions options;
  options.compute_covariance = state.range(0) != 0;
  for (auto _ : state) {
    auto result = CalibrateCamera(board, views, 640, 480, options);
    benchmark::DoNotOptimize(result);
  }
}
BENCHMARK(BM_CalibrateCamera)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace rgbd::calibration

BENCHMARK_MAIN();
