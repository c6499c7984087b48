// Registration of the RGB (structure-from-motion) model into the depth model's frame: the paper's
// global scale recovery (Algorithm 2, eq. 14-16), rigid transformation recovery (Algorithm 3,
// eq. 17), the model and trajectory transfer (eq. 18-19), and a check-point evaluation (Table 4).
//
// Frames and names: `sfm` is the RGB model's arbitrary-scale frame (the paper's P_C), `depthworld`
// the depth model's world frame in metres (P_D, from eq. 9-10). The result is the similarity
// depthworld_from_sfm = (S, R, t): p_depthworld = S * R * p_sfm + t (eq. 18). Control points are
// corresponding pairs sfm_points[i] <-> depth_points[i]. docs/registration.md describes the method,
// the readings of the paper's ambiguous steps, and measured accuracy.
//
// Bad input (mismatched sizes, fewer than 3 pairs, non-finite values, collinear points, all ratios
// zero) gives an absl::Status error, never a crash.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "absl/status/statusor.h"
#include "common/geometry/rigid3.h"
#include "worker/estimators/similarity_transform.h"

namespace rgbd {

// ---------------------------------------------------------------------------------------------
// Algorithm 2: global scale.

struct ScaleOptions {
  // Point pairs (i, j), i != j, whose distance ratio (eq. 14) is computed. When N (N - 1) / 2 is
  // at most this, every pair is used; otherwise this many pairs are drawn at random (the paper's
  // loop of N (N - 1) / 2 random draws, bounded).
  int max_num_pairs = 20000;
  // Pairs closer than this fraction of the RGB points' RMS spread (about their centroid) are
  // skipped: their ratio is dominated by point noise (and undefined at distance 0).
  double min_pair_distance_fraction = 0.05;
  // The Pauta (3-sigma) criterion: values with |S_i - centre| >= pauta_factor * sigma are outliers.
  double pauta_factor = 3.0;
  // Rounds of the Pauta rejection around the median before RANSAC (eq. 15), and of the final
  // rejection on the RANSAC inliers around their mean; each round stops early when nothing moves.
  int max_pauta_rounds = 10;
  // Ratios per RANSAC sample (the paper: 5); the candidate S_c is their mean.
  int sample_size = 5;
  // RANSAC inlier test |S_i - S_c| < min(pauta_factor * sigma, max_relative_error * S_c). The cap
  // is this code's addition (docs/registration.md): with outlier points most ratios are
  // contaminated and the set's sigma is far wider than the clean ratios' spread.
  double max_relative_error = 0.01;
  double confidence = 0.999;   // RANSAC stopping confidence, in (0, 1)
  int min_num_trials = 50;     // RANSAC trials, at least
  int max_num_trials = 2000;   // RANSAC trials, at most
  uint64_t random_seed = 1;    // pair sampling and RANSAC

  bool Check(std::string* why) const;
};

struct ScaleReport {
  bool success = false;
  double scale = 0.0;          // S: metres per RGB-model unit (eq. 16)
  int num_points = 0;          // control point pairs given
  int num_ratios = 0;          // ratios computed (pairs kept after the distance test)
  double median = 0.0;         // median of the ratios after the Pauta rounds (eq. 15's S-bar)
  double sigma = 0.0;          // RMS of the ratios about that median after the Pauta rounds
  int num_after_pauta = 0;     // ratios surviving the Pauta rounds
  double inlier_threshold_relative = 0.0;  // the RANSAC threshold, as a fraction of S_c
  int num_trials = 0;          // RANSAC samples drawn
  int num_ransac_inliers = 0;  // inliers of the best candidate S_c
  int num_inliers = 0;         // ratios averaged into `scale` (after the final Pauta rounds)
  double inlier_sigma = 0.0;   // RMS of those ratios about `scale`

  std::string BriefReport() const;
};

// Algorithm 2: the global scale S with depth_points ~ S * R * sfm_points + t.
absl::StatusOr<ScaleReport> EstimateScaleRobust(const std::vector<Eigen::Vector3d>& sfm_points,
                                                const std::vector<Eigen::Vector3d>& depth_points,
                                                const ScaleOptions& options);

// ---------------------------------------------------------------------------------------------
// Algorithm 3: rigid transform between the scaled RGB points P_s = S * P_C (eq. 16) and P_D.

struct RigidOptions {
  // Inlier test || P_D - (R P_s + t) || < inlier_threshold, metres. The paper derives it from the
  // accuracy of the depth poses; a few centimetres for Kinect-class data.
  double inlier_threshold = 0.03;
  int sample_size = 5;         // pairs per RANSAC sample (the paper: 5; at least 3)
  double confidence = 0.999;   // RANSAC stopping confidence
  int min_num_trials = 50;
  int max_num_trials = 2000;
  uint64_t random_seed = 1;

  bool Check(std::string* why) const;
};

struct RigidReport {
  bool success = false;
  Rigid3d depthworld_from_scaled_sfm = Rigid3d::Identity();  // (R, t), least squares on inliers
  int num_points = 0;
  int num_trials = 0;
  int num_inliers = 0;
  std::vector<bool> inlier_mask;  // per control pair, under the final (R, t)
  double inlier_rmse = 0.0;       // RMS of || P_D - (R P_s + t) || over the inliers, metres

  std::string BriefReport() const;
};

// Algorithm 3: RANSAC over `sample_size`-pair samples with Besl/Umeyama, then the least-squares
// fit on the largest inlier set (eq. 17; inliers re-selected once under that fit).
absl::StatusOr<RigidReport> EstimateRigidRobust(const std::vector<Eigen::Vector3d>& scaled_sfm_points,
                                                const std::vector<Eigen::Vector3d>& depth_points,
                                                const RigidOptions& options);

// ---------------------------------------------------------------------------------------------
// Both, and the optional joint similarity refinement.

struct RegistrationOptions {
  ScaleOptions scale;
  RigidOptions rigid;
  // After Algorithms 2-3, refit scale, rotation and translation jointly on Algorithm 3's inliers
  // (Umeyama with scale).
  bool refine_similarity = true;
  // Then minimise sum_i huber(|| P_D - (S R P_C + t) ||) over those inliers with Ceres.
  bool robust_refinement = true;
  double robust_loss_scale = 0.01;  // Huber threshold, metres
  int max_refinement_iterations = 50;

  bool Check(std::string* why) const;
};

struct RegistrationReport {
  bool success = false;
  ScaleReport scale;
  RigidReport rigid;
  Sim3d depthworld_from_sfm_paper;    // (S of Algorithm 2, R and t of Algorithm 3)
  Sim3d depthworld_from_sfm_refined;  // the joint refinement (equals _paper when disabled)
  bool refined = false;
  bool robust_refinement_converged = false;
  Sim3d depthworld_from_sfm;          // the result to use: _refined when refined, else _paper
  double inlier_rmse_paper = 0.0;     // metres, over Algorithm 3's inliers
  double inlier_rmse_refined = 0.0;

  std::string BriefReport() const;
};

// Algorithm 2 then Algorithm 3 on S * P_C, then the optional refinement.
absl::StatusOr<RegistrationReport> RegisterSfmToDepth(const std::vector<Eigen::Vector3d>& sfm_points,
                                                      const std::vector<Eigen::Vector3d>& depth_points,
                                                      const RegistrationOptions& options);

// ---------------------------------------------------------------------------------------------
// Eq. 18-19 and the check-point evaluation.

// Eq. 18: points of the RGB model expressed in the depth world, S R p + t.
std::vector<Eigen::Vector3d> TransformPoints(const Sim3d& depthworld_from_sfm,
                                             const std::vector<Eigen::Vector3d>& points_in_sfm);

// Eq. 19 in named directions: the colour camera's pose in the depth world,
// depthworld_from_camera = depthworld_from_sfm * sfm_from_camera with the scale absorbed into the
// translation: rotation R R_c, translation S R t_c + t. The result is rigid (metres).
Rigid3d DepthworldFromCamera(const Sim3d& depthworld_from_sfm, const Rigid3d& sfm_from_camera);
std::vector<Rigid3d> DepthworldFromCameras(const Sim3d& depthworld_from_sfm,
                                           const std::vector<Rigid3d>& sfm_from_cameras);

struct CheckPointReport {
  int num_points = 0;
  Eigen::Vector3d rmse = Eigen::Vector3d::Zero();  // per axis (sigma_x, sigma_y, sigma_z), metres
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();  // mean discrepancy per axis (bias), metres
  double rmse_3d = 0.0;                            // RMS of the 3D distances, metres
  double max_error = 0.0;                          // largest 3D distance, metres

  std::string BriefReport() const;
};

// Discrepancies depth_points[i] - depthworld_from_sfm * sfm_points[i] of held-out check points
// (the caller selects them, e.g. only depth within 3 m as the paper does). Needs >= 1 pair.
absl::StatusOr<CheckPointReport> EvaluateCheckPoints(const Sim3d& depthworld_from_sfm,
                                                     const std::vector<Eigen::Vector3d>& sfm_points,
                                                     const std::vector<Eigen::Vector3d>& depth_points);

}  // namespace rgbd
