// Depth odometry: the initial camera pose of every frame (Tang et al. 2016, §3.4.2, first
// paragraph), by coarse-to-fine point-to-plane ICP (icp.h) of each new frame against a target.
//
// Targets, per Track() call:
//  - a model prediction, when SetModelTarget() was called since the last Track(): vertex/normal
//    maps ray-cast from the fused TSDF (worker/fusion TsdfVolume::Raycast) at a known pose, i.e.
//    KinectFusion-style frame-to-model tracking (Newcombe et al. 2011);
//  - otherwise the previous frame (OdometryTargetMode::kPreviousFrame) or the current key frame
//    (kKeyframe: the reference is replaced when the camera moved more than the key-frame
//    thresholds from it, or when too few of its points still match).
//
// Motion prior: the ICP starts from the previous pose (kIdentity) or from the previous pose moved
// by the last inter-frame motion (kConstantVelocity).
//
// Failure check: a frame whose alignment has too few inliers, a near-singular Hessian (a plane, a
// corridor, an empty image) or a motion beyond a physical bound (speed limits times the frames'
// time step) keeps the motion prior's pose instead (OdometryResult::fell_back), so a bad frame
// never corrupts the trajectory or the map with a wild pose.
//
// Feature seeding (issue 25, item 5: phones, `--every N`, fast hand-held motion): when the
// alignment from the motion prior fails, the frame's ORB features (on its intensity image, i.e.
// colour registered to depth) are matched against the current key frame's, each match backed by
// both depths, and a RANSAC rigid transform of the 3D-3D matches seeds a second alignment. The
// prior of a constant-velocity model is poor exactly when the camera accelerates or frames are
// sparse; the features do not depend on it. When the second alignment fails too, a seed with
// enough inliers is the better fall-back pose than the prior (OdometryResult::feature_seeded).
//
// Poses: world_from_camera of the depth camera; the world is the first frame's camera
// (options.initial_world_from_camera, identity by default).
//
// Thread safety: none; one instance per sequence. Per-frame work reuses the instance's buffers.
#pragma once

#include <chrono>
#include <opencv2/core.hpp>
#include <optional>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "common/dataset/frame.h"
#include "common/geometry/camera.h"
#include "common/geometry/rigid3.h"
#include "worker/depth/depth_preprocessing.h"
#include "worker/odometry/icp.h"

namespace rgbd {

enum class OdometryTargetMode {
  kPreviousFrame,  // frame-to-frame
  kKeyframe,       // frame-to-key-frame
};

enum class MotionPrior {
  kIdentity,          // start from the previous pose
  kConstantVelocity,  // start from the previous pose times the last inter-frame motion
};

// Which target a frame was aligned to.
enum class OdometryTargetKind { kNone, kPreviousFrame, kKeyframe, kModel };
const char* OdometryTargetKindName(OdometryTargetKind kind);

struct DepthOdometryOptions {
  DepthPreprocessOptions depth;  // depth range, smoothing, pyramid
  IcpOptions icp;                // the aligner's options
  // Target when no model prediction is supplied (docs/odometry.md: key frames beat frame-to-frame).
  OdometryTargetMode target_mode = OdometryTargetMode::kKeyframe;
  MotionPrior motion_prior = MotionPrior::kConstantVelocity;
  Rigid3d initial_world_from_camera = Rigid3d::Identity();  // the first frame's pose

  // Key frames (kKeyframe): a new reference when the camera moved more than this from it ...
  double keyframe_max_translation = 0.10;   // metres
  double keyframe_max_rotation_deg = 10.0;  // degrees
  // ... or when fewer than this share of the frame's points matched the key frame.
  double keyframe_min_inlier_fraction = 0.6;

  // Failure check.
  int min_inliers = 800;                 // correspondences on the finest level
  double min_inlier_fraction = 0.15;     // inliers / valid source points
  double min_hessian_condition = 1e-5;   // smallest / largest Hessian eigenvalue
  double max_speed = 3.0;                // metres per second (hand-held camera bound)
  double max_angular_speed_deg = 360.0;  // degrees per second
  // Time step assumed when the timestamps do not give a positive one (seconds); the step used is
  // clamped to [min_time_step, max_time_step].
  double default_time_step = 1.0 / 30.0;
  double min_time_step = 1.0 / 60.0;
  double max_time_step = 1.0;

  // Feature seeding (see the file comment). Needs the intensity image (DepthPreprocessOptions::
  // compute_intensity); off otherwise.
  bool feature_seed = true;
  int feature_seed_max_features = 1500;  // ORB features per image
  // RANSAC inlier distance of a 3D-3D match (metres): the Kinect's depth noise 1.43e-3 z^2 is
  // 2.3 cm at 4 m, a key point's half-pixel 2 mm at 2 m.
  double feature_seed_max_error = 0.03;
  int feature_seed_min_inliers = 25;  // a seed needs this many RANSAC inliers
  // A seed is tried when the alignment from the prior failed or kept fewer than this share of
  // the frame's points.
  double feature_seed_below_inlier_fraction = 0.3;
  // ... or when the alignment turned the camera by more than this since the last frame (degrees):
  // a large turn is where ICP converges to a wrong minimum that passes every gate.
  double feature_seed_above_rotation_deg = 8.0;
  // When both alignments fail: the seed's pose (true) or the prior's (false) is kept.
  bool feature_seed_keep_on_failure = true;
  // The inlier-fraction gate (min_inlier_fraction) for the alignment from the feature seed. The
  // gate guards against a wrong minimum; from a seed that the features vouch for, and with every
  // other gate (min_inliers, the Hessian's condition, the speed bounds) as before, a lower share
  // is accepted. In fast turns the frame overlaps the model's raycast, which holds only what was
  // fused, less: on fr1/rpy at --every 4 the seeded alignments of frames 11-15 kept 10.5-12.6 %
  // of their points, fell back at 15 %, and the kept seeds were 4-17 cm off per step.
  double feature_seed_min_inlier_fraction = 0.10;

  bool Check(std::string* why) const;
};

struct OdometryResult {
  int frame_index = 0;
  double timestamp = 0.0;                                 // the frame's depth timestamp, seconds
  Rigid3d world_from_camera = Rigid3d::Identity();        // the frame's pose (after any fall-back)
  Rigid3d previous_from_camera = Rigid3d::Identity();     // motion since the previous frame
  OdometryTargetKind target = OdometryTargetKind::kNone;  // what it was aligned to
  IcpResult icp;                                          // the alignment's statistics (default for the first frame)
  int inliers = 0;                                        // = icp.inliers
  double inlier_fraction = 0.0;                           // = icp.inlier_fraction
  double rmse = 0.0;                                      // = icp.rmse, metres
  bool fell_back = false;      // the alignment was rejected; the motion prior's pose was kept
  std::string failure_reason;  // why it fell back (empty otherwise)
  bool new_reference = false;  // the frame became the next frame's reference (key frame)
  // The alignment from the motion prior failed and the features' pose seeded the one kept (or,
  // with fell_back, was kept itself); seed_inliers: its RANSAC inliers (0 = no seed tried or found).
  bool feature_seeded = false;
  int seed_inliers = 0;
  // Seeding was possible for this frame (on, and the frame has an intensity image): the caller's
  // rule for fusing a fell-back frame follows it (docs/odometry.md).
  bool feature_seed_available = false;
  double seconds = 0.0;        // wall time of Track()
  std::string BriefReport() const;
};

class DepthOdometry {
 public:
  // Invalid options or calibration make every Track() fail with the reason (status()).
  DepthOdometry(const RgbdCalibration& calibration, DepthOdometryOptions options);

  // OK when the options and calibration were accepted.
  const absl::Status& status() const { return status_; }
  const DepthOdometryOptions& options() const { return options_; }

  // Tracks one frame. Fails only on bad input (no depth, wrong size or type) or bad options; a frame
  // that cannot be aligned returns a result with fell_back set.
  absl::StatusOr<OdometryResult> Track(const RgbdFrame& frame);

  // Tracks a frame whose pyramid was built already, by a DepthPreprocessor from MakePreprocessor()
  // (typically on another thread, so that preprocessing overlaps the previous frame's ICP). The
  // pyramid is swapped into the odometry: on return *pyramid holds a spent buffer to refill, so
  // nothing is allocated per frame. Same results as Track() on the same frame.
  absl::StatusOr<OdometryResult> TrackPreprocessed(int frame_index, double depth_timestamp, DepthPyramid* pyramid);

  // A preprocessor with this odometry's calibration and depth options (an independent instance
  // with its own scratch buffers, for another thread). Fails when status() is not OK.
  absl::StatusOr<DepthPreprocessor> MakePreprocessor() const;

  // Sets the target of the next Track() to a model prediction: vertex and normal maps (CV_32FC3,
  // camera frame of the prediction, NaN = no surface) on `camera`'s pixel grid (usually the depth
  // camera without distortion, as TsdfVolume::Raycast renders), predicted from
  // world_from_prediction (usually the last tracked pose). `intensity` (CV_32FC1 in [0, 1]) is
  // optional and enables the photometric term against the model.
  absl::Status SetModelTarget(const cv::Mat& vertex_map, const cv::Mat& normal_map, const PinholeCamera& camera,
                              const Rigid3d& world_from_prediction, const cv::Mat& intensity = cv::Mat());

  // The last tracked frame's depth in metres on the undistorted pinhole grid of
  // undistorted_camera() (0 = invalid), for TsdfVolume::Integrate. Empty before the first frame.
  void UndistortedDepth(cv::Mat* depth_m) const;
  PinholeCamera undistorted_camera() const { return calibration_.depth.WithoutDistortion(); }
  // The last tracked frame's pyramid (level 0: raw grid, metres, vertex and normal maps).
  const DepthPyramid& last_pyramid() const { return *last_; }

  // The pose of the last tracked frame, and the number of frames tracked.
  const Rigid3d& world_from_camera() const { return world_from_last_; }
  int frames_tracked() const { return frames_tracked_; }

  // Forgets all frames (the next frame starts a new trajectory at initial_world_from_camera).
  void Reset();

 private:
  // Aligns current_ (the new frame's pyramid) to the target; the body of Track().
  absl::StatusOr<OdometryResult> TrackCurrent(int frame_index, double depth_timestamp,
                                              std::chrono::steady_clock::time_point start);

  // Features of a pyramid's finest level where depth is valid: ORB descriptors and the key points
  // back-projected with the level's camera (metres, camera frame).
  struct DepthFeatures {
    cv::Mat descriptors;
    std::vector<Eigen::Vector3d> points;
  };
  DepthFeatures ExtractDepthFeatures(const DepthLevel& level) const;
  // The frame's features matched with the reference's: 3D points in the current and the
  // reference camera.
  struct FeatureMatches {
    std::vector<Eigen::Vector3d> current, reference;
    // Matches that a candidate reference_from_current maps within feature_seed_max_error.
    int Agreeing(const Rigid3d& reference_from_current, double max_error) const;
  };
  // reference_from_current by RANSAC over matched features; nullopt without enough inliers.
  std::optional<Rigid3d> FeatureSeed(int* inliers, FeatureMatches* matches);

  RgbdCalibration calibration_;
  DepthOdometryOptions options_;
  absl::Status status_;
  std::optional<DepthPreprocessor> preprocessor_;

  // Two buffers, swapped so that nothing is copied per frame: the reference (previous frame or
  // key frame) and the frame being tracked.
  DepthPyramid reference_, current_;
  const DepthPyramid* last_ = &current_;
  DepthPyramid model_;
  bool model_pending_ = false;
  Rigid3d world_from_model_ = Rigid3d::Identity();

  int frames_tracked_ = 0;
  double last_timestamp_ = 0.0;
  Rigid3d world_from_reference_ = Rigid3d::Identity();
  Rigid3d world_from_last_ = Rigid3d::Identity();
  Rigid3d last_motion_ = Rigid3d::Identity();  // previous_from_camera of the last frame
  // The reference's features, extracted the first time a seed needs them.
  std::optional<DepthFeatures> reference_features_;
};

}  // namespace rgbd
