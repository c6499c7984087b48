// Incremental structure from motion over the key frames (Tang et al. 2016, §3.3.2): the RGB model,
// key-frame poses and sparse points up to scale, from Algorithm 1's tracks.
//
//  1. Initial pair: key-frame pairs sharing >= relative_pose.min_num_points tracks, tried in order
//     of shared tracks (most first, at most max_initial_pairs); the first whose five-point relative
//     pose (two_view.h) succeeds, i.e. has enough inliers AND enough parallax, is taken. Its first
//     frame is the sfm frame's origin (sfm_from_camera = identity) and its baseline is 1.
//  2. Incremental registration: repeatedly the unregistered key frame seeing most triangulated
//     points is registered by PnP + RANSAC (cv::solvePnPRansac) on those 2D-3D correspondences,
//     refined by Levenberg-Marquardt (RefinePose), then the tracks it completes are triangulated
//     (space intersection over all registered views, with the reprojection and angle gates), and a
//     bundle adjustment over all registered poses and points follows (gauge: the initial pair's
//     first camera fixed, the second's baseline kept at 1). Observations whose reprojection error
//     then exceeds triangulation.max_reprojection_error_px are dropped, and points left with fewer
//     than 2 observations are removed.
//  3. A key frame that cannot be registered (too few 2D-3D matches, collinear 3D points, too few
//     PnP inliers) is listed in unregistered_frames.
//
// Input tracks carry undistorted pixels of `camera` per frame id (RgbFrontEndResult::
// KeyFrameTracks()); only observations in `frames` are used. Degenerate data (pure rotation, too
// few points, all points on a line) gives success = false with `status` saying why, never an error;
// bad options give InvalidArgument.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "common/geometry/camera.h"
#include "common/geometry/rigid3.h"
#include "worker/features/false_match_rejection.h"
#include "worker/sfm/bundle_adjustment.h"
#include "worker/sfm/two_view.h"

namespace rgbd {

struct SfmOptions {
  RelativePoseOptions relative_pose;   // initial pair (includes its triangulation gates)
  TriangulationOptions triangulation;  // space intersection of further tracks, observation filter
  BundleAdjustmentOptions bundle_adjustment;
  int max_initial_pairs = 50;              // pairs tried for the initialisation, at most
  int min_pnp_points = 12;                 // 2D-3D correspondences needed to try PnP
  int min_pnp_inliers = 10;                // PnP inliers needed to register a frame
  double pnp_reprojection_error_px = 4.0;  // PnP RANSAC threshold, pixels
  int pnp_iterations = 1000;
  double pnp_confidence = 0.999;
  // A global BA (and observation filter) after a frame is registered once the registered frames have
  // grown by this factor since the last one (COLMAP's ba_global_images_ratio, 1.1 there), and at the
  // end: 1 adjusts after every frame, which is quadratic in the key frames (chess seq-01: ~100 s of
  // the registration for 62 key frames). With 1.2 a small model is still adjusted after every frame
  // (2 -> 3 -> 4 -> 5 -> 6), a large one every 20 %: ~6 frames' worth of BA per frame.
  double bundle_adjust_growth = 1.2;

  bool Check(std::string* why) const;
};

enum class SfmStatus {
  kOk,
  kTooFewFrames,           // fewer than 2 key frames with observations
  kTooFewCorrespondences,  // no key-frame pair shares relative_pose.min_num_points tracks
  kNoParallax,             // the candidate pairs failed for lack of parallax (pure rotation)
  kCollinearPoints,        // the candidate pairs' points are on a line
  kInitializationFailed,   // the candidate pairs failed otherwise (no model, too few inliers)
};
const char* ToString(SfmStatus status);

struct SfmPoint {
  int track = 0;  // index into the input tracks
  Eigen::Vector3d point_in_sfm = Eigen::Vector3d::Zero();
  std::vector<int> frames;  // frame ids of its (kept) observations
  double rmse_px = 0.0;     // reprojection RMSE over those observations
};

struct SfmResult {
  bool success = false;
  SfmStatus status = SfmStatus::kTooFewFrames;
  int initial_frame_a = -1;  // the initial pair (frame ids)
  int initial_frame_b = -1;
  RelativePoseResult initial_pair;  // its relative pose report
  int initial_pairs_tried = 0;
  std::vector<int> registered_frames;    // frame ids, in registration order
  std::vector<Rigid3d> sfm_from_camera;  // parallel to registered_frames; up to scale
  std::vector<int> unregistered_frames;  // key frames left out
  std::vector<SfmPoint> points;
  int num_registered_images = 0;
  int num_points = 0;
  int num_observations = 0;
  double reprojection_rmse_px = 0.0;  // over all kept observations
  double seconds = 0.0;

  // The pose of frame id `frame`, or nullptr when it is not registered.
  const Rigid3d* SfmFromCamera(int frame) const;
  std::string BriefReport() const;
};

// Runs the incremental SfM on `tracks` restricted to the frame ids `frames` (key frames).
absl::StatusOr<SfmResult> RunIncrementalSfm(const std::vector<Track>& tracks, const PinholeCamera& camera,
                                            const std::vector<int>& frames, const SfmOptions& options = {});

// ---------------------------------------------------------------------------------------------
// SfM seeded by the initial poses: the fallback for sequences where the incremental SfM cannot
// chain the key frames (a mostly rotating camera, e.g. TUM fr1/rpy). Algorithm 1 of the paper
// already uses the depth odometry poses as "initial camera poses"; here they also seed the RGB
// model's camera poses, which the bundle adjustment then refines from the images alone.
//
//  1. SeedPosesInSfmFrame: the key frames' colour-camera poses world_from_camera are brought into
//     an SfM frame of their own: the first key frame is the origin (sfm_from_camera = identity) and
//     the scale is normalised so that the key frames' mean centre distance from the first is 1. So
//     the RGB model is up to an unknown similarity of the depth world, as an SfM model is, and the
//     registration (Algorithms 2-3) has the whole similarity to recover:
//       sfm_from_camera_k = S (world_from_first^-1 world_from_camera_k),  S = scaling by 1 / mean_k |c_k - c_0|.
//  2. RunSeededSfm: every track seen in >= 2 of those key frames is triangulated
//     (TriangulateMultiView, with options.triangulation's gates), then the bundle adjustment over
//     all poses and points (reprojection only, Huber; gauge: the first key frame fixed, the scale
//     fixed by options.scale_gauge; with bundle_adjustment.refine_poses = false, the default, the
//     poses are held and only the points are adjusted), observations over the reprojection gate and points left with
//     < 2 observations are dropped, the remaining tracks are re-triangulated, and the adjustment
//     and filter are re-run (options.rounds times in all). Key frames with fewer than
//     min_observations_per_frame kept observations are left out (unregistered_frames) and their
//     observations dropped before the next round.
// Result fields as RunIncrementalSfm's; initial_frame_a is the first key frame, initial_frame_b
// the scale-gauge frame; initial_pair is left empty (no relative pose is estimated).

enum class SeededScaleGauge {
  kFarthestFromFirst,  // the key frame farthest from the first keeps its distance to it (its
                       // translation on its sphere); the best-conditioned choice
  kNone,               // no scale gauge: the scale is free (only the Levenberg-Marquardt damping holds it)
};

// Defaults chosen by measurement on TUM fr1/rpy (docs/rgb_side.md): the pose-refining adjustment
// (bundle_adjustment.refine_poses = true, the paper's BA over poses and points) is unstable on such
// low-parallax, mostly two-view key-frame tracks (the model's scale drifted by a factor 40 and the
// registration then found 4-22 rigid inliers), so by default the poses stay the seeds and the
// adjustment refines the points only; points need a 2 degree ray angle (1 degree: 18 % scale error).
// RunSfmAndRegister overrides this with SfmRegistrationOptions::seeded_centre_prior_m (> 0 by
// default): the poses ARE refined, with a prior holding each camera centre at its seed
// (bundle_adjustment.centre_prior_sigma), which removes the drift described above while letting the
// images correct the seeds' rotations (docs/rgb_side.md, session 3).
struct SeededSfmOptions {
  TriangulationOptions triangulation = DefaultTriangulation();  // gates of the space intersection and filter
  BundleAdjustmentOptions bundle_adjustment = DefaultBundleAdjustment();
  SeededScaleGauge scale_gauge = SeededScaleGauge::kFarthestFromFirst;
  int min_observations_per_frame = 10;  // kept observations a key frame needs to stay registered
  int rounds = 2;                       // triangulate + adjust + filter rounds (>= 1)
  // > 0: only the first num_model_frames entries of `frames` (the key frames) build the model
  // (triangulation and the rounds above); every further frame is added afterwards: its rotation
  // refined against the model's points (RefinePose from its seed, the centre put back at the seed),
  // its observations within the reprojection gate joined, and a last adjustment over all. The
  // points stay the key frames' points; they gain the other frames' observations. 0: all frames
  // build the model together.
  int num_model_frames = 0;

  bool Check(std::string* why) const;

  static TriangulationOptions DefaultTriangulation() {
    TriangulationOptions options;
    options.min_triangulation_angle_deg = 2.0;
    return options;
  }
  static BundleAdjustmentOptions DefaultBundleAdjustment() {
    BundleAdjustmentOptions options;
    options.refine_poses = false;
    return options;
  }
};

// The key frames' initial poses in a normalised SfM frame (see 1. above); `world_from_camera` is
// indexed by frame id, the result is parallel to `frames`. `mean_distance_m` (optional) receives the
// key frames' mean distance from the first in the world's units (the normaliser; the registration's
// true scale). Fails (InvalidArgument) when a frame has no pose, or FailedPrecondition when all key
// frames share one centre (no scale to normalise).
absl::StatusOr<std::vector<Rigid3d>> SeedPosesInSfmFrame(const std::vector<Rigid3d>& world_from_camera,
                                                         const std::vector<int>& frames,
                                                         double* mean_distance_m = nullptr);

// Runs the seeded SfM on `tracks` restricted to `frames`, with sfm_from_camera_seed parallel to
// `frames` (e.g. from SeedPosesInSfmFrame). Too few observations give success = false with
// status kTooFewFrames / kTooFewCorrespondences; bad options or sizes give InvalidArgument.
absl::StatusOr<SfmResult> RunSeededSfm(const std::vector<Track>& tracks, const PinholeCamera& camera,
                                       const std::vector<int>& frames, const std::vector<Rigid3d>& sfm_from_camera_seed,
                                       const SeededSfmOptions& options = {});

}  // namespace rgbd
