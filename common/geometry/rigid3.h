// Rigid transforms with named directions.
//
// Every pose in this project is an Eigen::Isometry3d named `<to>_from_<from>`:
// `world_from_camera` maps a point in camera coordinates to world coordinates
// (p_world = world_from_camera * p_camera). This is the TUM ground-truth convention and the
// reading of the paper's eq. 10 (camera to reference frame). Never `T`, `Tcw` or `extrinsic`.
#pragma once

#include <Eigen/Geometry>

namespace rgbd {

using Rigid3d = Eigen::Isometry3d;

// Builds a rigid transform from a translation and a unit quaternion (w, x, y, z order in Eigen).
Rigid3d MakeRigid3d(const Eigen::Quaterniond& rotation, const Eigen::Vector3d& translation);

// Rotation angle of a rigid transform, in degrees (the angle of its axis-angle form, in [0, 180]).
double RotationAngleDeg(const Rigid3d& transform);

// Exponential map of se(3) with the twist ordered (rx, ry, rz, tx, ty, tz): rotation by the
// axis-angle vector (rx, ry, rz) and translation by the SE(3) left Jacobian times (tx, ty, tz).
// Used by the odometry's Gauss-Newton updates.
Rigid3d ExpSe3(const Eigen::Matrix<double, 6, 1>& twist);

// Removes the numerical drift of a composed rotation (re-orthonormalises via a quaternion).
Rigid3d Orthonormalized(const Rigid3d& transform);

}  // namespace rgbd
