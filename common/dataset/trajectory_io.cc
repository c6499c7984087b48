#include "common/dataset/trajectory_io.h"

#include <cstdio>
#include <fstream>
#include <sstream>

#include "absl/strings/str_cat.h"
#include "common/dataset/associate.h"

namespace rgbd {

absl::StatusOr<std::vector<StampedPose>> ReadTumTrajectory(const std::string& path) {
  std::ifstream in(path);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot open trajectory file: ", path));
  std::vector<StampedPose> poses;
  std::string line;
  int line_number = 0;
  while (std::getline(in, line)) {
    ++line_number;
    const size_t first = line.find_first_not_of(" \t\r");
    if (first == std::string::npos || line[first] == '#') continue;
    std::istringstream fields(line);
    double t, tx, ty, tz, qx, qy, qz, qw;
    if (!(fields >> t >> tx >> ty >> tz >> qx >> qy >> qz >> qw)) {
      return absl::InvalidArgumentError(
          absl::StrCat(path, ":", line_number, ": expected 'timestamp tx ty tz qx qy qz qw'"));
    }
    const Eigen::Quaterniond q(qw, qx, qy, qz);
    if (!(q.norm() > 1e-9)) {
      return absl::InvalidArgumentError(absl::StrCat(path, ":", line_number, ": zero quaternion"));
    }
    poses.push_back({t, MakeRigid3d(q, {tx, ty, tz})});
  }
  return poses;
}

std::string FormatTumTrajectory(const std::vector<StampedPose>& poses) {
  std::string out = "# timestamp tx ty tz qx qy qz qw (world_from_camera)\n";
  char buffer[256];
  for (const StampedPose& pose : poses) {
    const Eigen::Quaterniond q(pose.world_from_camera.linear());
    const Eigen::Vector3d t = pose.world_from_camera.translation();
    std::snprintf(buffer, sizeof(buffer), "%.6f %.9f %.9f %.9f %.9f %.9f %.9f %.9f\n", pose.timestamp, t.x(), t.y(),
                  t.z(), q.x(), q.y(), q.z(), q.w());
    out += buffer;
  }
  return out;
}

absl::Status WriteTumTrajectory(const std::string& path, const std::vector<StampedPose>& poses) {
  std::ofstream out(path);
  if (!out) return absl::PermissionDeniedError(absl::StrCat("cannot write trajectory file: ", path));
  out << FormatTumTrajectory(poses);
  if (!out) return absl::DataLossError(absl::StrCat("write failed: ", path));
  return absl::OkStatus();
}

absl::StatusOr<std::vector<StampedPose>> PosesOrGroundTruth(const Dataset& dataset, const std::string& path) {
  std::vector<StampedPose> poses;
  if (!path.empty()) {
    absl::StatusOr<std::vector<StampedPose>> read = ReadTumTrajectory(path);
    if (!read.ok()) return read.status();
    poses = *std::move(read);
  } else {
    poses = dataset.ground_truth();
  }
  if (poses.empty()) return absl::InvalidArgumentError("no poses (no --poses and no ground truth)");
  return poses;
}

FramesWithPoses AssociateFramesWithPoses(const Dataset& dataset, const std::vector<StampedPose>& poses,
                                         double max_difference) {
  std::vector<double> frame_times, pose_times;
  for (const FrameRecord& record : dataset.records()) frame_times.push_back(record.color_timestamp);
  for (const StampedPose& pose : poses) pose_times.push_back(pose.timestamp);
  FramesWithPoses out;
  for (const TimestampMatch& match : AssociateTimestamps(frame_times, pose_times, max_difference)) {
    out.frame_of.push_back(match.first);
    out.poses_of.push_back(poses[match.second]);
  }
  return out;
}

}  // namespace rgbd
