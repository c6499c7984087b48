// Checkerboard calibration of one camera or of a two-camera rig (colour + IR) with standard
// deviations (Tang et al. 2016, §3.2, eq. 1-7, Table 2).
//
// Per camera: the homography of every view by normalised DLT (eq. 4-5, homography.h), closed-form K
// from B = K^-T K^-1 (eq. 6, zhang_initialization.h), the board pose of every view from H and K, then
// Levenberg-Marquardt (Ceres) over (fx, fy, cx, cy), the distortion (k1, k2, p1, p2, k3; eq. 2) and
// every view's pose, minimising the reprojection error (eq. 7, reprojection_error.h).
//
// Rig: both cameras are first calibrated alone; then one joint problem refines both cameras'
// intrinsics and distortion, the board pose of every view (in the second camera's frame) and the
// rig's relative pose first_from_second (p_first = first_from_second * p_second), minimising the sum
// of both cameras' reprojection errors (the two terms of eq. 7). With the colour camera first and
// the IR (depth) camera second, first_from_second is `color_from_depth`.
//
// Standard deviations (Table 2's "+-"): the covariance of the estimate is sigma^2 (J^T J)^-1 at the
// optimum (ceres::Covariance), with sigma^2 = sum |e|^2 / (residuals - free parameters) the
// estimated variance of one corner coordinate. It assumes independent, equal Gaussian corner noise.
//
// RMS: rms_px = sqrt(sum over corners of |e|^2 / number of corners), in pixels -- the definition
// cv::calibrateCamera and cv::stereoCalibrate return (the latter over both cameras' corners).
#pragma once

#include <array>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "absl/status/statusor.h"
#include "common/geometry/camera.h"
#include "common/geometry/rigid3.h"
#include "worker/calibration/checkerboard.h"
#include "worker/calibration/zhang_initialization.h"

namespace rgbd::calibration {

struct CalibrationOptions {
  bool estimate_tangential = true;  // estimate p1, p2 (else held at 0)
  bool estimate_k3 = true;          // estimate k3 (else held at 0); the paper estimates all five
  int min_views = 3;                // fewer usable views is an error
  int max_iterations = 200;         // Levenberg-Marquardt iterations
  double function_tolerance = 1e-12;   // relative cost change that ends the solve
  double parameter_tolerance = 1e-12;  // relative step size that ends the solve
  double corner_sigma_px = 1.0;     // corner noise used as sqrt-information (scales residuals only)
  bool compute_covariance = true;   // compute the standard deviations
  int num_threads = 1;              // Ceres threads

  bool Check(std::string* error) const;
};

// Indices into CameraCalibrationResult::std_dev.
enum CameraParameter { kFx = 0, kFy, kCx, kCy, kK1, kK2, kP1, kP2, kK3, kNumCameraParameters };
// Names in the order of CameraParameter: "fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3".
const char* CameraParameterName(int parameter);

struct CameraCalibrationResult {
  PinholeCamera camera;                // refined intrinsics and distortion (width, height of the images)
  PinholeIntrinsics initial;           // the closed-form K (eq. 6) before refinement
  // Standard deviation of each parameter (CameraParameter order; pixels for fx..cy), NaN when the
  // covariance was not computed or is singular; 0 for held parameters.
  std::array<double, kNumCameraParameters> std_dev{};
  std::vector<int> views;              // indices (into the input) of the views used
  std::vector<Rigid3d> camera_from_board;  // per used view
  std::vector<double> view_rms_px;     // per used view
  double initial_rms_px = 0.0;         // RMS with the closed-form initialisation and zero distortion
  double rms_px = 0.0;                 // RMS after refinement
  double sigma_px = 0.0;               // estimated corner noise (per coordinate) after refinement
  int num_corners = 0;                 // observations used
  int iterations = 0;                  // Levenberg-Marquardt iterations
  bool covariance_ok = false;

  std::string BriefReport() const;
};

// Calibrates one camera. `views[i]` holds the detected corners of view i in board order, or is
// empty when the board was not found there (the view is skipped). Needs >= options.min_views views.
absl::StatusOr<CameraCalibrationResult> CalibrateCamera(const BoardGeometry& board,
                                                        const std::vector<std::vector<Eigen::Vector2d>>& views,
                                                        int image_width, int image_height,
                                                        const CalibrationOptions& options = {});

// Indices into StereoCalibrationResult::relative_pose_std_dev: the angle-axis vector of
// first_from_second (radians) and its translation (board units).
enum RelativePoseParameter { kRx = 0, kRy, kRz, kTx, kTy, kTz, kNumRelativePoseParameters };

struct StereoCalibrationResult {
  CameraCalibrationResult first;    // after the joint refinement (its camera_from_board composed)
  CameraCalibrationResult second;
  Rigid3d first_from_second = Rigid3d::Identity();
  std::array<double, kNumRelativePoseParameters> relative_pose_std_dev{};
  double rms_px = 0.0;              // over the corners of both cameras
  double sigma_px = 0.0;
  int num_common_views = 0;         // views where both cameras saw the board
  int iterations = 0;
  bool covariance_ok = false;

  std::string BriefReport() const;
};

// Calibrates a rig. `first_views[i]` and `second_views[i]` are the same scene seen by the two
// cameras (either may be empty when that camera did not see the board). Each camera needs
// >= options.min_views views and at least one view must be seen by both.
absl::StatusOr<StereoCalibrationResult> CalibrateStereo(
    const BoardGeometry& board, const std::vector<std::vector<Eigen::Vector2d>>& first_views, int first_width,
    int first_height, const std::vector<std::vector<Eigen::Vector2d>>& second_views, int second_width,
    int second_height, const CalibrationOptions& options = {});

}  // namespace rgbd::calibration
