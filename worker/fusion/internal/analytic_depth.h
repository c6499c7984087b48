// Internal test helper: exact depth images of simple analytic scenes (planes, axis-aligned boxes,
// spheres) for the unit tests of fusion, meshing and export. Header-only, no dependency beyond
// Eigen and OpenCV core.
#pragma once

#include <cmath>
#include <limits>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "common/geometry/camera.h"
#include "common/geometry/rigid3.h"

namespace rgbd::internal {

// A scene made of planes n . x = offset (n unit, world frame), solid axis-aligned boxes and solid
// spheres; a ray hits the nearest surface in front of the camera.
struct AnalyticScene {
  struct Plane {
    Eigen::Vector3d normal;
    double offset = 0.0;
  };
  struct Box {
    Eigen::Vector3d min_corner, max_corner;
  };
  struct Sphere {
    Eigen::Vector3d center;
    double radius = 0.0;
  };
  std::vector<Plane> planes;
  std::vector<Box> boxes;
  std::vector<Sphere> spheres;

  // Ray parameter s (distance along the unit direction) of the first hit, or +inf.
  double Cast(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction) const {
    double best = std::numeric_limits<double>::infinity();
    for (const Plane& plane : planes) {
      const double denominator = plane.normal.dot(direction);
      if (std::abs(denominator) < 1e-12) continue;
      const double s = (plane.offset - plane.normal.dot(origin)) / denominator;
      if (s > 1e-9 && s < best) best = s;
    }
    for (const Box& box : boxes) {
      double s_near = -std::numeric_limits<double>::infinity();
      double s_far = std::numeric_limits<double>::infinity();
      bool miss = false;
      for (int axis = 0; axis < 3 && !miss; ++axis) {
        if (std::abs(direction[axis]) < 1e-12) {
          if (origin[axis] < box.min_corner[axis] || origin[axis] > box.max_corner[axis]) miss = true;
          continue;
        }
        double s0 = (box.min_corner[axis] - origin[axis]) / direction[axis];
        double s1 = (box.max_corner[axis] - origin[axis]) / direction[axis];
        if (s0 > s1) std::swap(s0, s1);
        s_near = std::max(s_near, s0);
        s_far = std::min(s_far, s1);
      }
      if (!miss && s_near <= s_far && s_near > 1e-9 && s_near < best) best = s_near;
    }
    for (const Sphere& sphere : spheres) {
      const Eigen::Vector3d offset = origin - sphere.center;
      const double b = offset.dot(direction);
      const double c = offset.squaredNorm() - sphere.radius * sphere.radius;
      const double discriminant = b * b - c;
      if (discriminant < 0) continue;
      const double s = -b - std::sqrt(discriminant);
      if (s > 1e-9 && s < best) best = s;
    }
    return best;
  }

  // Unsigned distance from a point to the nearest surface.
  double Distance(const Eigen::Vector3d& point) const {
    double best = std::numeric_limits<double>::infinity();
    for (const Plane& plane : planes) best = std::min(best, std::abs(plane.normal.dot(point) - plane.offset));
    for (const Box& box : boxes) {
      const Eigen::Vector3d center = 0.5 * (box.min_corner + box.max_corner);
      const Eigen::Vector3d half = 0.5 * (box.max_corner - box.min_corner);
      const Eigen::Vector3d q = (point - center).cwiseAbs() - half;
      const double outside = q.cwiseMax(0.0).norm();
      const double inside = std::min(q.maxCoeff(), 0.0);
      best = std::min(best, std::abs(outside + inside));
    }
    for (const Sphere& sphere : spheres) {
      best = std::min(best, std::abs((point - sphere.center).norm() - sphere.radius));
    }
    return best;
  }

  // Depth image (CV_32FC1, metres along the optical axis, 0 = no hit or beyond max_depth).
  cv::Mat RenderDepth(const PinholeCamera& camera, const Rigid3d& world_from_camera,
                      double max_depth = 10.0) const {
    cv::Mat depth(camera.height, camera.width, CV_32FC1, cv::Scalar(0));
    const Eigen::Vector3d origin = world_from_camera.translation();
    for (int v = 0; v < camera.height; ++v) {
      for (int u = 0; u < camera.width; ++u) {
        const Eigen::Vector3d ray((u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, 1.0);
        const Eigen::Vector3d direction = world_from_camera.linear() * ray.normalized();
        const double s = Cast(origin, direction);
        if (!std::isfinite(s)) continue;
        const double z = s / ray.norm();
        if (z <= max_depth) depth.at<float>(v, u) = static_cast<float>(z);
      }
    }
    return depth;
  }
};

// A camera at `eye` looking at `target`, with `up` (world) roughly upwards in the image
// (camera: x right, y down, z forward). Returns world_from_camera.
inline Rigid3d LookAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target,
                      const Eigen::Vector3d& up = Eigen::Vector3d(0, 0, 1)) {
  const Eigen::Vector3d z = (target - eye).normalized();
  Eigen::Vector3d x = z.cross(up);
  if (x.norm() < 1e-9) x = z.unitOrthogonal();
  x.normalize();
  const Eigen::Vector3d y = z.cross(x);
  Rigid3d world_from_camera = Rigid3d::Identity();
  world_from_camera.linear().col(0) = x;
  world_from_camera.linear().col(1) = y;
  world_from_camera.linear().col(2) = z;
  world_from_camera.translation() = eye;
  return world_from_camera;
}

}  // namespace rgbd::internal
