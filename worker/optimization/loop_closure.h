// Loop closure between key frames beyond the sequential neighbours (Tang et al. 2016, §3.4.2 with
// the feature matches of §3.3.1; the verification is Algorithm 3's rigid RANSAC on depth points).
//
// For every key frame b and every earlier key frame a with b - a >= min_frame_gap:
//  1. pose proximity: the current estimates put the camera centres within max_distance_m and the
//     optical axes within max_angle_deg (a generous bound: the estimates carry the drift that the
//     loop is meant to remove);
//  2. appearance: SIFT descriptors of b matched against a (FLANN, ratio + symmetric test,
//     worker/features/matching.h; no vocabulary file); the max_candidates_per_frame candidates
//     with the most matches, each with >= min_matches, go on;
//  3. verification: rigid RANSAC (worker/estimators RigidTransformEstimator, 3-point samples) on
//     the matches with a depth point in both frames, inlier when ||p_a - a_from_b p_b|| <
//     ransac_threshold_m; accepted with >= min_inliers inliers making >= min_inlier_ratio of the
//     depth-backed matches, refitted on the inliers (eq. 17), and when a_from_b agrees with the
//     current estimates within max_disagreement_m / max_disagreement_deg.
// Accepted loops are LoopEdges (joint_optimization.h) carrying their inlier point pairs; the
// optimization's robust loss and its post-solve rejection (OptimizeTrajectory), or the loops'
// switches (RefineDepthTrajectory, the pipeline's), guard against the false ones that pass.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "common/dataset/frame.h"
#include "common/geometry/camera.h"
#include "common/geometry/rigid3.h"
#include "worker/features/front_end.h"
#include "worker/features/matching.h"
#include "worker/features/sift.h"
#include "worker/optimization/joint_optimization.h"

namespace rgbd {

// One key frame's features with their depth points (front_end.h; the front end keeps them with
// RgbFrontEndOptions::keep_key_frame_features, its depth read at the re-timed pixel).
using LoopKeyFrame = KeyFrameFeatures;

// SIFT of `frame`'s colour image, and per key point the registered raw depth at its raw pixel
// (rounded), unprojected through its undistorted pixel. Depth 0 or beyond max_depth_m gives no
// point. Fails when the features cannot be extracted or the depth is not registered to colour.
absl::StatusOr<LoopKeyFrame> MakeLoopKeyFrame(const RgbdFrame& frame, int frame_index,
                                              const RgbdCalibration& calibration, const SiftOptions& sift = {},
                                              double max_depth_m = 8.0);

struct LoopClosureOptions {
  int min_frame_gap = 15;            // frames a < b with b - a >= this are candidates
  double max_distance_m = 1.0;       // pose proximity: camera centres within this
  double max_angle_deg = 60.0;       // and optical axes within this
  int max_candidates_per_frame = 3;  // appearance: the best few by match count
  int min_matches = 30;              // descriptor matches needed
  MatchOptions match;
  double ransac_threshold_m = 0.03;  // inlier distance, metres
  int ransac_max_trials = 1000;
  int min_inliers = 25;
  double min_inlier_ratio = 0.3;       // inliers / depth-backed matches
  double max_disagreement_m = 0.5;     // RANSAC a_from_b vs the estimates' a_from_b, translation
  double max_disagreement_deg = 30.0;  // and rotation
  uint64_t random_seed = 7;

  bool Check(std::string* why) const;
};

struct LoopClosureStats {
  int pairs_considered = 0;       // key frame pairs beyond the gap
  int pose_candidates = 0;        // passing pose proximity
  int appearance_candidates = 0;  // passing the match count (and the per-frame cap)
  int verified = 0;               // accepted loops
  int rejected_ransac = 0;        // too few inliers
  int rejected_disagreement = 0;  // inconsistent with the estimates
};

// Detects loops among `key_frames` (ascending frame order) with the current pose estimates
// `world_from_camera` (indexed by LoopKeyFrame::frame). Builds the FLANN indices it needs.
absl::StatusOr<std::vector<LoopEdge>> DetectLoopClosures(std::vector<LoopKeyFrame>& key_frames,
                                                         const std::vector<Rigid3d>& world_from_camera,
                                                         const LoopClosureOptions& options,
                                                         LoopClosureStats* stats = nullptr);

// Step 3 alone: rigid RANSAC on the depth-backed matches between two key frames. Returns false
// (and no edge) when the pair does not verify.
bool VerifyLoop(const LoopKeyFrame& a, const LoopKeyFrame& b, const std::vector<FeatureMatch>& matches,
                const LoopClosureOptions& options, LoopEdge* edge);

}  // namespace rgbd
