// Cost of the pipeline's joint optimization (RefineDepthTrajectory, the problem `rgbd reconstruct`
// solves) against the length of the sequence, every frame a key frame (docs/optimization.md, issue 7
// "Cost"): a camera walking round a 5 m circle (200 frames a lap, 1.8 deg and 16 cm a frame, laps
// repeated for the longer runs), each frame starting 40 tracks on points 2-3 m ahead that the next
// frames see too (4 views, 0.7 px pixel noise, Kinect depth noise, 3 % wrong matches), odometry
// drifted by 2 mm / 0.11 deg a frame. Reports the solve's wall time (the benchmark's time), residual
// blocks, iterations, peak RSS and the ATE before and after.
//   build/bench/depth_refinement_benchmark --benchmark_filter='/2000'   (one size per process for its RSS)
#include <benchmark/benchmark.h>
#include <sys/resource.h>

#include <cmath>
#include <random>
#include <vector>

#include "worker/optimization/depth_refinement.h"

namespace rgbd {
namespace {

struct Sequence {
  RgbdCalibration calibration;
  std::vector<Rigid3d> truth;
  std::vector<StampedPose> odometry;
  RgbFrontEndResult front_end;
};

Sequence MakeSequence(int num_frames) {
  constexpr int kFramesPerLap = 200;
  constexpr int kViews = 4;
  Sequence sequence;
  std::mt19937_64 rng(7);
  std::normal_distribution<double> unit(0.0, 1.0);
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  const PinholeCamera camera;  // 640 x 480, f = 525, no distortion
  sequence.front_end.camera = camera;
  for (int i = 0; i < num_frames; ++i) {
    const double angle = 2.0 * M_PI * i / kFramesPerLap;
    Rigid3d pose = Rigid3d::Identity();
    pose.linear() = Eigen::AngleAxisd(-angle, Eigen::Vector3d::UnitY()).toRotationMatrix();
    pose.translation() = Eigen::Vector3d(5 * std::sin(angle), 0.0, 5 * std::cos(angle));
    sequence.truth.push_back(pose);
  }
  Rigid3d pose = sequence.truth[0];
  for (int i = 0; i < num_frames; ++i) {
    if (i > 0) {
      Eigen::Matrix<double, 6, 1> twist;
      for (int k = 0; k < 6; ++k) twist[k] = 0.002 * unit(rng);
      pose = pose * sequence.truth[i - 1].inverse() * sequence.truth[i] * ExpSe3(twist);
    }
    sequence.odometry.push_back({0.033 * i, pose});
    sequence.front_end.world_from_camera.push_back(pose);  // colour = depth camera here
    sequence.front_end.key_frames.push_back(i);
  }
  for (int i = 0; i + kViews <= num_frames; ++i) {
    for (int k = 0; k < 40; ++k) {
      const Eigen::Vector3d landmark =
          sequence.truth[i] * Eigen::Vector3d(0.8 * uniform(rng), 0.6 * uniform(rng), 2.5 + 0.5 * uniform(rng));
      Track track;
      Eigen::Vector3d sum = Eigen::Vector3d::Zero();
      for (int j = i; j < i + kViews; ++j) {
        const Eigen::Vector3d p = sequence.truth[j].inverse() * landmark;
        Eigen::Vector2d pixel(camera.fx * p.x() / p.z() + camera.cx, camera.fy * p.y() / p.z() + camera.cy);
        pixel += 0.7 * Eigen::Vector2d(unit(rng), unit(rng));
        if (0.5 * (1.0 + uniform(rng)) < 0.03) pixel += Eigen::Vector2d(30.0, -20.0);  // a wrong match
        const double z = p.z() + 1.43e-3 * p.z() * p.z() * unit(rng);
        TrackObservation observation;
        observation.frame = j;
        observation.pixel = pixel;
        observation.has_point = true;
        observation.point_in_world = sequence.front_end.world_from_camera[j] * camera.Unproject(pixel, z);
        sum += observation.point_in_world;
        track.observations.push_back(observation);
      }
      track.has_point = track.point_from_depth = true;
      track.point_in_world = sum / kViews;
      sequence.front_end.tracks.push_back(track);
    }
  }
  return sequence;
}

double Ate(const std::vector<Rigid3d>& truth, const std::vector<StampedPose>& estimate) {
  double sum = 0.0;
  for (size_t i = 0; i < truth.size(); ++i) {
    sum += (truth[i].translation() - estimate[i].world_from_camera.translation()).squaredNorm();
  }
  return std::sqrt(sum / static_cast<double>(truth.size()));
}

void BM_RefineDepthTrajectory(benchmark::State& state) {
  const Sequence sequence = MakeSequence(static_cast<int>(state.range(0)));
  RefinementOptions options;
  options.estimate_readout = false;  // a global-shutter sequence
  options.num_threads = 1;
  RefinementSummary summary;
  double ate_after = 0.0;
  for (auto _ : state) {
    absl::StatusOr<TrajectoryRefinement> result =
        RefineDepthTrajectory(sequence.front_end, sequence.odometry, sequence.calibration, options);
    if (!result.ok()) {
      state.SkipWithError(std::string(result.status().message()).c_str());
      return;
    }
    summary = result->summary;
    ate_after = Ate(sequence.truth, result->world_from_depth);
  }
  rusage usage;
  getrusage(RUSAGE_SELF, &usage);
  state.counters["frames"] = static_cast<double>(state.range(0));
  state.counters["residual_blocks"] = summary.num_residual_blocks;
  state.counters["iterations"] = summary.num_iterations;
  state.counters["peak_rss_mb"] = usage.ru_maxrss / 1024.0;
  state.counters["ate_before_cm"] = 100.0 * Ate(sequence.truth, sequence.odometry);
  state.counters["ate_after_cm"] = 100.0 * ate_after;
}
BENCHMARK(BM_RefineDepthTrajectory)
    ->Arg(250)
    ->Arg(500)
    ->Arg(1000)
    ->Arg(2000)
    ->Unit(benchmark::kMillisecond)
    ->Iterations(1);

}  // namespace
}  // namespace rgbd

BENCHMARK_MAIN();
