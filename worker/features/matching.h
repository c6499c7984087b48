// Pairwise feature matching and geometric verification (Tang et al. 2016, §3.3.1).
//
// MatchFeatures: approximate nearest neighbours of SIFT descriptors with FLANN randomised k-d trees
// (the paper's "approximate nearest neighbors package" [35]), Lowe's ratio test (best distance <
// ratio * second best) and a symmetric check (a's best match in b must have a as its best match).
//
// VerifyMatches: the "traditional RANSAC false matches rejection" that precedes Algorithm 1 (§4:
// "the threshold for estimating F matrix is 2, and the threshold for estimating H matrix is 4. The
// maximum iterations in RANSAC is 1000"). Both a fundamental matrix and a homography are fitted with
// RANSAC (cv::findFundamentalMat / cv::findHomography) on the undistorted pixel positions; the
// homography's inliers are used when it explains nearly as many matches as F (a rotation-only
// motion or a planar scene, where F is degenerate and accepts outliers along arbitrary epipolar
// lines), otherwise F's.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "common/geometry/camera.h"
#include "common/geometry/rigid3.h"
#include "worker/features/sift.h"

namespace rgbd {

// One correspondence between key point `index_a` of frame a and `index_b` of frame b.
struct FeatureMatch {
  int index_a = 0;
  int index_b = 0;
  float distance = 0.0f;  // L2 descriptor distance
};

struct MatchOptions {
  double ratio = 0.8;       // Lowe's ratio test: keep when d1 < ratio * d2 (Lowe 2004: 0.8)
  bool symmetric = true;    // keep only mutual nearest neighbours
  int kd_trees = 4;         // FLANN randomised k-d trees
  int checks = 64;          // FLANN leaves visited per query (accuracy / speed trade-off)

  bool Check(std::string* why) const;
};

// Builds features->index (FLANN randomised k-d trees) once; a no-op when it exists.
void BuildMatchIndex(FrameFeatures* features, const MatchOptions& options = {});

// Matches the descriptors of a against b (using their indices when built). Empty inputs give no matches.
std::vector<FeatureMatch> MatchFeatures(const FrameFeatures& a, const FrameFeatures& b,
                                        const MatchOptions& options = {});

// Search by projection (guided matching, as ORB-SLAM's SearchByProjection; Hartley & Zisserman
// §11.2's guided search): where the relative pose of two frames is known (the depth odometry gives
// it before any feature is matched), a key point of a with a depth is looked for in b only near
// where its 3D point projects, and one without a depth only near its epipolar segment (the ray from
// min_depth_m to infinity). The candidates are few (a disk of radius_px holds ~10 of 2,500 key
// points), so a pair costs a few thousand short descriptor comparisons instead of two FLANN
// searches over whole frames. radius_px absorbs what the prediction does not know: the odometry's
// error, the colour and depth streams' relative timing (up to a frame on 7-Scenes: ~1-2 deg when the
// camera turns) and an estimated colour camera's offset; at 640 px, 20 px is 2 degrees.
struct GuidedMatchOptions {
  double radius_px = 20.0;   // search radius around the predicted position, undistorted pixels
  double min_depth_m = 0.3;  // a key point without depth lies anywhere from here to infinity
  bool Check(std::string* why) const;
};

// A frame's key points for the guided search: per key point whether it has a depth and its 3D
// point (metres, the frame's camera); both the frame's size.
struct GuidedPoints {
  const std::vector<char>* has_point = nullptr;
  const std::vector<Eigen::Vector3d>* points = nullptr;
};

// Matches a against b given b_from_a (camera frames) and the undistorted pinhole `camera` of both:
// a key point of a with a depth is searched within radius_px of its point's projection into b, one
// without within radius_px of its epipolar segment. Lowe's ratio test (options.ratio) among each
// key point's candidates (a key point with a single candidate is dropped), one-to-one (a key point
// of b chosen by several keeps the nearest descriptor) and, with options.symmetric, the same search
// from b back into a must choose the same pair. Empty or inconsistent inputs give no matches.
std::vector<FeatureMatch> MatchFeaturesGuided(const FrameFeatures& a, const FrameFeatures& b,
                                              const GuidedPoints& points_a, const GuidedPoints& points_b,
                                              const Rigid3d& b_from_a, const PinholeCamera& camera,
                                              const MatchOptions& options, const GuidedMatchOptions& guided);

struct VerificationOptions {
  double f_threshold_px = 2.0;      // RANSAC threshold of F, distance to the epipolar line (paper: 2)
  double h_threshold_px = 4.0;      // RANSAC threshold of H, transfer error (paper: 4)
  int max_iterations = 1000;        // RANSAC iterations (paper: 1000)
  double confidence = 0.999;        // RANSAC confidence
  int min_matches = 15;             // fewer matches than this: the pair is rejected as a whole
  double homography_ratio = 0.8;    // use H when inliers(H) >= homography_ratio * inliers(F)

  bool Check(std::string* why) const;
};

enum class TwoViewModel { kNone, kFundamental, kHomography };
const char* TwoViewModelName(TwoViewModel model);

struct VerificationResult {
  TwoViewModel model = TwoViewModel::kNone;  // kNone: too few matches or no model found
  std::vector<FeatureMatch> inliers;
  int num_input = 0;
  int num_rejected() const { return num_input - static_cast<int>(inliers.size()); }
};

// Keeps the matches consistent with one epipolar geometry (or homography) between a and b, using
// the undistorted pixel positions. Degenerate input (fewer than min_matches) rejects all.
VerificationResult VerifyMatches(const FrameFeatures& a, const FrameFeatures& b,
                                 const std::vector<FeatureMatch>& matches,
                                 const VerificationOptions& options = {});

}  // namespace rgbd
