// From the RGB model to the depth model's frame (Tang et al. 2016, §3.4.3 control points, then
// Algorithms 2-3 and eq. 18-19 of worker/registration): the lead's single call after the front end.
//
// Control points (issue 8, "control points as the paper picks them"): every SfM point P_C (sfm frame)
// is paired with a depth-derived point P_D in the depth world (the frame of the initial poses):
//  - kTrackDepthMean: the track's point_in_world when Algorithm 1 computed it from depth
//    (Track::point_from_depth: the robust mean of the track's depth points, eq. 9-10);
//  - kBestDepthFrame: the paper's literal choice: the key frame whose observations of SfM points
//    have depth most often ("the registered depth frame with the greatest number of corresponding
//    points"), and each SfM point's depth point in that frame (TrackObservation::point_in_world).
// Points without depth are discarded. A seeded share `check_fraction` of the pairs is held out as
// check points (not used by the registration); only check points whose depth in their key frame
// (the closest observing registered key frame for kTrackDepthMean) is within max_check_depth_m are
// kept, as the paper evaluates (3 m).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "common/geometry/rigid3.h"
#include "worker/features/front_end.h"
#include "worker/registration/registration.h"
#include "worker/sfm/incremental_sfm.h"

namespace rgbd {

enum class DepthPointSource { kTrackDepthMean, kBestDepthFrame };

struct ControlPointOptions {
  DepthPointSource source = DepthPointSource::kTrackDepthMean;
  double check_fraction = 0.2;     // share of the pairs held out as check points, [0, 1)
  double max_check_depth_m = 3.0;  // check points only with depth within this (paper: 3 m)
  uint64_t random_seed = 7;        // the control / check split
  // Only SfM points whose largest ray angle between two registered views reaches this become control
  // or check points (0: all). A point's depth error grows as 1 / angle; on fr1/rpy (docs/rgb_side.md)
  // points at 2-4 deg are 5-15 cm off their depth points, at >= 4 deg 2-4 cm: the registration and
  // its check should not be dominated by points the images cannot place.
  double min_ray_angle_deg = 4.0;
  // K-fold cross-validation (num_folds >= 2; 0 = off): the pairs, in their seeded random order, are
  // dealt into num_folds folds and fold `fold` is held out as the check points (check_fraction is
  // then unused). Over all folds every pair is a check point exactly once.
  int num_folds = 0;
  int fold = 0;

  bool Check(std::string* why) const;
};

struct ControlPoints {
  std::vector<Eigen::Vector3d> control_sfm;    // P_C of the control points, sfm frame
  std::vector<Eigen::Vector3d> control_depth;  // P_D, depth world, metres
  std::vector<int> control_tracks;             // track index of each control point
  std::vector<Eigen::Vector3d> check_sfm;
  std::vector<Eigen::Vector3d> check_depth;
  std::vector<int> check_tracks;
  int depth_frame = -1;            // kBestDepthFrame: the frame id used
  int num_sfm_points = 0;          // SfM points considered
  int num_without_depth = 0;       // discarded: no depth point
  int num_check_beyond_depth = 0;  // held out but beyond max_check_depth_m (neither used nor checked)
  int num_small_angle = 0;         // discarded: ray angle below min_ray_angle_deg
};

// Pairs the SfM points of `sfm` (track indices into `tracks`, the tracks the SfM ran on) with depth
// points. `world_from_camera[frame]` are the initial poses (depth world), used for the check depth.
absl::StatusOr<ControlPoints> SelectControlPoints(const SfmResult& sfm, const std::vector<Track>& tracks,
                                                  const std::vector<Rigid3d>& world_from_camera,
                                                  const ControlPointOptions& options);

// Kinect-class depth noise, sigma_z = 1.425e-3 z^2 (metres; Khoshelham and Elberink 2012), the
// sensor model behind the paper's "only depth within 3 m" check-point selection.
inline constexpr double kKinectDepthSigmaPerSquareMetre = 1.425e-3;

// The covariance (sfm units squared) of an SfM point's position from its image observations alone,
// the cameras held fixed: (sum_k J_k^T J_k)^-1 sigma_px^2 over its registered views, J_k the
// Jacobian of the ideal projection (pixels) with respect to the point. It grows as the ray angle
// shrinks (the depth along the rays is ill-conditioned). Infinite entries when fewer than 2 views or
// the views are parallel.
Eigen::Matrix3d SfmPointCovariance(const SfmResult& sfm, const SfmPoint& point, const PinholeCamera& camera,
                                   double sigma_px);

// Which SfM produced the RGB model.
enum class SfmPath {
  kIncremental,  // RunIncrementalSfm (five-point initial pair, PnP, BA): images only
  kSeeded,       // RunSeededSfm: key-frame poses seeded by the initial poses, then triangulation + BA
};
const char* ToString(SfmPath path);

// How RunSfmAndRegister picks the RGB model.
enum class SfmPathChoice {
  // The incremental SfM; the seeded one replaces it when it fails or registers fewer than
  // min_registered_share of the key frames; otherwise BOTH are registered into the depth model and
  // the one whose control points agree with the depth points best (largest share of Algorithm 3
  // inliers) is kept. Registering a share of the key frames says nothing of the model's metric
  // quality: on fr1/rpy with key-frame matching the incremental SfM registers 18 of 21 key frames
  // from ~1 deg median parallax, and its points are metres off (16 of 792 rigid inliers).
  kBestRegistration,
  kIncrementalFirst,  // the incremental SfM unless it fails or registers < min_registered_share
  kSeededOnly,        // the seeded SfM alone (the incremental one is not run)
};
const char* ToString(SfmPathChoice choice);

struct SfmRegistrationOptions {
  SfmPathChoice path_choice = SfmPathChoice::kBestRegistration;
  SfmOptions sfm;
  int min_track_views = 2;  // KeyFrameTracks(min_track_views) is the SfM's input
  // Fallback: when the incremental SfM fails or registers fewer than this share of the key frames,
  // the seeded SfM (RunSeededSfm on SeedPosesInSfmFrame of the initial poses) is run instead.
  // 0 never falls back (unless the incremental SfM fails outright and seeded_fallback is on).
  double min_registered_share = 0.6;
  bool seeded_fallback = true;  // false: the incremental result is final, whatever it registered
  SeededSfmOptions seeded;
  // > 0: the seeded adjustment refines the poses (seeded.bundle_adjustment.refine_poses) with a prior
  // on every camera centre at its seed, of this standard deviation in metres (converted to sfm
  // units by the seed normaliser; it overrides seeded.bundle_adjustment.centre_prior_sigma). The
  // images then fix the rotations, which the initial poses get wrong by 0.2-0.7 deg on fr1/rpy
  // (2-6 px, as much as a 4 deg ray angle's parallax error budget), while the centres, which the
  // small baselines cannot fix from the images (bas-relief: the model collapsed without a prior),
  // stay within about this of the depth poses. 0: seeded.bundle_adjustment as given.
  double seeded_centre_prior_m = 0.002;
  // The seeded SfM's cameras: the key frames only (the paper's SfM), or every frame with an initial
  // pose. With all frames the same points (tracks with >= min_track_views key-frame views) are
  // triangulated and adjusted from all their observations, not only the key frames' (on fr1/rpy
  // 2-4 key-frame views against ~10-30 frames): the ray angle stays, the noise falls.
  bool seeded_all_frames = false;
  ControlPointOptions control_points;
  RegistrationOptions registration;
  // Cross-validated check points (>= 2; 0 = off): the chosen model is registered once more per
  // fold of a cross_validation_folds-fold split of its control / check pairs, each fold's pairs
  // checked against the registration of the others, and the discrepancies pooled. The paper's one
  // held-out share (control_points.check_fraction) gives 15-30 check points on fr1/rpy, whose RMSE
  // moves by 2 cm between splits (docs/rgb_side.md); the pooled figure uses every eligible point.
  int cross_validation_folds = 5;
  // With kBestRegistration and the fallback on, both models are built whatever the incremental one
  // gives: the seeded one then runs on a second thread beside it (each bundle adjustment is
  // single-threaded). false: one after the other, on the caller's thread. The result is the same.
  bool parallel_paths = true;

  bool Check(std::string* why) const;
};

struct SfmRegistrationResult {
  bool success = false;                      // SfM and registration both succeeded
  std::string message;                       // why not, when !success
  SfmPath sfm_path = SfmPath::kIncremental;  // which SfM produced `sfm`
  int incremental_registered_images = 0;     // what the incremental SfM registered (both paths)
  std::string incremental_report;            // its BriefReport (both paths)
  // kBestRegistration with both models registered: the Algorithm 3 inlier share of each (-1: not
  // registered).
  double incremental_inlier_share = -1.0;
  double seeded_inlier_share = -1.0;
  double seed_mean_distance_m = 0.0;  // kSeeded: the seed normaliser (the true scale, m per unit)
  SfmResult sfm;
  ControlPoints control_points;
  RegistrationReport registration;              // scale, rotation, translation (depthworld_from_sfm)
  std::vector<int> key_frames;                  // registered key frames (frame ids), as sfm.registered_frames
  std::vector<Rigid3d> depthworld_from_camera;  // eq. 19, colour camera of each registered key frame
  CheckPointReport check_points;                // per-axis RMSE and count
  // The check points whose RGB side is as precise as the paper's worst admitted depth: predicted
  // SfM position sigma (SfmPointCovariance with the model's reprojection RMSE, scaled to metres by the
  // registration, largest axis) <= the Kinect depth sigma 1.425e-3 z^2 at z = max_check_depth_m
  // (1.28 cm at 3 m). The paper's 3 m limit bounds the depth side's noise; this applies the same
  // bound to the image side, chosen before looking at any residual. Empty when none qualifies.
  CheckPointReport precise_check_points;
  double precise_check_sigma_m = 0.0;  // the bound used
  // options.cross_validation_folds >= 2: the check points of all folds pooled (per-axis RMSE, mean,
  // 3D RMSE and max over them), and how many folds registered (a fold that fails adds nothing).
  CheckPointReport cross_validated_check_points;
  int cross_validation_folds_registered = 0;
  double seconds = 0.0;

  std::string BriefReport() const;
};

// Runs the SfM on front_end.KeyFrameTracks(), selects control and check points, registers the
// model into the depth world (RegisterSfmToDepth) and transfers the key frames' colour cameras
// (DepthworldFromCameras, eq. 19). `world_from_camera` holds the initial pose of every frame, of
// the COLOUR camera (the one RunRgbFrontEnd got: world_from_depth * color_from_depth^-1).
// Which SfM: options.path_choice (default kBestRegistration: the incremental one, replaced by the
// seeded one when it fails or registers fewer than min_registered_share of the key frames, and
// otherwise compared with the seeded one by the share of Algorithm 3 inliers among the control
// points). With the seeded SfM (sfm_path = kSeeded) the model
// is then the initial poses normalised to an SfM frame of their own (first key frame at the origin,
// mean distance 1) and refined by the images' bundle adjustment, and the registration recovers the
// similarity between that frame and the depth world. SfM or registration failures are reported in the result (success =
// false, message); bad options or a pose count smaller than the key frames need are errors.
// When the front end re-timed the poses (front_end.poses_retimed: the input poses were taken at the
// depth images' instants, RgbFrontEndOptions::pose_time), its front_end.world_from_camera (colour
// camera at the colour timestamps) replace `world_from_camera`, which must then have the same size.
absl::StatusOr<SfmRegistrationResult> RunSfmAndRegister(const RgbFrontEndResult& front_end,
                                                        const std::vector<Rigid3d>& world_from_camera,
                                                        const SfmRegistrationOptions& options = {});

}  // namespace rgbd
