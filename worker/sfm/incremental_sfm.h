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

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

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
  int max_initial_pairs = 50;          // pairs tried for the initialisation, at most
  int min_pnp_points = 12;             // 2D-3D correspondences needed to try PnP
  int min_pnp_inliers = 10;            // PnP inliers needed to register a frame
  double pnp_reprojection_error_px = 4.0;  // PnP RANSAC threshold, pixels
  int pnp_iterations = 1000;
  double pnp_confidence = 0.999;
  bool bundle_adjust_each_image = true;    // global BA after each registered frame (else only at the end)

  bool Check(std::string* why) const;
};

enum class SfmStatus {
  kOk,
  kTooFewFrames,             // fewer than 2 key frames with observations
  kTooFewCorrespondences,    // no key-frame pair shares relative_pose.min_num_points tracks
  kNoParallax,               // the candidate pairs failed for lack of parallax (pure rotation)
  kCollinearPoints,          // the candidate pairs' points are on a line
  kInitializationFailed,     // the candidate pairs failed otherwise (no model, too few inliers)
};
const char* ToString(SfmStatus status);

struct SfmPoint {
  int track = 0;                         // index into the input tracks
  Eigen::Vector3d point_in_sfm = Eigen::Vector3d::Zero();
  std::vector<int> frames;               // frame ids of its (kept) observations
  double rmse_px = 0.0;                  // reprojection RMSE over those observations
};

struct SfmResult {
  bool success = false;
  SfmStatus status = SfmStatus::kTooFewFrames;
  int initial_frame_a = -1;              // the initial pair (frame ids)
  int initial_frame_b = -1;
  RelativePoseResult initial_pair;       // its relative pose report
  int initial_pairs_tried = 0;
  std::vector<int> registered_frames;    // frame ids, in registration order
  std::vector<Rigid3d> sfm_from_camera;  // parallel to registered_frames; up to scale
  std::vector<int> unregistered_frames;  // key frames left out
  std::vector<SfmPoint> points;
  int num_registered_images = 0;
  int num_points = 0;
  int num_observations = 0;
  double reprojection_rmse_px = 0.0;     // over all kept observations
  double seconds = 0.0;

  // The pose of frame id `frame`, or nullptr when it is not registered.
  const Rigid3d* SfmFromCamera(int frame) const;
  std::string BriefReport() const;
};

// Runs the incremental SfM on `tracks` restricted to the frame ids `frames` (key frames).
absl::StatusOr<SfmResult> RunIncrementalSfm(const std::vector<Track>& tracks, const PinholeCamera& camera,
                                            const std::vector<int>& frames, const SfmOptions& options = {});

}  // namespace rgbd
