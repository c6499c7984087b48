// Coarse-to-fine point-to-plane ICP with projective data association, robust weights and an
// optional photometric term: the depth odometry of the paper's §3.4.2 (first paragraph), which
// gives every frame its initial pose.
//
// Problem. Given a source pyramid (the new frame) and a target pyramid (the previous frame, a key
// frame, or a model raycast), find target_from_source minimising
//   E(T) = sum_i rho_g( n_i . (T p_i - q_i) )  +  lambda * sum_i rho_p( I_t(pi(T p_i)) - I_s(u_i) )
// where p_i is a source vertex, (q_i, n_i) the target vertex and normal at the pixel that T p_i
// projects to in the target camera (projective data association, Blais & Levine 1995 / Newcombe et
// al. 2011), I the grey intensities (the hybrid geometric + photometric objective of Park, Zhou &
// Koltun 2017 in its projective form, as in Whelan et al. 2015), pi the target camera's projection
// (with its distortion model, eq. 2), and rho a robust loss solved by iteratively reweighted least
// squares.
//
// Solver. Gauss-Newton on the left perturbation T <- Exp(xi) T with xi = (omega, v) (ExpSe3). The
// geometric residual r = n . (T p - q) has Jacobian [ (T p) x n , n ]. Each level runs its own
// iterations, coarsest first; the finest level can be sub-sampled by a pixel stride.
//
// Correspondences are rejected when the projected pixel is outside the target or invalid, when
// |T p - q| exceeds the level's distance gate, or when the rotated source normal and the target
// normal differ by more than max_normal_angle_deg.
//
// Threads: the accumulation of the normal equations is split over rows (OpenMP).
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "common/geometry/rigid3.h"
#include "worker/depth/depth_preprocessing.h"

namespace rgbd {

enum class RobustLoss {
  kNone,   // plain least squares
  kHuber,  // quadratic within robust_scale, linear beyond
  kTukey,  // Tukey's biweight: zero weight beyond robust_scale
};

struct IcpOptions {
  // Gauss-Newton iterations per pyramid level, index = level (0 = finest). Levels beyond the size
  // of this vector, or of the pyramids, are not used.
  std::vector<int> iterations_per_level = {6, 8, 10};
  // Correspondence distance gate |T p - q| per level (metres), index = level; the last entry is
  // used for deeper levels.
  std::vector<double> max_correspondence_distance = {0.03, 0.05, 0.10};
  double max_normal_angle_deg = 45.0;  // source/target normal compatibility gate
  RobustLoss loss = RobustLoss::kTukey;
  double robust_scale = 0.03;  // metres: Huber threshold / Tukey cut-off, geometric term
  // Pixel sub-sampling stride per level, index = level (1 = every pixel, 2 = every other row and
  // column); the last entry is used for deeper levels.
  std::vector<int> stride_per_level = {4, 2, 1};
  // Photometric term (0 = off). Weight lambda of the squared intensity residual (intensity in
  // [0, 1]) relative to the squared point-to-plane residual in metres.
  double photometric_weight = 0.01;
  double photometric_robust_scale = 0.05;  // Huber threshold of the intensity residual
  // Stop a level when the update's rotation (rad) and translation (m) both fall below these.
  double convergence_rotation = 1e-4;
  double convergence_translation = 1e-4;
  // Levenberg-style damping added to the Hessian's diagonal, relative to its trace / 6, so a
  // degenerate system takes a bounded step instead of a huge one.
  double damping = 1e-6;
  // Weights of the point-to-plane residuals by their noise: the axial noise of the depth sensor
  // grows with the square of the distance (sigma_z = depth_noise_coefficient * z^2, Khoshelham &
  // Elberink 2012, Kinect v1), on top of a floor that does not (the model's own error: a TSDF of
  // 1 cm voxels places its surface to about voxel / sqrt(12) = 3 mm). Weight = 1 / (floor^2 +
  // sigma_z^2): equal below ~1.4 m, z^-4 beyond. The weights are relative: the geometric term
  // keeps one unit of weight per inlier, so its balance with the photometric term does not depend
  // on how far the scene is. Measured on TUM fr1/rpy (docs/odometry.md).
  bool depth_noise_weights = true;
  double depth_noise_coefficient = 1.43e-3;  // 1 / metre
  double depth_noise_floor = 0.003;          // metres
  // Threads for the accumulation; 0 = automatic: up to the cores, fewer when the machine is busy
  // (enables OpenMP's dynamic adjustment, omp_set_dynamic, for the calling thread).
  int threads = 0;

  bool Check(std::string* why) const;
};

// What one alignment found. The statistics are those of the last iteration on the finest level
// used.
struct IcpResult {
  Rigid3d target_from_source = Rigid3d::Identity();
  int inliers = 0;             // correspondences that passed every gate (finest level)
  int candidates = 0;          // valid source points tried (finest level)
  double inlier_fraction = 0;  // inliers / candidates
  double rmse = 0;             // RMS point-to-plane residual of the inliers, metres
  int iterations = 0;          // Gauss-Newton iterations, all levels
  bool converged = false;      // the finest level met the convergence thresholds
  // Eigenvalues of the geometric Gauss-Newton Hessian J^T W J at the solution (ascending), and
  // their ratio min / max: near 0 when the geometry leaves a motion unconstrained (a plane, a
  // corridor).
  Eigen::Matrix<double, 6, 1> hessian_eigenvalues = Eigen::Matrix<double, 6, 1>::Zero();
  double hessian_condition = 0;
  // The geometric Gauss-Newton Hessian J^T W J itself (finest level, last linearisation; the
  // weights average at most 1 per inlier): variables (rotation, translation) of a left perturbation
  // of target_from_source in the target's frame. Up to the residual variance and the correlation of
  // neighbouring pixels, the information of the alignment (the joint refinement's ICP priors use
  // its shape, IcpPriorInformation in worker/optimization/depth_refinement.h).
  Eigen::Matrix<double, 6, 6> hessian = Eigen::Matrix<double, 6, 6>::Zero();
  std::string BriefReport() const;
};

// Aligns `source` to `target` starting from initial_target_from_source. Fails (InvalidArgument)
// when the pyramids are empty or their levels' sizes disagree with their cameras; a poor alignment
// is not an error: judge it by the result's counts and Hessian.
absl::StatusOr<IcpResult> AlignPointToPlane(const DepthPyramid& source, const DepthPyramid& target,
                                            const Rigid3d& initial_target_from_source, const IcpOptions& options);

}  // namespace rgbd
