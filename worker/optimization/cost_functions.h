// Ceres residuals of the joint pose optimization (Tang et al. 2016, §3.4.2, eq. 11-13), one functor
// per residual (STYLE.md #7, after Ceres' examples/slam/pose_graph_3d).
//
// Pose parameterisation, for every frame k: the unit quaternion q_k of world_from_camera_k's
// rotation R_k (4 doubles in Eigen's storage order x, y, z, w; ceres::EigenQuaternionManifold) and
// its translation t_k (3 doubles, metres, world frame): p_world = R_k p_camera + t_k.
#pragma once

#include <ceres/autodiff_cost_function.h>
#include <ceres/cost_function.h>
#include <ceres/rotation.h>
#include <ceres/sized_cost_function.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cmath>

#include "common/geometry/camera.h"
#include "common/geometry/rigid3.h"

namespace rgbd {

// One pose's parameter blocks as Ceres sees them (the parameterisation above).
struct PoseBlock {
  double rotation[4];  // Eigen quaternion storage: x, y, z, w
  double translation[3];
};

inline PoseBlock ToBlock(const Rigid3d& pose) {
  PoseBlock block;
  Eigen::Map<Eigen::Quaterniond>(block.rotation) = Eigen::Quaterniond(pose.rotation()).normalized();
  Eigen::Map<Eigen::Vector3d>(block.translation) = pose.translation();
  return block;
}

inline Rigid3d FromBlock(const PoseBlock& block) {
  return MakeRigid3d(Eigen::Map<const Eigen::Quaterniond>(block.rotation).normalized(),
                     Eigen::Map<const Eigen::Vector3d>(block.translation));
}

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

// The camera point of a world landmark l in a camera rigidly attached to the pose (q, t) =
// world_from_pose by the fixed pose_from_camera = (R_o, t_o): p = R_o^T (R^T (l - t) - t_o).
template <typename T>
Eigen::Matrix<T, 3, 1> LandmarkInAttachedCamera(const T* const rotation, const T* const translation,
                                                const T* const landmark,
                                                const Eigen::Matrix3d& pose_from_camera_rotation,
                                                const Eigen::Vector3d& pose_from_camera_translation) {
  const Eigen::Map<const Eigen::Quaternion<T>> q(rotation);
  const Eigen::Map<const Eigen::Matrix<T, 3, 1>> t(translation);
  const Eigen::Map<const Eigen::Matrix<T, 3, 1>> l(landmark);
  const Eigen::Matrix<T, 3, 1> in_pose = q.conjugate() * (l - t);
  return pose_from_camera_rotation.transpose().cast<T>() * (in_pose - pose_from_camera_translation.cast<T>());
}

// Reprojection of a track's landmark into the colour camera at the instant its row was read (the
// RGB half of the joint problem, docs/optimization.md "Joint RGB-D refinement"). The unknown pose
// is the depth camera at the depth image's instant, world_from_depth; the colour camera at the colour
// timestamp is world_from_depth * depth_from_color_time (fixed per frame: the calibration's
// depth_from_color and the small motion between the two instants, from the initial poses). A
// rolling shutter reads row v at s = row_offset * readout seconds after that timestamp, row_offset =
// (v - cy) / height and readout (one parameter, seconds) the time from the first to the last row;
// the camera then has moved by Exp(s xi), xi = (omega, velocity) its twist per second in its own
// frame (fixed, from the initial poses), i.e. to first order the point is R(-s omega) (p - s velocity).
//
//   r = ( pi(p_row) - pixel ) / sigma_px,   pi the ideal pinhole
// What a colour reprojection residual fixes per observation (shared by the automatic and the analytic
// form below).
struct ColorObservationModel {
  ColorObservationModel(const Eigen::Vector2d& pixel, const Rigid3d& depth_from_color_time, const PinholeCamera& camera,
                        double sigma_px, double row_offset, const Eigen::Vector3d& angular_velocity,
                        const Eigen::Vector3d& velocity)
      : pixel(pixel),
        offset_rotation(depth_from_color_time.rotation()),
        offset_translation(depth_from_color_time.translation()),
        fx(camera.fx),
        fy(camera.fy),
        cx(camera.cx),
        cy(camera.cy),
        inverse_sigma(1.0 / sigma_px),
        row_offset(row_offset),
        angular_velocity(angular_velocity),
        velocity(velocity) {}

  const Eigen::Vector2d pixel;
  const Eigen::Matrix3d offset_rotation;  // R_o of depth_from_color_time
  const Eigen::Vector3d offset_translation;
  const double fx, fy, cx, cy, inverse_sigma;
  const double row_offset;                 // (v - cy) / height
  const Eigen::Vector3d angular_velocity;  // rad/s, colour camera frame
  const Eigen::Vector3d velocity;          // m/s, colour camera frame
};

class ColorReprojectionError {
 public:
  ColorReprojectionError(const Eigen::Vector2d& pixel, const Rigid3d& depth_from_color_time,
                         const PinholeCamera& camera, double sigma_px, double row_offset,
                         const Eigen::Vector3d& angular_velocity, const Eigen::Vector3d& velocity)
      : m_(pixel, depth_from_color_time, camera, sigma_px, row_offset, angular_velocity, velocity) {}

  template <typename T>
  bool operator()(const T* const rotation, const T* const translation, const T* const landmark, const T* const readout,
                  T* residual) const {
    const Eigen::Matrix<T, 3, 1> p =
        LandmarkInAttachedCamera(rotation, translation, landmark, m_.offset_rotation, m_.offset_translation);
    const T s = T(m_.row_offset) * readout[0];
    const Eigen::Matrix<T, 3, 1> moved = p - s * m_.velocity.cast<T>();
    const Eigen::Matrix<T, 3, 1> turn = -s * m_.angular_velocity.cast<T>();
    T p_row[3];
    ceres::AngleAxisRotatePoint(turn.data(), moved.data(), p_row);
    if (!(p_row[2] > T(1e-6))) return false;  // behind the camera: this evaluation is invalid
    residual[0] = (T(m_.fx) * p_row[0] / p_row[2] + T(m_.cx) - T(m_.pixel.x())) * T(m_.inverse_sigma);
    residual[1] = (T(m_.fy) * p_row[1] / p_row[2] + T(m_.cy) - T(m_.pixel.y())) * T(m_.inverse_sigma);
    return true;
  }

  // The automatic-differentiation form (the reference the analytic one is tested against).
  static ceres::CostFunction* Create(const Eigen::Vector2d& pixel, const Rigid3d& depth_from_color_time,
                                     const PinholeCamera& camera, double sigma_px, double row_offset,
                                     const Eigen::Vector3d& angular_velocity, const Eigen::Vector3d& velocity) {
    return new ceres::AutoDiffCostFunction<ColorReprojectionError, 2, 4, 3, 3, 1>(new ColorReprojectionError(
        pixel, depth_from_color_time, camera, sigma_px, row_offset, angular_velocity, velocity));
  }

 private:
  const ColorObservationModel m_;
};

// ColorReprojectionError with hand-written Jacobians: the same residual, for the joint refinement's
// hot loop. perf on depth_refinement_benchmark put 44 % of the solve in the automatic
// differentiation of ColorReprojectionError (ceres::Jet<double, 11>) (docs/optimization.md). The
// chain, with R = R(q), A = R(-s omega) and p_row = A (p - s velocity):
//   p = R_o^T (R^T (l - t) - t_o)
//   d p / d l = R_o^T R^T,   d p / d t = -R_o^T R^T,
//   d p / d delta = 2 R_o^T R^T [l - t]_x   for Ceres's EigenQuaternionManifold, whose Plus(q, delta)
//     is [sin|delta| delta/|delta|, cos|delta|] * q: a rotation by 2 delta on the LEFT of R;
//     the ambient (4-column) Jacobian is J_delta P^T, where P is the manifold's PlusJacobian at q
//     (P^T P = I for a unit q, so Ceres's J_ambient P gives back J_delta);
//   d p_row / d p = A,   d p_row / d s = -[omega]_x p_row - A velocity,   s = row_offset * readout;
//   d r / d p_row = (1 / sigma) [fx / z, 0, -fx x / z^2; 0, fy / z, -fy y / z^2].
class ColorReprojectionCost final : public ceres::SizedCostFunction<2, 4, 3, 3, 1> {
 public:
  ColorReprojectionCost(const Eigen::Vector2d& pixel, const Rigid3d& depth_from_color_time, const PinholeCamera& camera,
                        double sigma_px, double row_offset, const Eigen::Vector3d& angular_velocity,
                        const Eigen::Vector3d& velocity)
      : m_(pixel, depth_from_color_time, camera, sigma_px, row_offset, angular_velocity, velocity),
        offset_rotation_t_(m_.offset_rotation.transpose()) {}

  bool Evaluate(double const* const* parameters, double* residuals, double** jacobians) const override {
    const Eigen::Map<const Eigen::Quaterniond> q(parameters[0]);
    const Eigen::Map<const Eigen::Vector3d> t(parameters[1]);
    const Eigen::Map<const Eigen::Vector3d> l(parameters[2]);
    const double readout = parameters[3][0];
    const Eigen::Matrix3d Rt = q.toRotationMatrix().transpose();
    const Eigen::Vector3d l_minus_t = l - t;
    const Eigen::Matrix3d camera_from_world = offset_rotation_t_ * Rt;  // R_o^T R^T
    const Eigen::Vector3d p = camera_from_world * l_minus_t - offset_rotation_t_ * m_.offset_translation;
    const double s = m_.row_offset * readout;
    const Eigen::Vector3d turn = -s * m_.angular_velocity;
    const double angle = turn.norm();
    const Eigen::Matrix3d A =
        angle > 0 ? Eigen::AngleAxisd(angle, turn / angle).toRotationMatrix() : Eigen::Matrix3d::Identity();
    const Eigen::Vector3d p_row = A * (p - s * m_.velocity);
    if (!(p_row.z() > 1e-6)) return false;  // behind the camera: this evaluation is invalid
    const double inv_z = 1.0 / p_row.z();
    residuals[0] = (m_.fx * p_row.x() * inv_z + m_.cx - m_.pixel.x()) * m_.inverse_sigma;
    residuals[1] = (m_.fy * p_row.y() * inv_z + m_.cy - m_.pixel.y()) * m_.inverse_sigma;
    if (jacobians == nullptr) return true;

    Eigen::Matrix<double, 2, 3> dr_dprow;
    dr_dprow << m_.fx * inv_z, 0.0, -m_.fx * p_row.x() * inv_z * inv_z, 0.0, m_.fy * inv_z,
        -m_.fy * p_row.y() * inv_z * inv_z;
    dr_dprow *= m_.inverse_sigma;
    const Eigen::Matrix<double, 2, 3> dr_dp = dr_dprow * A;
    const Eigen::Matrix<double, 2, 3> dr_dl = dr_dp * camera_from_world;
    if (jacobians[0] != nullptr) {
      Eigen::Matrix3d skew;
      skew << 0.0, -l_minus_t.z(), l_minus_t.y(), l_minus_t.z(), 0.0, -l_minus_t.x(), -l_minus_t.y(), l_minus_t.x(),
          0.0;
      const Eigen::Matrix<double, 2, 3> dr_ddelta = 2.0 * dr_dl * skew;
      // PlusJacobian of EigenQuaternionManifold at q (rows x, y, z, w; columns delta).
      const double x = q.x(), y = q.y(), z = q.z(), w = q.w();
      Eigen::Matrix<double, 4, 3> P;
      P << w, z, -y, -z, w, x, y, -x, w, -x, -y, -z;
      Eigen::Map<Eigen::Matrix<double, 2, 4, Eigen::RowMajor>> j_rotation(jacobians[0]);
      j_rotation = dr_ddelta * P.transpose();
    }
    if (jacobians[1] != nullptr) {
      Eigen::Map<Eigen::Matrix<double, 2, 3, Eigen::RowMajor>> j_translation(jacobians[1]);
      j_translation = -dr_dl;
    }
    if (jacobians[2] != nullptr) {
      Eigen::Map<Eigen::Matrix<double, 2, 3, Eigen::RowMajor>> j_landmark(jacobians[2]);
      j_landmark = dr_dl;
    }
    if (jacobians[3] != nullptr) {
      const Eigen::Vector3d dprow_ds = -m_.angular_velocity.cross(p_row) - A * m_.velocity;
      Eigen::Map<Eigen::Vector2d> j_readout(jacobians[3]);
      j_readout = m_.row_offset * (dr_dprow * dprow_ds);
    }
    return true;
  }

 private:
  const ColorObservationModel m_;
  const Eigen::Matrix3d offset_rotation_t_;  // R_o^T
};

// The depth half of the joint problem: the landmark's depth in the camera that took the depth image
// (at the depth instant, world_from_depth * depth_from_sensor with depth_from_sensor fixed: the
// frame the key point's depth point is expressed in) against the measured depth z,
//
//   r = ( p.z - z ) / sigma_z,   sigma_z = Khoshelham & Elberink (2012) 1.43e-3 z^2 (floored).
//
// Only the range: the direction of the ray is the reprojection's (at the right instant).
class DepthRangeError {
 public:
  DepthRangeError(double measured_z, const Rigid3d& depth_from_sensor, double sigma_z)
      : measured_z_(measured_z),
        offset_rotation_(depth_from_sensor.rotation()),
        offset_translation_(depth_from_sensor.translation()),
        inverse_sigma_(1.0 / sigma_z) {}

  template <typename T>
  bool operator()(const T* const rotation, const T* const translation, const T* const landmark, T* residual) const {
    const Eigen::Matrix<T, 3, 1> p =
        LandmarkInAttachedCamera(rotation, translation, landmark, offset_rotation_, offset_translation_);
    residual[0] = (p.z() - T(measured_z_)) * T(inverse_sigma_);
    return true;
  }

  static ceres::CostFunction* Create(double measured_z, const Rigid3d& depth_from_sensor, double sigma_z) {
    return new ceres::AutoDiffCostFunction<DepthRangeError, 1, 4, 3, 3>(
        new DepthRangeError(measured_z, depth_from_sensor, sigma_z));
  }

 private:
  const double measured_z_;
  const Eigen::Matrix3d offset_rotation_;
  const Eigen::Vector3d offset_translation_;
  const double inverse_sigma_;
};

// A switchable loop-closure pair (Suenderhauf & Protzel 2012, "Switchable constraints for robust
// pose graph SLAM"): eq. 12's PointMatchError scaled by the loop's switch s in [0, 1], one switch
// per loop edge shared by all its pairs,
//
//   r = s * L * ( (R_a p_a + t_a) - (R_b p_b + t_b) ).
//
// With the switch prior below the solver can turn off a loop that the rest of the problem
// contradicts, at a bounded price, instead of bending the map to it.
class SwitchedPointMatchError {
 public:
  SwitchedPointMatchError(const Eigen::Vector3d& point_in_a, const Eigen::Vector3d& point_in_b,
                          const Eigen::Matrix3d& sqrt_information)
      : match_(point_in_a, point_in_b, sqrt_information) {}

  template <typename T>
  bool operator()(const T* const rotation_a, const T* const translation_a, const T* const rotation_b,
                  const T* const translation_b, const T* const switch_value, T* residual) const {
    if (!match_(rotation_a, translation_a, rotation_b, translation_b, residual)) return false;
    for (int k = 0; k < 3; ++k) residual[k] *= switch_value[0];
    return true;
  }

  static ceres::CostFunction* Create(const Eigen::Vector3d& point_in_a, const Eigen::Vector3d& point_in_b,
                                     const Eigen::Matrix3d& sqrt_information) {
    return new ceres::AutoDiffCostFunction<SwitchedPointMatchError, 3, 4, 3, 4, 3, 1>(
        new SwitchedPointMatchError(point_in_a, point_in_b, sqrt_information));
  }

 private:
  const PointMatchError match_;
};

// The prior that keeps a loop's switch on: r = sqrt(weight) * (1 - s). Its weight is set against the
// loop's own expected cost (docs/optimization.md "Loop edges").
class SwitchPriorError {
 public:
  explicit SwitchPriorError(double weight) : sqrt_weight_(std::sqrt(weight)) {}
  template <typename T>
  bool operator()(const T* const switch_value, T* residual) const {
    residual[0] = T(sqrt_weight_) * (T(1.0) - switch_value[0]);
    return true;
  }
  static ceres::CostFunction* Create(double weight) {
    return new ceres::AutoDiffCostFunction<SwitchPriorError, 1, 1>(new SwitchPriorError(weight));
  }

 private:
  const double sqrt_weight_;
};

}  // namespace rgbd
