// TUM trajectory files: one pose a line, `timestamp tx ty tz qx qy qz qw`, `#` comments,
// world_from_camera (https://cvg.cit.tum.de/data/datasets/rgbd-dataset/file_formats).
#pragma once

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "common/dataset/dataset.h"

namespace rgbd {

// Parses a TUM trajectory; fails with the file and line number of the first malformed line.
absl::StatusOr<std::vector<StampedPose>> ReadTumTrajectory(const std::string& path);
// Writes poses with full precision (timestamps to 6 decimals, positions and quaternions to 9).
absl::Status WriteTumTrajectory(const std::string& path, const std::vector<StampedPose>& poses);
// The same text, as a string (for artifacts sent over the network).
std::string FormatTumTrajectory(const std::vector<StampedPose>& poses);
// The poses a measurement tool runs with: the TUM trajectory at `path`, or the dataset's ground
// truth when `path` is empty; an error when that leaves no poses.
absl::StatusOr<std::vector<StampedPose>> PosesOrGroundTruth(const Dataset& dataset, const std::string& path);

// The dataset's frames that have a pose in `poses` (colour timestamps associated within
// `max_difference` seconds), in frame order: frame_of[i] is the dataset frame of poses_of[i].
struct FramesWithPoses {
  std::vector<size_t> frame_of;
  std::vector<StampedPose> poses_of;
};
FramesWithPoses AssociateFramesWithPoses(const Dataset& dataset, const std::vector<StampedPose>& poses,
                                         double max_difference = 0.02);

}  // namespace rgbd
