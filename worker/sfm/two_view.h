// Two-view geometry of the RGB side (Tang et al. 2016, §3.3.2): the relative pose of a key-frame pair
// by the five-point algorithm (Nistér 2004) inside RANSAC, its factorisation into rotation and
// translation, Levenberg-Marquardt refinement, and space intersection (multi-view linear
// triangulation with cheirality, reprojection and triangulation-angle gates).
//
// Pixels are undistorted pixels of the ideal pinhole camera `camera` (RgbFrontEndResult::camera: no
// distortion coefficients are applied here). Poses are named <to>_from_<from>; `b_from_a` maps points
// in camera a's frame to camera b's. The two-view translation is only known up to scale and is
// returned with |t| = 1 (camera a's centre at the origin, camera b's at distance 1).
//
// Degenerate inputs are reported through `status`, never by a crash or an exception: too few
// correspondences, image points (nearly) on one line (e.g. all scene points on a 3D line), no
// essential matrix, too few inliers after cheirality, and no parallax (pure rotation: every
// essential matrix [t]x R with the right R explains the data and the triangulated points lie at
// infinity).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "common/geometry/camera.h"
#include "common/geometry/rigid3.h"

namespace rgbd {

// ---------------------------------------------------------------------------------------------
// Space intersection.

struct TriangulationOptions {
  // A view's reprojection error (pixels) must stay below this for the point to be accepted.
  double max_reprojection_error_px = 4.0;
  // The largest angle between two viewing rays of the point (degrees) must reach this: points seen
  // under a smaller angle have an ill-conditioned depth.
  double min_triangulation_angle_deg = 1.0;

  bool Check(std::string* why) const;
};

enum class TriangulationStatus {
  kOk,
  kTooFewViews,             // fewer than 2 views
  kDegenerate,              // the DLT system has no finite solution
  kBehindCamera,            // negative depth in a view (cheirality)
  kLargeReprojectionError,  // a view's error exceeds max_reprojection_error_px
  kSmallAngle,              // largest ray angle below min_triangulation_angle_deg
};
const char* ToString(TriangulationStatus status);

struct TriangulationResult {
  TriangulationStatus status = TriangulationStatus::kTooFewViews;
  Eigen::Vector3d point = Eigen::Vector3d::Zero();  // in the frame the poses map from (sfm)
  double max_reprojection_error_px = 0.0;
  double max_angle_deg = 0.0;
  bool ok() const { return status == TriangulationStatus::kOk; }
};

// Linear (DLT) triangulation of one point seen at `pixels[k]` by cameras `camera_from_sfm[k]`, on
// normalised coordinates, followed by the gates of `options`. The point is returned whenever the DLT
// had a finite solution (also when a gate failed, so callers can inspect it).
TriangulationResult TriangulateMultiView(const std::vector<Rigid3d>& camera_from_sfm,
                                         const std::vector<Eigen::Vector2d>& pixels, const PinholeCamera& camera,
                                         const TriangulationOptions& options);

// Projection of a point in the camera frame onto the ideal camera (no distortion), pixels.
Eigen::Vector2d ProjectIdeal(const PinholeCamera& camera, const Eigen::Vector3d& point_in_camera);

// ---------------------------------------------------------------------------------------------
// Relative pose of two views.

struct RelativePoseOptions {
  int min_num_points = 15;           // correspondences needed to try at all
  int min_num_inliers = 15;          // inliers (RANSAC + cheirality + gates) needed for success
  double ransac_threshold_px = 2.0;  // five-point RANSAC threshold (OpenCV's epipolar distance), px
  double ransac_confidence = 0.999;
  int ransac_max_iterations = 2000;
  // Median parallax of the essential matrix's inliers (degrees) below which the pair is reported
  // as having no parallax (pure rotation or a too short baseline). Parallax of a correspondence:
  // the angle between its ray in b and its ray in a rotated by the recovered R (independent of t).
  double min_median_parallax_deg = 1.0;
  // Image points are reported collinear when the smaller principal standard deviation of their
  // pixel positions is below this fraction of the larger one (in either image).
  double collinearity_tolerance = 0.02;
  // Levenberg-Marquardt refinement of (R, t) together with the inliers' points (two-view bundle
  // adjustment, camera a fixed, |t| = 1 held on its sphere), Huber loss on the pixel residuals; after
  // it all correspondences are re-classified by the triangulation gates (two rounds).
  bool refine = true;
  double huber_loss_px = 1.0;
  int max_refinement_iterations = 50;
  TriangulationOptions triangulation;  // gates of the inliers' points
  uint64_t random_seed = 1;            // OpenCV's RANSAC sampling (cv::theRNG of this thread)

  bool Check(std::string* why) const;
};

enum class RelativePoseStatus {
  kOk,
  kTooFewPoints,     // fewer than min_num_points correspondences
  kCollinearPoints,  // image points (nearly) on one line
  kNoModel,          // the five-point RANSAC found no essential matrix
  kTooFewInliers,    // fewer than min_num_inliers after cheirality and the triangulation gates
  kNoParallax,       // median parallax below min_median_parallax_deg
};
const char* ToString(RelativePoseStatus status);

struct RelativePoseResult {
  RelativePoseStatus status = RelativePoseStatus::kTooFewPoints;
  bool success = false;
  Rigid3d b_from_a = Rigid3d::Identity();  // |translation| = 1
  int num_points = 0;
  int num_ransac_inliers = 0;                // of the essential matrix
  int num_inliers = 0;                       // after cheirality + triangulation gates (+ refinement)
  std::vector<bool> inlier_mask;             // per correspondence
  std::vector<Eigen::Vector3d> points_in_a;  // per correspondence; meaningful where inlier_mask
  double median_parallax_deg = 0.0;          // rotation-compensated, of the RANSAC inliers
  double rmse_px = 0.0;                      // reprojection RMSE of the inliers, both views
  bool refined = false;

  std::string BriefReport() const;
};

// Five-point RANSAC (cv::findEssentialMat) on the correspondences pixels_a[i] <-> pixels_b[i],
// pose recovery (cv::recoverPose: the factorisation with the cheirality test), triangulation of the
// inliers with the gates, then the optional LM refinement and a re-check of the inliers.
RelativePoseResult EstimateRelativePose(const std::vector<Eigen::Vector2d>& pixels_a,
                                        const std::vector<Eigen::Vector2d>& pixels_b, const PinholeCamera& camera,
                                        const RelativePoseOptions& options);

// True when the points' smaller principal standard deviation is below `tolerance` times the larger.
bool PixelsAreCollinear(const std::vector<Eigen::Vector2d>& pixels, double tolerance);

}  // namespace rgbd
