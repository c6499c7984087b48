// Joint RGB-D refinement of the depth trajectory (Tang et al. 2016, §3.4.2, eq. 11-13, read as a
// joint problem; docs/optimization.md "Joint RGB-D refinement"): the pipeline's entry point of
// issue 7. It runs after the features stage (RunRgbFrontEnd) on the depth odometry's poses.
//
// Unknowns: world_from_depth of every frame (the depth camera at its depth image's instant, as the
// odometry gives it; unit quaternion + translation) and one 3D landmark per kept track (initialised
// at the track's point, Algorithm 1's depth mean).
//
// Residuals:
//  - reprojection (ColorReprojectionError) of the landmark at every observation's undistorted
//    pixel, in the colour camera at the colour instant: world_from_depth_i * depth_from_color_time_i,
//    the second factor fixed from the initial poses (the front end's re-timed colour poses, so the
//    10-20 ms between fr1's colour and depth images are respected). sigma = pixel_sigma_px.
//  - depth range (DepthRangeError, eq. 12's depth term) of the landmark at every observation with a
//    depth point, in the camera that measured it (at the depth instant), sigma_z = 1.43e-3 z^2
//    (Khoshelham & Elberink 2012). The pixels fix the rays (the rotation, which eq. 12's 3D point
//    differences, noisy as z^2, fix poorly), the depth fixes the range (scale and translation).
//  - the ICP odometry (RelativePoseError) between consecutive frames, fixed sigmas per frame.
//  - loop closures (loop_closure.h, DetectLoopClosures): eq. 12 (PointMatchError) on every inlier
//    point pair of a verified loop edge between two key frames, weighted by the depth noise model
//    of both points (PointPairSqrtInformation), under their own, wider Huber loss, and scaled by
//    the loop's switch s in [0, 1] (switchable constraints, Suenderhauf & Protzel 2012): one more
//    unknown per loop with the prior sqrt(loop_switch_weight * pairs) * (1 - s). A loop the rest of
//    the problem contradicts is switched off instead of bending the map; it counts as rejected
//    when its switch ends below 0.5.
// A robust loss on the feature residuals (Cauchy by default: docs/optimization.md "Robust loss");
// after a solve, observations whose residual exceeds outlier_sigmas are removed and the problem is
// solved again (outlier_rounds).
//
// Sliding window (local refinement while frames arrive): window_first_frame > 0 holds every frame
// before it at its input pose; tracks seen only there drop out, those also seen in the window keep
// their old observations as anchors. RefineSlidingWindow picks the window from the last key frames.
#pragma once

#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "common/dataset/dataset.h"
#include "common/geometry/camera.h"
#include "common/geometry/rigid3.h"
#include "worker/features/front_end.h"
#include "worker/optimization/joint_optimization.h"

namespace rgbd {

// The robust loss of the reprojection and depth-range residuals. Cauchy redescends: a wrong match
// that survived Algorithm 1 has an influence that falls off with its residual, where Huber's stays
// constant and lets many of them pull the solution.
enum class FeatureLoss { kHuber, kCauchy };

struct RefinementOptions {
  double pixel_sigma_px = 1.0;               // key-point localisation
  double depth_noise_coefficient = 1.43e-3;  // sigma_z = coefficient * z^2, 1 / metre
  double min_depth_sigma_m = 2e-3;           // floor of sigma_z (the raw depth's quantisation)
  double max_depth_m = 4.0;                  // depth points beyond this give no range residual
  FeatureLoss loss = FeatureLoss::kCauchy;   // reprojection and range
  double loss_scale = 2.0;                   // whitened units
  bool use_depth = true;                     // the range residuals
  bool use_reprojection = true;              // the reprojection residuals
  // ICP relative-pose priors between consecutive frames (per frame; <= 0 leaves them out).
  double odometry_sigma_translation_m = 0.003;
  double odometry_sigma_rotation_deg = 0.3;
  // Per frame i, the information (6x6, RelativePoseError's order: translation in frame i-1, then
  // rotation) of the prior between frames i-1 and i, e.g. from IcpPriorInformation. Empty, or a
  // zero matrix for a frame, gives the fixed sigmas above.
  std::vector<Eigen::Matrix<double, 6, 6>> odometry_information;
  // Rolling shutter of the colour camera: seconds from its first to its last row (0: global
  // shutter). Row v is read (v - cy) / height * readout after the colour timestamp, while the camera
  // moves with its twist from the initial poses (ColorReprojectionError). estimate_readout makes the
  // readout one more unknown of the problem (self-calibration, kept within [0, max_readout_s]),
  // starting from color_row_readout_s.
  double color_row_readout_s = 0.0;
  bool estimate_readout = true;
  double max_readout_s = 0.066;  // two frame periods at 30 Hz
  int min_track_views = 2;       // tracks with fewer observations in the problem are skipped
  double outlier_sigmas = 4.0;   // whitened residual norm beyond which an observation is dropped
  int outlier_rounds = 1;        // re-solves after dropping outliers
  int window_first_frame = 0;    // frames before this are held at their input poses
  // The gauge: kFixFirstFrame holds frame 0 at its initial pose (the trajectory's origin stays the
  // odometry's); kNone leaves it free, so only the priors and the data fix the frame of reference
  // (rank-deficient without a window: the Levenberg-Marquardt damping picks the solution).
  GaugeFixing gauge = GaugeFixing::kFixFirstFrame;
  // The poses the solve starts from (world_from_depth per odometry frame) and holds the frames
  // before the window at; empty: the odometry's. The odometry stays the measurement (the ICP priors,
  // the frame the front end placed the tracks' depth points in); a landmark starts at the mean of
  // its track's depth points, each moved by its frame's correction initial * odometry^-1. Successive
  // sliding windows pass the previous windows' result here, and the final solve the last one.
  std::vector<Rigid3d> initial_world_from_depth;
  // Loop edges (the `loops` argument of RefineDepthTrajectory).
  double loop_loss_scale = 10.0;  // Huber, whitened units: a true loop seen through drift still pulls
  // The switch prior's weight per pair. A loop of N pairs whose data cost is C at s = 1 settles at
  // s = w N / (w N + 2 C): a consistent loop (C ~ 1.5 N, three whitened unit residuals per pair)
  // at 0.91, one whose pairs are off by 5.5 sigmas on average at 0.5.
  double loop_switch_weight = 30.0;
  int max_iterations = 50;
  int num_threads = 2;
  // Called after every Levenberg-Marquardt iteration with the iterations so far over all solves
  // (at most max_iterations * (outlier_rounds + 1)): the job's sub-progress. Returning false stops
  // the refinement, which then fails with kCancelled.
  std::function<bool(int iterations)> on_iteration;
  bool Check(std::string* why) const;
};

// report.json "optimization".
struct RefinementSummary {
  int num_frames = 0;       // poses returned
  int num_free_frames = 0;  // poses optimized (the rest held: gauge or sliding window)
  int num_landmarks = 0;    // tracks in the problem
  int num_reprojection_residuals = 0;
  int num_depth_residuals = 0;
  int num_odometry_residuals = 0;
  int num_information_priors = 0;  // of those, with the ICP's information (odometry_information)
  int num_loop_residuals = 0;      // point pairs of the loops kept in the last solve
  int loops_accepted = 0;          // loop edges kept
  int loops_rejected = 0;          // loop edges switched off (switch < 0.5)
  int num_residual_blocks = 0;     // of the last solve
  int observations_rejected = 0;   // feature residuals dropped as outliers
  int num_solves = 0;
  int num_iterations = 0;                      // of all solves
  double initial_cost = 0.0;                   // of the first solve
  double final_cost = 0.0;                     // of the last solve
  bool converged = false;                      // the last solve ended with CONVERGENCE
  double readout_s = 0.0;                      // the colour rolling shutter's readout used (estimated or given)
  double median_reprojection_px_before = 0.0;  // over the kept observations, at the initial poses
  double median_reprojection_px_after = 0.0;
  double seconds = 0.0;
  nlohmann::json ToJson() const;
  std::string BriefReport() const;
};

struct TrajectoryRefinement {
  // Every frame, in the order and with the timestamps of the input odometry: the depth camera at
  // the depth instant (what the TSDF fusion integrates with), refined.
  std::vector<StampedPose> world_from_depth;
  // The colour camera at each frame's colour instant, refined (for the SfM / texturing).
  std::vector<Rigid3d> world_from_color;
  std::vector<bool> loop_accepted;    // per input loop edge: its switch ended >= 0.5
  std::vector<double> loop_switches;  // per input loop edge (0 for a loop that constrained nothing)
  RefinementSummary summary;
};

// Refines the depth odometry's poses with the front end's tracks. Requirements (as the pipeline
// calls the front end): front_end ran on world_from_color_i = odometry[i].world_from_camera *
// calibration.color_from_depth^-1 with RgbFrontEndOptions::pose_time = kDepthTimestamp, and
// front_end.world_from_camera holds one pose per odometry frame. `loops` name odometry frames; their
// points are in the colour camera at the depth instant (as MakeLoopKeyFrame gives them). Fails on bad
// options, sizes or loop edges.
absl::StatusOr<TrajectoryRefinement> RefineDepthTrajectory(const RgbFrontEndResult& front_end,
                                                           const std::vector<StampedPose>& odometry,
                                                           const RgbdCalibration& calibration,
                                                           const RefinementOptions& options = {},
                                                           const std::vector<LoopEdge>& loops = {});

// The local refinement: RefineDepthTrajectory over the frames from the window_key_frames-th last key
// frame of front_end.key_frames on (earlier frames held), e.g. called every few key frames while
// the scan goes on. The front end and the odometry may cover only the frames so far.
absl::StatusOr<TrajectoryRefinement> RefineSlidingWindow(const RgbFrontEndResult& front_end,
                                                         const std::vector<StampedPose>& odometry,
                                                         const RgbdCalibration& calibration, int window_key_frames,
                                                         RefinementOptions options = {});

// The ICP priors with the alignments' own information (issue 7: "relative-pose priors from the ICP
// odometry with their information"). Frame i's ICP Hessian H_i (IcpResult::hessian: a left
// perturbation delta = (omega, v) of target_from_source_i in the target's frame) is carried to
// RelativePoseError's residual e between frames i-1 and i (translation in frame i-1, then the
// rotation's right perturbation): with X = world_from_(i-1)^-1 * world_from_target_i the
// perturbation in frame i-1 is Ad_X delta, and e = A Ad_X delta with A = [[-[t]x, I], [R^T, 0]]
// for (R, t) = (i-1)_from_i; so Lambda_i = M^-T H_i M^-1, M = A Ad_X.
// The Hessian counts every (strided) pixel as an independent measurement, which neighbouring pixels
// are not, so its overall scale is not used: all Lambda_i are multiplied by one factor that makes
// the median over frames of trace(F^-1/2 Lambda_i F^-1/2) / 6 equal 1, F the information of the
// fixed sigmas in `options`. What the Hessians add is their shape (a wall or a corridor leaves
// directions unconstrained; a far scene fixes the rotation better than the translation) and the
// frames' relative strength. A frame without an alignment (the first; a fall-back; a singular
// Hessian: pass a zero matrix) gets a zero matrix, i.e. the fixed sigmas.
std::vector<Eigen::Matrix<double, 6, 6>> IcpPriorInformation(
    const std::vector<StampedPose>& odometry, const std::vector<Eigen::Matrix<double, 6, 6>>& icp_hessian,
    const std::vector<Rigid3d>& target_from_source, const RefinementOptions& options);

// Table 3 of the paper: the mean error of the relative motion between adjacent key frames, estimate
// against ground truth (pairs where either frame lacks ground truth are skipped).
struct AdjacentKeyFrameError {
  double translation_m = 0.0;
  double rotation_deg = 0.0;
  int pairs = 0;
};
AdjacentKeyFrameError MeanAdjacentKeyFrameError(const std::vector<int>& key_frames,
                                                const std::vector<Rigid3d>& estimate, const std::vector<Rigid3d>& truth,
                                                const std::vector<bool>& has_truth);

}  // namespace rgbd
