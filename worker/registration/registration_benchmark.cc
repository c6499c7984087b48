// Runtime and accuracy of Algorithms 2-3 on synthetic control points (docs/registration.md).
// Counters: worst relative scale error, rotation (deg) and translation (mm) error over 20 seeds.
#include <benchmark/benchmark.h>
#include <cmath>
#include <random>
#include "worker/registration/internal/synthetic_control_points.h"
#include "worker/registration/registration.h"
namespace rgbd {
namespace {
using internal::MakeControlPoints;
using internal::TrueDepthworldFromSfm;
using ControlPoints = internal::SyntheticControlPoints;

// Args: outlier percent, noise in micrometres, relative-threshold cap in 1/10000 (1000000 = off).
void BM_EstimateScaleRobust(benchmark::State& state) {
  const double outliers = state.range(0) / 100.0, noise = state.range(1) * 1e-6;
  ScaleOptions options;
  options.max_relative_error = state.range(2) * 1e-4;
  double worst = 0.0;
  for (auto _ : state) {
    worst = 0.0;
    for (int seed = 1; seed <= 20; ++seed) {
      const ControlPoints points = MakeControlPoints(150, outliers, noise, seed);
      const auto report = EstimateScaleRobust(points.sfm, points.depth, options);
      worst = std::max(worst, report.ok() ? std::abs(report->scale / 2.7 - 1.0) : 1.0);
    }
  }
  state.counters["worst_scale_error_pct"] = 100.0 * worst;
}
BENCHMARK(BM_EstimateScaleRobust)->Args({0, 0, 100})->Args({40, 0, 100})->Args({40, 5000, 100})
    ->Args({20, 5000, 1000000})->Args({40, 0, 1000000})->Args({40, 5000, 1000000})->Unit(benchmark::kMillisecond);

// Args: outlier percent, noise in micrometres, refinement on (1) / off (0).
void BM_RegisterSfmToDepth(benchmark::State& state) {
  const double outliers = state.range(0) / 100.0, noise = state.range(1) * 1e-6;
  RegistrationOptions options;
  options.rigid.inlier_threshold = std::max(0.01, 6.0 * noise);
  options.refine_similarity = state.range(2) != 0;
  const Sim3d truth = TrueDepthworldFromSfm();
  double worst_scale = 0.0, worst_rotation = 0.0, worst_translation = 0.0;
  for (auto _ : state) {
    worst_scale = worst_rotation = worst_translation = 0.0;
    for (int seed = 1; seed <= 20; ++seed) {
      const ControlPoints points = MakeControlPoints(150, outliers, noise, seed);
      const auto report = RegisterSfmToDepth(points.sfm, points.depth, options);
      if (!report.ok()) {
        worst_scale = 1.0;
        continue;
      }
      const Sim3d& sim = report->depthworld_from_sfm;
      worst_scale = std::max(worst_scale, std::abs(sim.scale / truth.scale - 1.0));
      worst_rotation = std::max(worst_rotation, Eigen::AngleAxisd(sim.rotation.transpose() * truth.rotation).angle() * 180.0 / M_PI);
      worst_translation = std::max(worst_translation, (sim.translation - truth.translation).norm());
    }
  }
  state.counters["worst_scale_error_pct"] = 100.0 * worst_scale;
  state.counters["worst_rotation_deg"] = worst_rotation;
  state.counters["worst_translation_mm"] = 1000.0 * worst_translation;
}
BENCHMARK(BM_RegisterSfmToDepth)->Args({40, 0, 1})->Args({40, 5000, 0})->Args({40, 5000, 1})->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace rgbd

BENCHMARK_MAIN();
