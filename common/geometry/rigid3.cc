#include "common/geometry/rigid3.h"

#include <algorithm>
#include <cmath>

namespace rgbd {

Rigid3d MakeRigid3d(const Eigen::Quaterniond& rotation, const Eigen::Vector3d& translation) {
  Rigid3d transform = Rigid3d::Identity();
  transform.linear() = rotation.normalized().toRotationMatrix();
  transform.translation() = translation;
  return transform;
}

double RotationAngleDeg(const Rigid3d& transform) {
  const double cos_angle = std::clamp((transform.linear().trace() - 1.0) / 2.0, -1.0, 1.0);
  return std::acos(cos_angle) * 180.0 / M_PI;
}

Rigid3d ExpSe3(const Eigen::Matrix<double, 6, 1>& twist) {
  const Eigen::Vector3d omega = twist.head<3>();
  const Eigen::Vector3d upsilon = twist.tail<3>();
  const double theta = omega.norm();
  Eigen::Matrix3d omega_hat;
  omega_hat << 0, -omega.z(), omega.y(), omega.z(), 0, -omega.x(), -omega.y(), omega.x(), 0;
  Eigen::Matrix3d rotation;
  Eigen::Matrix3d left_jacobian;
  if (theta < 1e-10) {
    rotation = Eigen::Matrix3d::Identity() + omega_hat;
    left_jacobian = Eigen::Matrix3d::Identity() + 0.5 * omega_hat;
  } else {
    const double a = std::sin(theta) / theta;
    const double b = (1.0 - std::cos(theta)) / (theta * theta);
    const double c = (1.0 - a) / (theta * theta);
    rotation = Eigen::Matrix3d::Identity() + a * omega_hat + b * omega_hat * omega_hat;
    left_jacobian = Eigen::Matrix3d::Identity() + b * omega_hat + c * omega_hat * omega_hat;
  }
  Rigid3d transform = Rigid3d::Identity();
  transform.linear() = rotation;
  transform.translation() = left_jacobian * upsilon;
  return transform;
}

Rigid3d Orthonormalized(const Rigid3d& transform) {
  Rigid3d result = transform;
  result.linear() = Eigen::Quaterniond(transform.linear()).normalized().toRotationMatrix();
  return result;
}

}  // namespace rgbd
