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

#include <string>
#include <vector>

#include <Eigen/Core>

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
