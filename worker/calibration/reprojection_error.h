// Ceres residuals of the calibration's bundle adjustment (Tang et al. 2016, §3.2, eq. 7).
//
// Parameter blocks (all double arrays):
//   intrinsics[4]   = (fx, fy, cx, cy) in pixels (eq. 1, K without skew)
//   distortion[5]   = (k1, k2, p1, p2, k3), OpenCV's order (eq. 2)
//   pose[6]         = (rx, ry, rz, tx, ty, tz): angle-axis rotation (radians) and translation (board
//                     units) of a rigid transform <to>_from_<from>, p_to = R(r) p_from + t
//
// The projection of a board corner P (board frame, z = 0) is, with X = camera_from_board * P,
//   x = X_x / X_z, y = X_y / X_z, r^2 = x^2 + y^2, radial = 1 + k1 r^2 + k2 r^4 + k3 r^6
//   x_d = x radial + 2 p1 x y + p2 (r^2 + 2 x^2),  y_d = y radial + p1 (r^2 + 2 y^2) + 2 p2 x y
//   u = fx x_d + cx,  v = fy y_d + cy
// (the same model as rgbd::PinholeCamera::Project), and the residual is
//   e = sqrt_information * ((u, v) - observed_pixel)     [2 values, pixels * sqrt_information]
// Eq. 7 is the sum of |e|^2 over all corners m, views n and both cameras.
#pragma once

#include <ceres/autodiff_cost_function.h>
#include <ceres/rotation.h>
#include <Eigen/Core>

namespace rgbd::calibration {

// Applies pose (angle-axis + translation, 6 values) to a point.
template <typename T>
void TransformPoint(const T* pose, const T* point, T* transformed) {
  ceres::AngleAxisRotatePoint(pose, point, transformed);
  transformed[0] += pose[3];
  transformed[1] += pose[4];
  transformed[2] += pose[5];
}

// Projects a camera-frame point to pixels with eq. 1-2.
template <typename T>
void ProjectWithDistortion(const T* intrinsics, const T* distortion, const T* point_in_camera, T* pixel) {
  const T x = point_in_camera[0] / point_in_camera[2];
  const T y = point_in_camera[1] / point_in_camera[2];
  const T& k1 = distortion[0];
  const T& k2 = distortion[1];
  const T& p1 = distortion[2];
  const T& p2 = distortion[3];
  const T& k3 = distortion[4];
  const T r2 = x * x + y * y;
  const T radial = T(1.0) + r2 * (k1 + r2 * (k2 + r2 * k3));
  const T x_distorted = x * radial + T(2.0) * p1 * x * y + p2 * (r2 + T(2.0) * x * x);
  const T y_distorted = y * radial + p1 * (r2 + T(2.0) * y * y) + T(2.0) * p2 * x * y;
  pixel[0] = intrinsics[0] * x_distorted + intrinsics[2];
  pixel[1] = intrinsics[1] * y_distorted + intrinsics[3];
}

// A corner seen by the camera whose pose relative to the board is a parameter (camera_from_board).
// Parameter blocks: intrinsics[4], distortion[5], camera_from_board[6]. Residuals: 2.
class BoardReprojectionError {
 public:
  BoardReprojectionError(const Eigen::Vector2d& observed_pixel, const Eigen::Vector3d& point_in_board,
                         double sqrt_information)
      : observed_pixel_(observed_pixel), point_in_board_(point_in_board), sqrt_information_(sqrt_information) {}

  template <typename T>
  bool operator()(const T* intrinsics, const T* distortion, const T* camera_from_board, T* residuals) const {
    const T point_in_board[3] = {T(point_in_board_.x()), T(point_in_board_.y()), T(point_in_board_.z())};
    T point_in_camera[3];
    TransformPoint(camera_from_board, point_in_board, point_in_camera);
    T pixel[2];
    ProjectWithDistortion(intrinsics, distortion, point_in_camera, pixel);
    residuals[0] = T(sqrt_information_) * (pixel[0] - T(observed_pixel_.x()));
    residuals[1] = T(sqrt_information_) * (pixel[1] - T(observed_pixel_.y()));
    return true;
  }

  static ceres::CostFunction* Create(const Eigen::Vector2d& observed_pixel, const Eigen::Vector3d& point_in_board,
                                     double sqrt_information = 1.0) {
    return new ceres::AutoDiffCostFunction<BoardReprojectionError, 2, 4, 5, 6>(
        new BoardReprojectionError(observed_pixel, point_in_board, sqrt_information));
  }

 private:
  const Eigen::Vector2d observed_pixel_;  // pixels
  const Eigen::Vector3d point_in_board_;  // board units, z = 0
  const double sqrt_information_;         // 1 / sigma of the corner, 1 / pixels
};

// A corner seen by a second camera rigidly attached to a reference camera: the board pose is a
// parameter in the reference camera's frame (reference_from_board) and the rig's relative pose
// (camera_from_reference) is shared by all views, so
//   camera_from_board = camera_from_reference * reference_from_board.
// This is the second term of eq. 7 in the joint colour + IR problem.
// Parameter blocks: intrinsics[4], distortion[5], reference_from_board[6], camera_from_reference[6].
class RigReprojectionError {
 public:
  RigReprojectionError(const Eigen::Vector2d& observed_pixel, const Eigen::Vector3d& point_in_board,
                       double sqrt_information)
      : observed_pixel_(observed_pixel), point_in_board_(point_in_board), sqrt_information_(sqrt_information) {}

  template <typename T>
  bool operator()(const T* intrinsics, const T* distortion, const T* reference_from_board,
                  const T* camera_from_reference, T* residuals) const {
    const T point_in_board[3] = {T(point_in_board_.x()), T(point_in_board_.y()), T(point_in_board_.z())};
    T point_in_reference[3];
    TransformPoint(reference_from_board, point_in_board, point_in_reference);
    T point_in_camera[3];
    TransformPoint(camera_from_reference, point_in_reference, point_in_camera);
    T pixel[2];
    ProjectWithDistortion(intrinsics, distortion, point_in_camera, pixel);
    residuals[0] = T(sqrt_information_) * (pixel[0] - T(observed_pixel_.x()));
    residuals[1] = T(sqrt_information_) * (pixel[1] - T(observed_pixel_.y()));
    return true;
  }

  static ceres::CostFunction* Create(const Eigen::Vector2d& observed_pixel, const Eigen::Vector3d& point_in_board,
                                     double sqrt_information = 1.0) {
    return new ceres::AutoDiffCostFunction<RigReprojectionError, 2, 4, 5, 6, 6>(
        new RigReprojectionError(observed_pixel, point_in_board, sqrt_information));
  }

 private:
  const Eigen::Vector2d observed_pixel_;  // pixels
  const Eigen::Vector3d point_in_board_;  // board units, z = 0
  const double sqrt_information_;         // 1 / sigma of the corner, 1 / pixels
};

}  // namespace rgbd::calibration
