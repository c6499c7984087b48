#include "worker/odometry/depth_odometry.h"

#include <algorithm>
#include <chrono>
#include <cmath>

#include "absl/strings/str_format.h"

namespace rgbd {

const char* OdometryTargetKindName(OdometryTargetKind kind) {
  switch (kind) {
    case OdometryTargetKind::kNone:
      return "none";
    case OdometryTargetKind::kPreviousFrame:
      return "previous_frame";
    case OdometryTargetKind::kKeyframe:
      return "keyframe";
    case OdometryTargetKind::kModel:
      return "model";
  }
  return "unknown";
}

bool DepthOdometryOptions::Check(std::string* why) const {
  auto fail = [why](const std::string& message) {
    if (why != nullptr) *why = message;
    return false;
  };
  if (!depth.Check(why)) return false;
  if (!icp.Check(why)) return false;
  if (!(keyframe_max_translation > 0.0)) return fail("keyframe_max_translation must be > 0");
  if (!(keyframe_max_rotation_deg > 0.0)) return fail("keyframe_max_rotation_deg must be > 0");
  if (!(keyframe_min_inlier_fraction >= 0.0 && keyframe_min_inlier_fraction <= 1.0)) {
    return fail("keyframe_min_inlier_fraction must be in [0, 1]");
  }
  if (min_inliers < 6) return fail("min_inliers must be >= 6");
  if (!(min_inlier_fraction >= 0.0 && min_inlier_fraction <= 1.0)) {
    return fail("min_inlier_fraction must be in [0, 1]");
  }
  if (!(min_hessian_condition >= 0.0)) return fail("min_hessian_condition must be >= 0");
  if (!(max_speed > 0.0) || !(max_angular_speed_deg > 0.0)) return fail("speed bounds must be > 0");
  if (!(min_time_step > 0.0 && default_time_step > 0.0 && max_time_step >= min_time_step)) {
    return fail("time steps must be positive, max_time_step >= min_time_step");
  }
  return true;
}

std::string OdometryResult::BriefReport() const {
  return absl::StrFormat("frame %d t=%.3f target=%s it=%d inliers=%d (%.0f%%) rmse=%.2fmm%s%s %.1fms", frame_index,
                         timestamp, OdometryTargetKindName(target), icp.iterations, inliers, 100.0 * inlier_fraction,
                         1000.0 * rmse, fell_back ? " FELL BACK: " : "", failure_reason, 1000.0 * seconds);
}

DepthOdometry::DepthOdometry(const RgbdCalibration& calibration, DepthOdometryOptions options)
    : calibration_(calibration), options_(std::move(options)) {
  std::string why;
  if (!options_.Check(&why)) {
    status_ = absl::InvalidArgumentError(why);
    return;
  }
  auto preprocessor = DepthPreprocessor::Create(calibration_, options_.depth);
  if (!preprocessor.ok()) {
    status_ = preprocessor.status();
    return;
  }
  preprocessor_.emplace(std::move(*preprocessor));
  Reset();
}

void DepthOdometry::Reset() {
  frames_tracked_ = 0;
  model_pending_ = false;
  world_from_reference_ = options_.initial_world_from_camera;
  world_from_last_ = options_.initial_world_from_camera;
  last_motion_ = Rigid3d::Identity();
  last_ = &current_;
}

absl::Status DepthOdometry::SetModelTarget(const cv::Mat& vertex_map, const cv::Mat& normal_map,
                                           const PinholeCamera& camera, const Rigid3d& world_from_prediction,
                                           const cv::Mat& intensity) {
  if (!status_.ok()) return status_;
  const absl::Status status =
      BuildPyramidFromMaps(vertex_map, normal_map, intensity, camera, options_.depth.pyramid_levels,
                           options_.depth.pyramid_depth_jump, &model_);
  if (!status.ok()) return status;
  world_from_model_ = world_from_prediction;
  model_pending_ = true;
  return absl::OkStatus();
}

void DepthOdometry::UndistortedDepth(cv::Mat* depth_m) const {
  if (frames_tracked_ == 0 || last_->levels.empty()) {
    depth_m->release();
    return;
  }
  preprocessor_->UndistortDepth(last_->levels[0].depth, depth_m);
}

absl::StatusOr<DepthPreprocessor> DepthOdometry::MakePreprocessor() const {
  if (!status_.ok()) return status_;
  return DepthPreprocessor::Create(calibration_, options_.depth);
}

absl::StatusOr<OdometryResult> DepthOdometry::Track(const RgbdFrame& frame) {
  if (!status_.ok()) return status_;
  const auto start = std::chrono::steady_clock::now();
  const absl::Status processed = preprocessor_->Process(frame, &current_);
  if (!processed.ok()) return processed;
  return TrackCurrent(frame.index, frame.depth_timestamp, start);
}

absl::StatusOr<OdometryResult> DepthOdometry::TrackPreprocessed(int frame_index, double depth_timestamp,
                                                                DepthPyramid* pyramid) {
  if (!status_.ok()) return status_;
  const auto start = std::chrono::steady_clock::now();
  const PinholeCamera& camera = preprocessor_->camera();
  if (pyramid->num_levels() != options_.depth.pyramid_levels || pyramid->levels[0].vertex_map.cols != camera.width ||
      pyramid->levels[0].vertex_map.rows != camera.height) {
    return absl::InvalidArgumentError("the pyramid was not built by this odometry's preprocessor");
  }
  std::swap(current_, *pyramid);
  return TrackCurrent(frame_index, depth_timestamp, start);
}

absl::StatusOr<OdometryResult> DepthOdometry::TrackCurrent(int frame_index, double depth_timestamp,
                                                           std::chrono::steady_clock::time_point start) {
  OdometryResult result;
  result.frame_index = frame_index;
  result.timestamp = depth_timestamp;

  if (frames_tracked_ == 0) {
    result.world_from_camera = options_.initial_world_from_camera;
    result.new_reference = true;
    world_from_last_ = result.world_from_camera;
    world_from_reference_ = result.world_from_camera;
    last_motion_ = Rigid3d::Identity();
    std::swap(reference_, current_);
    last_ = &reference_;
    model_pending_ = false;
  } else {
    double time_step = depth_timestamp - last_timestamp_;
    if (!(time_step > 0.0)) time_step = options_.default_time_step;
    time_step = std::clamp(time_step, options_.min_time_step, options_.max_time_step);

    // Motion prior: where the camera is expected to be.
    const Rigid3d prior_motion =
        options_.motion_prior == MotionPrior::kConstantVelocity ? last_motion_ : Rigid3d::Identity();
    const Rigid3d world_from_predicted = Orthonormalized(world_from_last_ * prior_motion);

    const DepthPyramid* target = &reference_;
    Rigid3d world_from_target = world_from_reference_;
    result.target = options_.target_mode == OdometryTargetMode::kKeyframe ? OdometryTargetKind::kKeyframe
                                                                          : OdometryTargetKind::kPreviousFrame;
    if (model_pending_) {
      target = &model_;
      world_from_target = world_from_model_;
      result.target = OdometryTargetKind::kModel;
      model_pending_ = false;
    }
    const Rigid3d initial_target_from_camera = world_from_target.inverse() * world_from_predicted;
    absl::StatusOr<IcpResult> icp = AlignPointToPlane(current_, *target, initial_target_from_camera, options_.icp);
    if (!icp.ok()) return icp.status();
    result.icp = *icp;
    result.inliers = icp->inliers;
    result.inlier_fraction = icp->inlier_fraction;
    result.rmse = icp->rmse;

    Rigid3d world_from_camera = Orthonormalized(world_from_target * icp->target_from_source);
    const Rigid3d motion = world_from_last_.inverse() * world_from_camera;
    // Failure check.
    if (icp->inliers < options_.min_inliers) {
      result.failure_reason = absl::StrFormat("too few inliers (%d < %d)", icp->inliers, options_.min_inliers);
    } else if (icp->inlier_fraction < options_.min_inlier_fraction) {
      result.failure_reason =
          absl::StrFormat("inlier fraction %.3f < %.3f", icp->inlier_fraction, options_.min_inlier_fraction);
    } else if (!(icp->hessian_condition >= options_.min_hessian_condition)) {
      result.failure_reason = absl::StrFormat("degenerate geometry (Hessian condition %.2e)", icp->hessian_condition);
    } else if (motion.translation().norm() > options_.max_speed * time_step) {
      result.failure_reason = absl::StrFormat("translation %.3f m in %.3f s beyond the speed bound",
                                              motion.translation().norm(), time_step);
    } else if (RotationAngleDeg(motion) > options_.max_angular_speed_deg * time_step) {
      result.failure_reason =
          absl::StrFormat("rotation %.1f deg in %.3f s beyond the bound", RotationAngleDeg(motion), time_step);
    }
    result.fell_back = !result.failure_reason.empty();
    if (result.fell_back) world_from_camera = world_from_predicted;
    result.world_from_camera = world_from_camera;
    result.previous_from_camera = Orthonormalized(world_from_last_.inverse() * world_from_camera);

    // Does this frame become the next frame's reference?
    const bool usable = current_.levels[0].CountValid() >= options_.min_inliers;
    if (options_.target_mode == OdometryTargetMode::kPreviousFrame) {
      result.new_reference = usable || !result.fell_back;
    } else {
      const Rigid3d reference_from_camera = world_from_reference_.inverse() * world_from_camera;
      const bool far = reference_from_camera.translation().norm() > options_.keyframe_max_translation ||
                       RotationAngleDeg(reference_from_camera) > options_.keyframe_max_rotation_deg;
      const bool weak = result.target == OdometryTargetKind::kKeyframe &&
                        icp->inlier_fraction < options_.keyframe_min_inlier_fraction;
      result.new_reference = usable && (far || weak || result.fell_back);
    }
    if (result.new_reference) {
      std::swap(reference_, current_);
      world_from_reference_ = world_from_camera;
      last_ = &reference_;
    } else {
      last_ = &current_;
    }
    // After a fall-back the motion is unknown: the next prior starts from this pose without
    // extrapolating, since re-applying a rejected frame's velocity frame after frame walks the
    // camera away (measured on fr1/rpy: a run of fall-backs drifting 6 cm a frame).
    last_motion_ = result.fell_back ? Rigid3d::Identity() : result.previous_from_camera;
    world_from_last_ = world_from_camera;
  }
  last_timestamp_ = depth_timestamp;
  ++frames_tracked_;
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return result;
}

}  // namespace rgbd
