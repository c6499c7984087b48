// How well a trajectory makes the depth images agree with each other: the check that decides
// whether the joint optimization's trajectory replaces the depth odometry's (issue 25, "never worse
// than depth alone").
//
// The joint solve (worker/optimization/depth_refinement.h) minimises the colour reprojection of
// feature tracks, their depth ranges, the ICP priors between consecutive frames and sparse loop
// pairs. Its own residual therefore cannot say whether it helped: with a wrong colour calibration
// (7-Scenes' colour camera is not the camera its intrinsics file describes) it fits the features
// better and moves the depth cameras away from the truth. This score uses what the solve does not
// see: every depth pixel of pairs of frames that are far apart in time (drift is what the
// refinement is there to remove) but look at the same surfaces. Each sampled pixel of frame a is
// moved into frame b by the trajectory, associated projectively with b's depth and scored by its
// point-to-plane distance to b's surface (b's normal from its depth neighbours), truncated at
// `truncation_m` so that occlusions and mismatched surfaces count as a constant, not as an outlier
// that dominates. A trajectory with less drift puts the surfaces of such pairs on top of each other.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <string>
#include <utility>
#include <vector>

#include "common/geometry/camera.h"
#include "common/geometry/rigid3.h"

namespace rgbd {

struct DepthConsistencyOptions {
  int stride = 4;               // source pixels sampled every `stride` in x and y
  double truncation_m = 0.05;   // a sample's distance counts at most this much
  double min_time_gap_s = 1.0;  // pairs at least this far apart in time (consecutive frames are ICP's)
  double min_overlap = 0.3;     // share of a's samples that land on b's depth at the reference poses
  // Neighbouring depths differing by more than this share of the depth make no normal (an edge).
  double max_depth_step = 0.05;
  int max_pairs = 400;  // the pairs with the largest overlap are kept
  // Depth noise model, sigma_z = noise_coefficient * z^2 (Kinect v1, Khoshelham & Elberink 2012):
  // a sample's distance in units of the noise of the two depths it compares.
  double noise_coefficient = 1.43e-3;
  double min_noise_sigma_m = 0.002;
};

struct DepthConsistencyScore {
  int pairs = 0;
  int64_t samples = 0;             // associated samples, both directions of every pair
  double truncated_mean_m = 0.0;   // mean of min(|distance|, truncation): the score, lower is better
  double median_abs_m = 0.0;       // median |distance| of the samples
  double within_truncation = 0.0;  // share of the samples closer than the truncation
  // Median of |distance| / sqrt(sigma_a^2 + sigma_b^2): about 0.67 for poses that are right and
  // depth that follows the noise model; what the trajectory adds to the sensor's own scatter.
  double median_sigmas = 0.0;
  nlohmann::json ToJson() const;
};

// Frame pairs (indices into the image list) for the score: at least min_time_gap_s apart and
// overlapping by min_overlap at `reference` poses (world_from_camera per image), the max_pairs with
// the largest overlap. `depth_m`: CV_32F metres on the undistorted `camera`, 0 = no depth.
std::vector<std::pair<int, int>> SelectConsistencyPairs(const std::vector<cv::Mat>& depth_m,
                                                        const std::vector<double>& timestamps,
                                                        const PinholeCamera& camera,
                                                        const std::vector<Rigid3d>& reference,
                                                        const DepthConsistencyOptions& options);

// The score of `poses` (world_from_camera per image) over `pairs`, both directions of each pair.
DepthConsistencyScore ScoreDepthConsistency(const std::vector<cv::Mat>& depth_m, const PinholeCamera& camera,
                                            const std::vector<Rigid3d>& poses,
                                            const std::vector<std::pair<int, int>>& pairs,
                                            const DepthConsistencyOptions& options);

}  // namespace rgbd
