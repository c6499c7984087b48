#include "common/eval/trajectory_eval.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include <Eigen/Geometry>

#include "absl/strings/str_cat.h"
#include "common/dataset/associate.h"

namespace rgbd {
namespace {

std::vector<StampedPose> SortedByTime(std::vector<StampedPose> poses) {
  std::stable_sort(poses.begin(), poses.end(),
                   [](const StampedPose& a, const StampedPose& b) { return a.timestamp < b.timestamp; });
  return poses;
}

std::vector<double> Timestamps(const std::vector<StampedPose>& poses) {
  std::vector<double> times;
  times.reserve(poses.size());
  for (const StampedPose& pose : poses) times.push_back(pose.timestamp);
  return times;
}

// Index of the element of sorted `times` closest to t.
size_t ClosestIndex(const std::vector<double>& times, double t) {
  const auto it = std::lower_bound(times.begin(), times.end(), t);
  if (it == times.begin()) return 0;
  if (it == times.end()) return times.size() - 1;
  const size_t upper = static_cast<size_t>(it - times.begin());
  return (t - times[upper - 1] <= times[upper] - t) ? upper - 1 : upper;
}

nlohmann::json StatsJson(const ErrorStatistics& s) {
  return {{"rmse", s.rmse}, {"mean", s.mean}, {"median", s.median}, {"std", s.std},
          {"min", s.min},   {"max", s.max},   {"count", s.count}};
}

}  // namespace

ErrorStatistics ComputeStatistics(std::vector<double> errors) {
  ErrorStatistics s;
  s.count = errors.size();
  if (errors.empty()) return s;
  double sum = 0, sum_sq = 0;
  for (double e : errors) {
    sum += e;
    sum_sq += e * e;
  }
  const double n = static_cast<double>(errors.size());
  s.mean = sum / n;
  s.rmse = std::sqrt(sum_sq / n);
  s.std = std::sqrt(std::max(0.0, sum_sq / n - s.mean * s.mean));
  std::sort(errors.begin(), errors.end());
  s.min = errors.front();
  s.max = errors.back();
  const size_t mid = errors.size() / 2;
  s.median = errors.size() % 2 ? errors[mid] : 0.5 * (errors[mid - 1] + errors[mid]);
  return s;
}

absl::StatusOr<TrajectoryEvaluation> EvaluateTrajectory(const std::vector<StampedPose>& ground_truth_in,
                                                        const std::vector<StampedPose>& estimate_in,
                                                        const EvalOptions& options) {
  const std::vector<StampedPose> ground_truth = SortedByTime(ground_truth_in);
  const std::vector<StampedPose> estimate = SortedByTime(estimate_in);
  const std::vector<double> gt_times = Timestamps(ground_truth), est_times = Timestamps(estimate);
  const std::vector<TimestampMatch> matches = AssociateTimestamps(est_times, gt_times, options.max_dt);
  if (matches.size() < 3) {
    return absl::InvalidArgumentError(absl::StrCat("only ", matches.size(),
                                                   " poses associate with the ground truth within ",
                                                   options.max_dt, " s; at least 3 are needed"));
  }
  TrajectoryEvaluation result;
  result.pairs = matches.size();

  // ATE: Umeyama alignment of the estimated positions onto the true ones.
  Eigen::Matrix3Xd est_positions(3, matches.size()), gt_positions(3, matches.size());
  for (size_t k = 0; k < matches.size(); ++k) {
    est_positions.col(k) = estimate[matches[k].first].world_from_camera.translation();
    gt_positions.col(k) = ground_truth[matches[k].second].world_from_camera.translation();
  }
  const Eigen::Matrix4d similarity = Eigen::umeyama(est_positions, gt_positions, options.align_scale);
  result.scale = options.align_scale ? std::cbrt(similarity.topLeftCorner<3, 3>().determinant()) : 1.0;
  result.gt_from_est.linear() = similarity.topLeftCorner<3, 3>() / result.scale;
  result.gt_from_est.translation() = similarity.topRightCorner<3, 1>();
  std::vector<double> ate_errors;
  ate_errors.reserve(matches.size());
  for (size_t k = 0; k < matches.size(); ++k) {
    const Eigen::Vector3d aligned =
        result.scale * (result.gt_from_est.linear() * est_positions.col(k)) + result.gt_from_est.translation();
    ate_errors.push_back((aligned - gt_positions.col(k)).norm());
  }
  result.ate = ComputeStatistics(std::move(ate_errors));

  // RPE over options.rpe_delta seconds.
  std::vector<double> rpe_translation, rpe_rotation;
  for (size_t i = 0; i < estimate.size(); ++i) {
    const size_t j = ClosestIndex(est_times, est_times[i] + options.rpe_delta);
    if (est_times[j] - est_times[i] < options.rpe_delta - options.max_dt) continue;
    const size_t gi = ClosestIndex(gt_times, est_times[i]);
    const size_t gj = ClosestIndex(gt_times, est_times[j]);
    if (std::abs(gt_times[gi] - est_times[i]) > options.max_dt ||
        std::abs(gt_times[gj] - est_times[j]) > options.max_dt) {
      continue;
    }
    const Rigid3d est_motion = estimate[i].world_from_camera.inverse() * estimate[j].world_from_camera;
    const Rigid3d gt_motion = ground_truth[gi].world_from_camera.inverse() * ground_truth[gj].world_from_camera;
    Rigid3d est_scaled = est_motion;
    est_scaled.translation() *= result.scale;
    const Rigid3d error = gt_motion.inverse() * est_scaled;
    rpe_translation.push_back(error.translation().norm());
    rpe_rotation.push_back(RotationAngleDeg(error));
  }
  result.rpe_translation = ComputeStatistics(std::move(rpe_translation));
  result.rpe_rotation_deg = ComputeStatistics(std::move(rpe_rotation));
  return result;
}

nlohmann::json TrajectoryEvaluation::ToJson() const {
  return {{"pairs", pairs},
          {"ate", StatsJson(ate)},
          {"rpe_1s", StatsJson(rpe_translation)},
          {"rpe_1s_rotation_deg", StatsJson(rpe_rotation_deg)},
          {"scale", scale}};
}

std::string TrajectoryEvaluation::ToText() const {
  char buffer[512];
  std::snprintf(buffer, sizeof(buffer),
                "pairs %zu\nATE  rmse %.4f m  mean %.4f m  median %.4f m  max %.4f m\n"
                "RPE(1s) rmse %.4f m  mean %.4f m  median %.4f m  max %.4f m  (%zu pairs; rotation rmse %.3f deg)\n",
                pairs, ate.rmse, ate.mean, ate.median, ate.max, rpe_translation.rmse, rpe_translation.mean,
                rpe_translation.median, rpe_translation.max, rpe_translation.count, rpe_rotation_deg.rmse);
  return buffer;
}

}  // namespace rgbd
