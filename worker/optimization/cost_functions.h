// Ceres residuals of the joint pose optimization (Tang et al. 2016, §3.4.2, eq. 11-13), one functor
// per residual (STYLE.md #7, after Ceres' examples/slam/pose_graph_3d).
//
// Pose parameterisation, for every frame k: the unit quaternion q_k of world_from_camera_k's
// rotation R_k (4 doubles in Eigen's storage order x, y, z, w; ceres::EigenQuaternionManifold) and
// its translation t_k (3 doubles, metres, world frame): p_world = R_k p_camera + t_k.
#pragma once

#include <ceres/autodiff_cost_function.h>
#include <ceres/cost_function.h>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "common/geometry/rigid3.h"

namespace rgbd {

// Eq. 12: the discrepancy of one feature match seen with depth in frames a and b,
//
//   r = L * ( (R_a p_a + t_a) - (R_b p_b + t_b) )                    (3-vector, whitened)
//
// with p_a, p_b the match's 3D points in each camera's frame (metres, from the depth) and L the
// 3x3 square root of the information matrix (L^T L = Sigma^-1), where Sigma is the covariance of
// the world-frame difference, R_a Sigma_a R_a^T + R_b Sigma_b R_b^T, evaluated once at the initial
// rotations (PointPairSqrtInformation in joint_optimization.h). Summed as squares under a robust
// loss this is eq. 13 read as least squares (docs/PAPER_NOTES.md).
class PointMatchError {
 public:
  PointMatchError(const Eigen::Vector3d& point_in_a, const Eigen::Vector3d& point_in_b,
                  const Eigen::Matrix3d& sqrt_information)
      : point_in_a_(point_in_a), point_in_b_(point_in_b), sqrt_information_(sqrt_information) {}

  template <typename T>
  bool operator()(const T* const rotation_a, const T* const translation_a, const T* const rotation_b,
                  const T* const translation_b, T* residual_ptr) const {
    const Eigen::Map<const Eigen::Quaternion<T>> q_a(rotation_a);
    const Eigen::Map<const Eigen::Matrix<T, 3, 1>> t_a(translation_a);
    const Eigen::Map<const Eigen::Quaternion<T>> q_b(rotation_b);
    const Eigen::Map<const Eigen::Matrix<T, 3, 1>> t_b(translation_b);
    const Eigen::Matrix<T, 3, 1> world_a = q_a * point_in_a_.cast<T>() + t_a;
    const Eigen::Matrix<T, 3, 1> world_b = q_b * point_in_b_.cast<T>() + t_b;
    Eigen::Map<Eigen::Matrix<T, 3, 1>> residual(residual_ptr);
    residual = sqrt_information_.cast<T>() * (world_a - world_b);
    return true;
  }

  static ceres::CostFunction* Create(const Eigen::Vector3d& point_in_a, const Eigen::Vector3d& point_in_b,
                                     const Eigen::Matrix3d& sqrt_information) {
    return new ceres::AutoDiffCostFunction<PointMatchError, 3, 4, 3, 4, 3>(
        new PointMatchError(point_in_a, point_in_b, sqrt_information));
  }

 private:
  const Eigen::Vector3d point_in_a_;
  const Eigen::Vector3d point_in_b_;
  const Eigen::Matrix3d sqrt_information_;
};

// A relative-pose prior between frames a and b from the ICP odometry: the measured a_from_b =
// (q_m, t_m) against the estimate a_from_b_est = world_from_a^-1 * world_from_b,
//
//   q_ab = q_a^-1 q_b,   t_ab = R_a^T (t_b - t_a),
//   r = L * [ t_ab - t_m ;  2 vec(q_m^-1 q_ab) ]                     (6-vector, whitened)
//
// (translation error in metres in frame a; rotation error ~ the small angle-axis vector, radians),
// L the 6x6 square root of the edge's information matrix.
class RelativePoseError {
 public:
  RelativePoseError(const Rigid3d& a_from_b, const Eigen::Matrix<double, 6, 6>& sqrt_information)
      : rotation_measured_(Eigen::Quaterniond(a_from_b.rotation()).normalized()),
        translation_measured_(a_from_b.translation()),
        sqrt_information_(sqrt_information) {}

  template <typename T>
  bool operator()(const T* const rotation_a, const T* const translation_a, const T* const rotation_b,
                  const T* const translation_b, T* residual_ptr) const {
    const Eigen::Map<const Eigen::Quaternion<T>> q_a(rotation_a);
    const Eigen::Map<const Eigen::Matrix<T, 3, 1>> t_a(translation_a);
    const Eigen::Map<const Eigen::Quaternion<T>> q_b(rotation_b);
    const Eigen::Map<const Eigen::Matrix<T, 3, 1>> t_b(translation_b);
    const Eigen::Quaternion<T> q_a_inverse = q_a.conjugate();
    const Eigen::Quaternion<T> q_ab = q_a_inverse * q_b;
    const Eigen::Matrix<T, 3, 1> t_ab = q_a_inverse * (t_b - t_a);
    const Eigen::Quaternion<T> delta_q = rotation_measured_.template cast<T>().conjugate() * q_ab;
    Eigen::Matrix<T, 6, 1> error;
    error.template head<3>() = t_ab - translation_measured_.template cast<T>();
    error.template tail<3>() = T(2.0) * delta_q.vec();
    Eigen::Map<Eigen::Matrix<T, 6, 1>> residual(residual_ptr);
    residual = sqrt_information_.template cast<T>() * error;
    return true;
  }

  static ceres::CostFunction* Create(const Rigid3d& a_from_b, const Eigen::Matrix<double, 6, 6>& sqrt_information) {
    return new ceres::AutoDiffCostFunction<RelativePoseError, 6, 4, 3, 4, 3>(
        new RelativePoseError(a_from_b, sqrt_information));
  }

 private:
  const Eigen::Quaterniond rotation_measured_;
  const Eigen::Vector3d translation_measured_;
  const Eigen::Matrix<double, 6, 6> sqrt_information_;
};

}  // namespace rgbd
