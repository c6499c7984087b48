// Bundle adjustment and pose refinement with Ceres (Tang et al. 2016, §3.3.2: Levenberg-Marquardt
// refinement of the RGB poses; the sparse bundle adjustment over all key frames).
//
// Residual (one functor per observation, ReprojectionError): for camera pose camera_from_sfm =
// (R, t) with R as an angle-axis vector, point X in the sfm frame and the observed undistorted pixel
// (u, v) of the ideal pinhole camera (fx, fy, cx, cy, fixed: intrinsics come from the calibration),
//   p = R X + t,   r = (fx p_x / p_z + cx - u,  fy p_y / p_z + cy - v)   [pixels],
// under a Huber loss of scale `huber_loss_px`. Solver: Levenberg-Marquardt (Ceres' trust region
// default), sparse Schur.
//
// Gauge (named in BundleAdjustmentGauge): the 7 DOF of a similarity are fixed by holding one camera
// constant and the translation of a second camera on its sphere (ceres::SphereManifold): with the
// fixed camera at the origin the second camera's centre keeps its distance (the first pair's
// baseline, 1 in RunIncrementalSfm).
#pragma once

#include <ceres/autodiff_cost_function.h>
#include <ceres/rotation.h>

#include <Eigen/Core>
#include <string>
#include <vector>

#include "common/geometry/camera.h"
#include "common/geometry/rigid3.h"

namespace rgbd {

// Ceres cost functor of one observation; see the header comment for the maths.
struct ReprojectionError {
  ReprojectionError(const Eigen::Vector2d& observed_pixel, const PinholeCamera& camera)
      : observed_u(observed_pixel.x()),
        observed_v(observed_pixel.y()),
        fx(camera.fx),
        fy(camera.fy),
        cx(camera.cx),
        cy(camera.cy) {}

  template <typename T>
  bool operator()(const T* rotation_angle_axis, const T* translation, const T* point, T* residual) const {
    T p[3];
    ceres::AngleAxisRotatePoint(rotation_angle_axis, point, p);
    p[0] += translation[0];
    p[1] += translation[1];
    p[2] += translation[2];
    if (!(p[2] > T(1e-12))) return false;  // behind the camera: the step is rejected
    residual[0] = T(fx) * p[0] / p[2] + T(cx) - T(observed_u);
    residual[1] = T(fy) * p[1] / p[2] + T(cy) - T(observed_v);
    return true;
  }

  // Autodiff cost (2 residuals; blocks: angle-axis 3, translation 3, point 3); the problem owns it.
  static ceres::CostFunction* Create(const Eigen::Vector2d& observed_pixel, const PinholeCamera& camera) {
    return new ceres::AutoDiffCostFunction<ReprojectionError, 2, 3, 3, 3>(
        new ReprojectionError(observed_pixel, camera));
  }

  const double observed_u;
  const double observed_v;
  const double fx, fy, cx, cy;
};

// Ceres cost functor of a prior on a camera's centre c = -R^T t (sfm frame): r = (c - c0) / sigma.
// It lets the adjustment turn the cameras freely (the images fix rotations far better than an
// odometry does) while the centres stay near their seeds within sigma, which removes the
// bas-relief drift that small baselines allow (RunSeededSfm).
struct CameraCentrePrior {
  CameraCentrePrior(const Eigen::Vector3d& centre, double sigma) : centre(centre), inverse_sigma(1.0 / sigma) {}

  template <typename T>
  bool operator()(const T* rotation_angle_axis, const T* translation, T* residual) const {
    const T inverse_rotation[3] = {-rotation_angle_axis[0], -rotation_angle_axis[1], -rotation_angle_axis[2]};
    T rotated[3];
    ceres::AngleAxisRotatePoint(inverse_rotation, translation, rotated);  // R^T t = -c
    for (int k = 0; k < 3; ++k) residual[k] = (-rotated[k] - T(centre[k])) * T(inverse_sigma);
    return true;
  }

  static ceres::CostFunction* Create(const Eigen::Vector3d& centre, double sigma) {
    return new ceres::AutoDiffCostFunction<CameraCentrePrior, 3, 3, 3>(new CameraCentrePrior(centre, sigma));
  }

  const Eigen::Vector3d centre;
  const double inverse_sigma;
};

struct BundleAdjustmentOptions {
  double huber_loss_px = 1.0;    // Huber loss scale on the pixel residuals (> 0)
  int max_num_iterations = 100;  // Levenberg-Marquardt iterations
  double function_tolerance = 1e-8;
  int num_threads = 1;
  // false: structure only (every camera held constant, the gauge is moot); BundleAdjust only.
  bool refine_poses = true;
  // > 0: every refined camera's centre gets a prior at its initial position with this standard
  // deviation (sfm units; CameraCentrePrior); 0: no prior (the gauge alone holds the model).
  double centre_prior_sigma = 0.0;

  bool Check(std::string* why) const;
};

// One observation: point `point` seen by camera `camera` at the undistorted `pixel`.
struct BundleObservation {
  int camera = 0;
  int point = 0;
  Eigen::Vector2d pixel = Eigen::Vector2d::Zero();
};

struct BundleAdjustmentGauge {
  int fixed_camera = 0;   // held constant (index into the poses); -1: none
  int scale_camera = -1;  // translation held on its sphere; -1: none
};

struct BundleAdjustmentReport {
  bool success = false;  // Ceres returned a usable solution
  int num_iterations = 0;
  int num_residuals = 0;         // 2 per observation
  double initial_rmse_px = 0.0;  // reprojection RMSE before (plain, no loss)
  double final_rmse_px = 0.0;    // and after
  std::string ceres_report;      // Ceres' BriefReport()
};

// Adjusts `camera_from_sfm` and `points` (in place) to minimise the robust reprojection error of
// `observations` under `gauge`. Cameras or points without observations are left untouched.
// With options.centre_prior_sigma > 0 each refined camera's centre is held near
// (*prior_centres)[camera] (sfm frame; parallel to camera_from_sfm), or near its initial centre when
// prior_centres is null.
BundleAdjustmentReport BundleAdjust(const std::vector<BundleObservation>& observations, const PinholeCamera& camera,
                                    const BundleAdjustmentGauge& gauge, const BundleAdjustmentOptions& options,
                                    std::vector<Rigid3d>* camera_from_sfm, std::vector<Eigen::Vector3d>* points,
                                    const std::vector<Eigen::Vector3d>* prior_centres = nullptr);

// Motion-only LM refinement of one pose against fixed points (points_in_sfm[i] seen at pixels[i]).
BundleAdjustmentReport RefinePose(const std::vector<Eigen::Vector3d>& points_in_sfm,
                                  const std::vector<Eigen::Vector2d>& pixels, const PinholeCamera& camera,
                                  const BundleAdjustmentOptions& options, Rigid3d* camera_from_sfm);

// Reprojection error (pixels) of a point in one camera; +infinity behind the camera.
double ReprojectionErrorPx(const PinholeCamera& camera, const Rigid3d& camera_from_sfm,
                           const Eigen::Vector3d& point_in_sfm, const Eigen::Vector2d& pixel);

}  // namespace rgbd
