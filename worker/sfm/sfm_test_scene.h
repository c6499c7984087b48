// Test helper (tests only): random 3D points in front of a set of cameras, projected with Gaussian
// pixel noise into the ideal pinhole camera, as Algorithm 1's tracks (exact ground truth).
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <random>
#include <vector>

#include "common/geometry/camera.h"
#include "common/geometry/rigid3.h"
#include "worker/features/false_match_rejection.h"

namespace rgbd::testing_sfm {

inline Rigid3d LookingAt(const Eigen::Vector3d& centre, const Eigen::Vector3d& target) {
  const Eigen::Vector3d z = (target - centre).normalized();
  Eigen::Vector3d x = Eigen::Vector3d::UnitY().cross(z);
  if (x.norm() < 1e-6) x = Eigen::Vector3d::UnitX();
  x.normalize();
  const Eigen::Vector3d y = z.cross(x);
  Rigid3d world_from_camera = Rigid3d::Identity();
  world_from_camera.linear().col(0) = x;
  world_from_camera.linear().col(1) = y;
  world_from_camera.linear().col(2) = z;
  world_from_camera.translation() = centre;
  return world_from_camera;
}

// Points uniformly in the box centre +- half_extent.
inline std::vector<Eigen::Vector3d> RandomPoints(int n, const Eigen::Vector3d& centre,
                                                 const Eigen::Vector3d& half_extent, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<Eigen::Vector3d> points(n);
  for (Eigen::Vector3d& p : points) p = centre + Eigen::Vector3d(u(rng), u(rng), u(rng)).cwiseProduct(half_extent);
  return points;
}

// One track per point; an observation in every camera that sees it inside the image. Depth points
// (point_in_world) are the true point plus `depth_noise_m` Gaussian noise per axis.
inline std::vector<Track> MakeTracks(const std::vector<Eigen::Vector3d>& points_in_world,
                                     const std::vector<Rigid3d>& world_from_camera, const PinholeCamera& camera,
                                     double pixel_noise, double depth_noise_m, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> pixel(0.0, pixel_noise > 0 ? pixel_noise : 1.0);
  std::normal_distribution<double> depth(0.0, depth_noise_m > 0 ? depth_noise_m : 1.0);
  std::vector<Track> tracks;
  for (const Eigen::Vector3d& point : points_in_world) {
    Track track;
    for (size_t f = 0; f < world_from_camera.size(); ++f) {
      const Eigen::Vector3d p = world_from_camera[f].inverse() * point;
      if (p.z() <= 0.1) continue;
      Eigen::Vector2d uv(camera.fx * p.x() / p.z() + camera.cx, camera.fy * p.y() / p.z() + camera.cy);
      if (uv.x() < 0 || uv.y() < 0 || uv.x() >= camera.width || uv.y() >= camera.height) continue;
      if (pixel_noise > 0) uv += Eigen::Vector2d(pixel(rng), pixel(rng));
      TrackObservation o;
      o.frame = static_cast<int>(f);
      o.pixel = uv;
      o.has_point = true;
      o.point_in_world = point;
      if (depth_noise_m > 0) o.point_in_world += Eigen::Vector3d(depth(rng), depth(rng), depth(rng));
      track.observations.push_back(o);
    }
    if (track.observations.size() < 2) continue;
    track.has_point = true;
    track.point_from_depth = true;
    track.point_in_world = point;
    if (depth_noise_m > 0) track.point_in_world += Eigen::Vector3d(depth(rng), depth(rng), depth(rng)) / 2.0;
    tracks.push_back(track);
  }
  return tracks;
}

// Angle between two rotations, degrees.
inline double RotationErrorDeg(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  return Eigen::AngleAxisd(a.transpose() * b).angle() * 180.0 / M_PI;
}

inline double AngleBetweenDeg(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b)) * 180.0 / M_PI;
}

}  // namespace rgbd::testing_sfm
