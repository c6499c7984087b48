// depth_consistency_tool: the depth consistency score (depth_consistency.h, the joint
// optimization's gate) of TUM trajectories over a dataset, for measuring the gate (not one of the
// contract's programs). Pairs are chosen once, at the first trajectory's poses.
//
//   depth_consistency_tool DATASET [--every N] [--max-frames N] [--gap S] [--stride N] [--gt] TRAJ...
//
// Every Nth frame (default 10) is scored; --gt also scores the dataset's ground truth. Prints one
// JSON object per trajectory.
#include <cstdio>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "common/dataset/associate.h"
#include "common/dataset/dataset.h"
#include "common/dataset/trajectory_io.h"
#include "worker/depth/depth_preprocessing.h"
#include "worker/evaluation/depth_consistency.h"

namespace {

int Fail(const std::string& message) {
  std::fprintf(stderr, "depth_consistency_tool: %s\n", message.c_str());
  return 1;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 3)
    return Fail(
        "usage: depth_consistency_tool DATASET [--every N] [--max-frames N] [--gap S] [--stride N] [--gt] TRAJ...");
  rgbd::DatasetOptions dataset_options;
  rgbd::DepthConsistencyOptions options;
  int every = 10;
  bool with_gt = false;
  std::vector<std::string> paths;
  for (int k = 2; k < argc; ++k) {
    const std::string arg = argv[k];
    if (arg == "--every" && k + 1 < argc) {
      every = std::max(1, std::stoi(argv[++k]));
    } else if (arg == "--max-frames" && k + 1 < argc) {
      dataset_options.max_frames = std::stoi(argv[++k]);
    } else if (arg == "--gap" && k + 1 < argc) {
      options.min_time_gap_s = std::stod(argv[++k]);
    } else if (arg == "--stride" && k + 1 < argc) {
      options.stride = std::stoi(argv[++k]);
    } else if (arg == "--gt") {
      with_gt = true;
    } else {
      paths.push_back(arg);
    }
  }
  absl::StatusOr<rgbd::Dataset> dataset = rgbd::Dataset::Open(argv[1], dataset_options);
  if (!dataset.ok()) return Fail(std::string(dataset.status().message()));
  const rgbd::RgbdCalibration& calibration = dataset->calibration();
  rgbd::DepthPreprocessOptions preprocess_options;
  absl::StatusOr<rgbd::DepthPreprocessor> preprocessor =
      rgbd::DepthPreprocessor::Create(calibration, preprocess_options);
  if (!preprocessor.ok()) return Fail(std::string(preprocessor.status().message()));
  const rgbd::PinholeCamera camera = calibration.depth.WithoutDistortion();

  std::vector<std::pair<std::string, std::vector<rgbd::StampedPose>>> trajectories;
  for (const std::string& path : paths) {
    absl::StatusOr<std::vector<rgbd::StampedPose>> poses = rgbd::ReadTumTrajectory(path);
    if (!poses.ok()) return Fail(std::string(poses.status().message()));
    trajectories.push_back({path, *poses});
  }
  if (with_gt) trajectories.push_back({"ground truth", dataset->ground_truth()});
  if (trajectories.empty()) return Fail("no trajectory");

  // The scored frames: every Nth that every trajectory poses (nearest stamp within 20 ms).
  std::vector<double> stamps, depth_stamps;
  std::vector<size_t> frames;
  for (size_t i = 0; i < dataset->size(); i += static_cast<size_t>(every)) {
    frames.push_back(i);
    stamps.push_back(dataset->records()[i].color_timestamp);
    depth_stamps.push_back(dataset->records()[i].depth_timestamp);
  }
  std::vector<std::vector<rgbd::Rigid3d>> poses(trajectories.size(), std::vector<rgbd::Rigid3d>(frames.size()));
  std::vector<bool> posed(frames.size(), true);
  for (size_t t = 0; t < trajectories.size(); ++t) {
    std::vector<double> times;
    for (const rgbd::StampedPose& p : trajectories[t].second) times.push_back(p.timestamp);
    std::vector<bool> found(frames.size(), false);
    // The ground truth at the depth images' instants (the trajectories are written with the colour
    // stamps but hold the depth camera at the depth instant).
    const bool truth = with_gt && t + 1 == trajectories.size();
    for (const rgbd::TimestampMatch& m : rgbd::AssociateTimestamps(truth ? depth_stamps : stamps, times, 0.02)) {
      poses[t][m.first] = trajectories[t].second[m.second].world_from_camera;
      found[m.first] = true;
    }
    for (size_t k = 0; k < frames.size(); ++k) posed[k] = posed[k] && found[k];
  }
  std::vector<cv::Mat> depth;
  std::vector<double> kept_stamps;
  std::vector<std::vector<rgbd::Rigid3d>> kept(trajectories.size());
  cv::Mat metres;
  for (size_t k = 0; k < frames.size(); ++k) {
    if (!posed[k]) continue;
    absl::StatusOr<rgbd::RgbdFrame> frame = dataset->LoadFrame(frames[k]);
    if (!frame.ok()) return Fail(std::string(frame.status().message()));
    rgbd::RawDepthToMetres(frame->depth, calibration.depth_units_per_metre, 0.1, 4.0, &metres);
    cv::Mat undistorted;
    preprocessor->UndistortDepth(metres, &undistorted);
    depth.push_back(undistorted);
    kept_stamps.push_back(stamps[k]);
    for (size_t t = 0; t < trajectories.size(); ++t) kept[t].push_back(poses[t][k]);
  }
  const auto pairs = rgbd::SelectConsistencyPairs(depth, kept_stamps, camera, kept[0], options);
  for (size_t t = 0; t < trajectories.size(); ++t) {
    const rgbd::DepthConsistencyScore score = rgbd::ScoreDepthConsistency(depth, camera, kept[t], pairs, options);
    nlohmann::json out = score.ToJson();
    out["trajectory"] = trajectories[t].first;
    out["frames"] = depth.size();
    std::printf("%s\n", out.dump().c_str());
  }
  return 0;
}
