// Cost of the joint optimization against the number of key frames (docs/optimization.md):
// a synthetic corridor-like loop of N key frames (positions on a 1-m-per-40-frames circle walked
// round N / 200 times), each key frame seeing 40 depth points shared with its next two key frames
// (tracks of three views), drifted odometry, and a loop edge every 20 frames to the frame one lap
// earlier. Reports the solve's wall time (the benchmark's time), residual blocks and peak RSS.
#include <sys/resource.h>

#include <cmath>
#include <random>
#include <vector>

#include <benchmark/benchmark.h>

#include "worker/optimization/joint_optimization.h"

namespace rgbd {
namespace {

struct Problem {
  std::vector<Rigid3d> initial;
  std::vector<Track> tracks;
  std::vector<OdometryEdge> odometry;
  std::vector<LoopEdge> loops;
};

Problem MakeProblem(int num_frames) {
  constexpr int kFramesPerLap = 200;
  Problem problem;
  std::mt19937_64 rng(1);
  std::normal_distribution<double> unit(0.0, 1.0);
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  std::vector<Rigid3d> truth;
  for (int i = 0; i < num_frames; ++i) {
    const double angle = 2.0 * M_PI * i / kFramesPerLap;
    Rigid3d pose = Rigid3d::Identity();
    pose.linear() = Eigen::AngleAxisd(-angle, Eigen::Vector3d::UnitY()).toRotationMatrix();
    pose.translation() = Eigen::Vector3d(5 * std::sin(angle), 0.0, 5 * std::cos(angle));
    truth.push_back(pose);
  }
  problem.initial.push_back(truth[0]);
  for (int i = 1; i < num_frames; ++i) {
    Eigen::Matrix<double, 6, 1> noise;
    for (int k = 0; k < 6; ++k) noise[k] = (k < 3 ? 0.002 : 0.004) * unit(rng);
    problem.initial.push_back(Orthonormalized(problem.initial.back() * truth[i - 1].inverse() * truth[i] * ExpSe3(noise)));
  }
  problem.odometry = ConsecutiveOdometryEdges(problem.initial, 0.004, 0.002);
  for (int i = 0; i + 2 < num_frames; ++i) {
    for (int k = 0; k < 40; ++k) {
      const Eigen::Vector3d point_in_world = truth[i] * Eigen::Vector3d(uniform(rng), 0.7 * uniform(rng), 2.0 + uniform(rng));
      Track track;
      for (int j = i; j < i + 3; ++j) {
        TrackObservation observation;
        observation.frame = j;
        observation.has_point = true;
        const Eigen::Vector3d p = truth[j].inverse() * point_in_world + 0.003 * Eigen::Vector3d(unit(rng), unit(rng), unit(rng));
        observation.point_in_world = problem.initial[j] * p;
        track.observations.push_back(observation);
      }
      problem.tracks.push_back(track);
    }
  }
  for (int b = kFramesPerLap; b < num_frames; b += 20) {
    LoopEdge loop;
    loop.frame_a = b - kFramesPerLap;
    loop.frame_b = b;
    for (int k = 0; k < 40; ++k) {
      const Eigen::Vector3d point_in_world = truth[b] * Eigen::Vector3d(uniform(rng), 0.7 * uniform(rng), 2.0 + uniform(rng));
      loop.points_in_a.push_back(truth[loop.frame_a].inverse() * point_in_world);
      loop.points_in_b.push_back(truth[b].inverse() * point_in_world);
    }
    problem.loops.push_back(loop);
  }
  return problem;
}

void BM_OptimizeTrajectory(benchmark::State& state) {
  const Problem problem = MakeProblem(static_cast<int>(state.range(0)));
  JointOptimizationOptions options;
  options.num_threads = 1;
  JointOptimizationSummary summary;
  for (auto _ : state) {
    absl::StatusOr<JointOptimizationResult> result =
        OptimizeTrajectory(problem.initial, problem.tracks, problem.odometry, problem.loops, options);
    if (!result.ok()) {
      state.SkipWithError(std::string(result.status().message()).c_str());
      return;
    }
    summary = result->summary;
  }
  rusage usage;
  getrusage(RUSAGE_SELF, &usage);
  state.counters["key_frames"] = static_cast<double>(state.range(0));
  state.counters["residual_blocks"] = summary.num_residual_blocks;
  state.counters["iterations"] = summary.num_iterations;
  state.counters["peak_rss_mb"] = usage.ru_maxrss / 1024.0;
}
BENCHMARK(BM_OptimizeTrajectory)->Arg(250)->Arg(500)->Arg(1000)->Arg(2000)->Unit(benchmark::kMillisecond)->Iterations(1);

}  // namespace
}  // namespace rgbd

BENCHMARK_MAIN();
