// Joint optimization of the depth camera poses (Tang et al. 2016, §3.4.2, eq. 11-13), with
// relative-pose priors from the ICP odometry and verified loop closures.
//
// Unknowns: world_from_camera of every frame in the problem (all frames, or the subset
// options.problem_frames, e.g. the key frames), each as a unit quaternion + translation
// (cost_functions.h). Frames outside the problem follow the nearest problem frame before them
// (or the first one after) by the ICP relative motion: world_from_i = world_from_k_opt *
// (world_from_k_init^-1 * world_from_i_init).
//
// Residuals:
//  - eq. 12, PointMatchError, for every pair of depth-backed observations of one track (the
//    feature matches that survived Algorithm 1), each observation's point in its camera frame
//    p = world_from_camera_initial^-1 * point_in_world (the front end computed point_in_world
//    through the initial poses). Pairs: each observation with the next `max_pair_offset`
//    observations of its track (sorted by frame). Weight: the depth noise model of Khoshelham &
//    Elberink (2012), sigma_z = depth_noise_coefficient * z^2 along the ray and
//    sigma_lateral = z * pixel_sigma_px / focal_length_px across it, both points' covariances
//    rotated into the world and summed. Robust loss (`loss`, `loss_scale` in whitened units).
//  - RelativePoseError for every odometry edge (consecutive frames from the ICP), its information
//    from fixed sigmas or from the ICP fit (OdometryInformation).
//  - eq. 12 on the inlier point pairs of every loop edge (LoopEdge, loop_closure.h), under its own
//    robust loss (`loop_loss_scale`). After a solve, a loop edge whose median whitened residual
//    exceeds `loop_rejection_threshold` is removed (a false loop: it disagrees with everything
//    else) and the problem is solved again from the initial poses, up to `max_loop_rejection_rounds`.
//
// Gauge: `gauge` fixes the first problem frame's pose (kFixFirstFrame) or leaves it free (kNone;
// the solver's damping then picks one).
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "common/geometry/rigid3.h"
#include "worker/features/false_match_rejection.h"

namespace rgbd {

// A relative-pose measurement a_from_b between frames a and b (indices into the pose vector), with
// standard deviations of the translation (metres, per axis, frame a) and of the rotation (radians,
// per axis). Information = diag(1/sigma^2).
struct OdometryEdge {
  int frame_a = 0;
  int frame_b = 0;
  Rigid3d a_from_b = Rigid3d::Identity();
  double sigma_translation_m = 0.01;
  double sigma_rotation_rad = 0.01;
};

// A verified loop closure between frames a and b: the rigid a_from_b from RANSAC and its inlier
// point pairs (metres, each in its own camera frame), which enter the problem as eq. 12 residuals.
struct LoopEdge {
  int frame_a = 0;
  int frame_b = 0;
  Rigid3d a_from_b = Rigid3d::Identity();
  std::vector<Eigen::Vector3d> points_in_a;
  std::vector<Eigen::Vector3d> points_in_b;  // same size: points_in_a[i] <-> points_in_b[i]
};

enum class PointPairLoss { kNone, kHuber, kCauchy };
enum class GaugeFixing { kFixFirstFrame, kNone };

struct JointOptimizationOptions {
  // Depth noise (docs/PAPER_NOTES.md "Depth noise"): sigma_z = coefficient * z^2, floored.
  double depth_noise_coefficient = 1.43e-3;  // 1 / metre
  double min_depth_sigma_m = 1e-3;           // metres
  double pixel_sigma_px = 1.0;               // key-point localisation, pixels
  double focal_length_px = 525.0;            // of the camera that gave the pixels
  int max_pair_offset = 2;                   // pairs per observation along its track (>= 1)
  PointPairLoss loss = PointPairLoss::kCauchy;
  double loss_scale = 3.0;  // whitened units (sigmas)

  // Loop edges.
  double loop_loss_scale = 10.0;          // whitened units; wider than loss_scale so that a
                                          // true loop seen through accumulated drift still pulls
  double loop_rejection_threshold = 6.0;  // median whitened residual norm above which a loop
                                          // edge is rejected after a solve
  int max_loop_rejection_rounds = 3;

  // Odometry priors: used when the edges carry no sigmas of their own (sigma <= 0), and as a scale.
  double odometry_sigma_scale = 1.0;  // multiplies every edge's sigmas

  GaugeFixing gauge = GaugeFixing::kFixFirstFrame;

  // Frames in the problem (ascending, indices into the pose vector); empty = all frames.
  std::vector<int> problem_frames;

  // Solver.
  int max_iterations = 100;
  int num_threads = 2;
  double function_tolerance = 1e-7;

  bool Check(std::string* why) const;
};

// report.json "optimization".
struct JointOptimizationSummary {
  int num_frames = 0;           // poses returned
  int num_problem_frames = 0;   // poses optimized
  int num_residual_blocks = 0;  // of the final solve
  int num_point_residuals = 0;  // eq. 12 from tracks
  int num_odometry_residuals = 0;
  int num_loop_residuals = 0;  // eq. 12 from accepted loop edges
  int num_iterations = 0;      // of all solves
  int num_solves = 0;
  double initial_cost = 0.0;  // of the first solve
  double final_cost = 0.0;    // of the last solve
  int loops_accepted = 0;
  int loops_rejected = 0;
  bool converged = false;  // the last solve ended with CONVERGENCE
  double seconds = 0.0;
  std::string BriefReport() const;
};

struct JointOptimizationResult {
  std::vector<Rigid3d> world_from_camera;  // every frame, optimized (or composed)
  std::vector<bool> loop_accepted;         // per input loop edge
  JointOptimizationSummary summary;
};

// The 3x3 square-root information L (L^T L = Sigma^-1) of the world-frame difference of two depth
// points, Sigma = R_a Sigma_a R_a^T + R_b Sigma_b R_b^T with Sigma_x the depth noise model of the
// point in its camera (see the header comment).
Eigen::Matrix3d PointPairSqrtInformation(const Eigen::Vector3d& point_in_a,
                                         const Eigen::Matrix3d& world_from_a_rotation,
                                         const Eigen::Vector3d& point_in_b,
                                         const Eigen::Matrix3d& world_from_b_rotation,
                                         const JointOptimizationOptions& options);

// Odometry edges between consecutive frames from a trajectory (e.g. the ICP's poses), a_from_b =
// world_from_a^-1 * world_from_b, with fixed sigmas.
std::vector<OdometryEdge> ConsecutiveOdometryEdges(const std::vector<Rigid3d>& world_from_camera,
                                                   double sigma_translation_m, double sigma_rotation_rad);

// Runs the optimization. Fails on invalid options, an empty pose vector, or edges / observations
// naming frames out of range.
absl::StatusOr<JointOptimizationResult> OptimizeTrajectory(const std::vector<Rigid3d>& initial_world_from_camera,
                                                           const std::vector<Track>& tracks,
                                                           const std::vector<OdometryEdge>& odometry_edges,
                                                           const std::vector<LoopEdge>& loop_edges,
                                                           const JointOptimizationOptions& options);

}  // namespace rgbd
