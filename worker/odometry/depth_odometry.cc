#include "worker/odometry/depth_odometry.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include "absl/strings/str_format.h"
#include "worker/estimators/ransac.h"
#include "worker/estimators/similarity_transform.h"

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
  if (feature_seed_max_features < 50 || feature_seed_max_features > 20000) {
    return fail("feature_seed_max_features must be in [50, 20000]");
  }
  if (!(feature_seed_max_error > 0.0)) return fail("feature_seed_max_error must be > 0");
  if (feature_seed_min_inliers < 3) return fail("feature_seed_min_inliers must be >= 3");
  if (!(feature_seed_min_inlier_fraction >= 0.0 && feature_seed_min_inlier_fraction <= 1.0)) {
    return fail("feature_seed_min_inlier_fraction must be in [0, 1]");
  }
  return true;
}

std::string OdometryResult::BriefReport() const {
  return absl::StrFormat("frame %d t=%.3f target=%s it=%d inliers=%d (%.0f%%) rmse=%.2fmm%s%s %.1fms", frame_index,
                         timestamp, OdometryTargetKindName(target), icp.iterations, inliers, 100.0 * inlier_fraction,
                         1000.0 * rmse, fell_back ? " FELL BACK: " : "", failure_reason, 1000.0 * seconds) +
         (seed_inliers > 0
              ? absl::StrFormat(" (feature seed of %d inliers %s)", seed_inliers, feature_seeded ? "used" : "not used")
              : "");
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
  reference_features_.reset();
}

DepthOdometry::DepthFeatures DepthOdometry::ExtractDepthFeatures(const DepthLevel& level) const {
  DepthFeatures features;
  if (!level.has_intensity()) return features;
  cv::Mat grey, mask;
  level.intensity.convertTo(grey, CV_8U, 255.0);
  cv::compare(level.depth, 0.0f, mask, cv::CMP_GT);
  std::vector<cv::KeyPoint> keypoints;
  cv::Mat descriptors;
  cv::ORB::create(options_.feature_seed_max_features)->detectAndCompute(grey, mask, keypoints, descriptors);
  for (size_t i = 0; i < keypoints.size(); ++i) {
    const cv::Point2f& pt = keypoints[i].pt;
    const int u = std::clamp(static_cast<int>(std::lround(pt.x)), 0, level.depth.cols - 1);
    const int v = std::clamp(static_cast<int>(std::lround(pt.y)), 0, level.depth.rows - 1);
    const float z = level.depth.at<float>(v, u);
    if (!(z > 0.0f)) continue;
    features.points.push_back(level.camera.Unproject({pt.x, pt.y}, z));
    features.descriptors.push_back(descriptors.row(static_cast<int>(i)));
  }
  return features;
}

int DepthOdometry::FeatureMatches::Agreeing(const Rigid3d& reference_from_current, double max_error) const {
  int agreeing = 0;
  for (size_t i = 0; i < current.size(); ++i) {
    agreeing += (reference_from_current * current[i] - reference[i]).norm() < max_error ? 1 : 0;
  }
  return agreeing;
}

std::optional<Rigid3d> DepthOdometry::FeatureSeed(int* inliers, FeatureMatches* matches) {
  *inliers = 0;
  if (!options_.feature_seed || reference_.levels.empty() || current_.levels.empty()) return std::nullopt;
  if (!reference_features_) reference_features_ = ExtractDepthFeatures(reference_.levels[0]);
  const DepthFeatures current = ExtractDepthFeatures(current_.levels[0]);
  if (current.points.size() < 3 || reference_features_->points.size() < 3) return std::nullopt;
  std::vector<cv::DMatch> descriptor_matches;
  cv::BFMatcher(cv::NORM_HAMMING, /*crossCheck=*/true)
      .match(current.descriptors, reference_features_->descriptors, descriptor_matches);
  std::vector<Eigen::Vector3d>& source = matches->current;
  std::vector<Eigen::Vector3d>& target = matches->reference;
  for (const cv::DMatch& m : descriptor_matches) {
    source.push_back(current.points[m.queryIdx]);
    target.push_back(reference_features_->points[m.trainIdx]);
  }
  RansacOptions ransac_options;
  ransac_options.max_error = options_.feature_seed_max_error;
  ransac_options.max_num_trials = 500;
  const auto report = RANSAC<RigidTransformEstimator>(ransac_options).Estimate(source, target);
  if (!report.success || report.num_inliers < options_.feature_seed_min_inliers) return std::nullopt;
  std::vector<Eigen::Vector3d> inlier_source, inlier_target;
  for (size_t i = 0; i < source.size(); ++i) {
    if (!report.inlier_mask[i]) continue;
    inlier_source.push_back(source[i]);
    inlier_target.push_back(target[i]);
  }
  Rigid3d reference_from_current = report.model;
  EstimateRigid3d(inlier_source, inlier_target, &reference_from_current);  // the refit (keeps the model on failure)
  *inliers = report.num_inliers;
  return reference_from_current;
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
    reference_features_.reset();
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
    // The alignment from an initial pose, and why it is rejected (empty: accepted).
    auto align = [&](const Rigid3d& world_from_initial, double min_inlier_fraction, IcpResult* icp,
                     Rigid3d* world_from_camera) -> absl::StatusOr<std::string> {
      absl::StatusOr<IcpResult> aligned =
          AlignPointToPlane(current_, *target, world_from_target.inverse() * world_from_initial, options_.icp);
      if (!aligned.ok()) return aligned.status();
      *icp = *aligned;
      *world_from_camera = Orthonormalized(world_from_target * icp->target_from_source);
      const Rigid3d motion = world_from_last_.inverse() * *world_from_camera;
      if (icp->inliers < options_.min_inliers) {
        return absl::StrFormat("too few inliers (%d < %d)", icp->inliers, options_.min_inliers);
      } else if (icp->inlier_fraction < min_inlier_fraction) {
        return absl::StrFormat("inlier fraction %.3f < %.3f", icp->inlier_fraction, min_inlier_fraction);
      } else if (!(icp->hessian_condition >= options_.min_hessian_condition)) {
        return absl::StrFormat("degenerate geometry (Hessian condition %.2e)", icp->hessian_condition);
      } else if (motion.translation().norm() > options_.max_speed * time_step) {
        return absl::StrFormat("translation %.3f m in %.3f s beyond the speed bound", motion.translation().norm(),
                               time_step);
      } else if (RotationAngleDeg(motion) > options_.max_angular_speed_deg * time_step) {
        return absl::StrFormat("rotation %.1f deg in %.3f s beyond the bound", RotationAngleDeg(motion), time_step);
      }
      return std::string();
    };
    IcpResult icp_result;
    Rigid3d world_from_camera;
    absl::StatusOr<std::string> failure =
        align(world_from_predicted, options_.min_inlier_fraction, &icp_result, &world_from_camera);
    if (!failure.ok()) return failure.status();
    Rigid3d fall_back_pose = world_from_predicted;
    // A weak alignment (rejected, or few inliers) may have started too far from the truth: a
    // second one from the features' pose, the better of the two kept. (Not converging within
    // the iteration budget is no sign: the pipeline's 4-5-5 iterations rarely converge, at
    // 30 Hz as at 7.5 Hz.)
    const bool weak_alignment =
        !failure->empty() || icp_result.inlier_fraction < options_.feature_seed_below_inlier_fraction ||
        RotationAngleDeg(world_from_last_.inverse() * world_from_camera) > options_.feature_seed_above_rotation_deg;
    int seed_inliers = 0;
    FeatureMatches matches;
    const std::optional<Rigid3d> seed = weak_alignment ? FeatureSeed(&seed_inliers, &matches) : std::nullopt;
    if (seed) {
      const Rigid3d world_from_seed = Orthonormalized(world_from_reference_ * *seed);
      result.seed_inliers = seed_inliers;
      if (options_.feature_seed_keep_on_failure) fall_back_pose = world_from_seed;
      IcpResult seeded_icp;
      Rigid3d world_from_seeded;
      absl::StatusOr<std::string> seeded_failure =
          align(world_from_seed, options_.feature_seed_min_inlier_fraction, &seeded_icp, &world_from_seeded);
      if (!seeded_failure.ok()) return seeded_failure.status();
      // Which alignment the features agree with more: the ICP's own inlier counts cannot tell, a
      // wrong minimum can hold many points within the gates.
      auto agreeing = [&](const Rigid3d& world_from) {
        return matches.Agreeing(world_from_reference_.inverse() * world_from, options_.feature_seed_max_error);
      };
      if (seeded_failure->empty() && (!failure->empty() || agreeing(world_from_seeded) > agreeing(world_from_camera))) {
        icp_result = seeded_icp;
        world_from_camera = world_from_seeded;
        failure = std::string();
        result.feature_seeded = true;
      } else if (!failure->empty()) {  // both alignments rejected
        result.feature_seeded = options_.feature_seed_keep_on_failure;
        *failure += "; from the feature seed: " + *seeded_failure +
                    (options_.feature_seed_keep_on_failure ? " (the seed's pose kept)" : "");
      }
    }
    const IcpResult* icp = &icp_result;
    result.icp = icp_result;
    result.inliers = icp->inliers;
    result.inlier_fraction = icp->inlier_fraction;
    result.rmse = icp->rmse;
    result.failure_reason = *failure;
    result.fell_back = !result.failure_reason.empty();
    if (result.fell_back) world_from_camera = fall_back_pose;
    result.world_from_camera = world_from_camera;
    result.previous_from_camera = Orthonormalized(world_from_last_.inverse() * world_from_camera);

    // Does this frame become the next frame's reference? With feature seeding, a frame whose pose
    // is the motion prior's guess does not: the next seeds are relative to the reference's pose,
    // so it must be a measured one (an alignment, or a feature seed kept as the fall-back).
    const bool usable = current_.levels[0].CountValid() >= options_.min_inliers;
    result.feature_seed_available = options_.feature_seed && current_.levels[0].has_intensity();
    const bool measured = !result.fell_back || result.feature_seeded || !result.feature_seed_available;
    if (options_.target_mode == OdometryTargetMode::kPreviousFrame) {
      result.new_reference = (usable || !result.fell_back) && measured;
    } else {
      const Rigid3d reference_from_camera = world_from_reference_.inverse() * world_from_camera;
      const bool far = reference_from_camera.translation().norm() > options_.keyframe_max_translation ||
                       RotationAngleDeg(reference_from_camera) > options_.keyframe_max_rotation_deg;
      const bool weak = result.target == OdometryTargetKind::kKeyframe &&
                        icp->inlier_fraction < options_.keyframe_min_inlier_fraction;
      result.new_reference = usable && (far || weak || result.fell_back) && measured;
    }
    if (result.new_reference) {
      std::swap(reference_, current_);
      world_from_reference_ = world_from_camera;
      last_ = &reference_;
      reference_features_.reset();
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
