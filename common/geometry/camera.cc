#include "common/geometry/camera.h"

#include <Eigen/LU>
#include <cmath>
#include <sstream>

namespace rgbd {

bool PinholeCamera::HasDistortion() const {
  for (double c : distortion) {
    if (c != 0.0) return true;
  }
  return false;
}

Eigen::Vector2d PinholeCamera::Distort(const Eigen::Vector2d& normalized) const {
  const double k1 = distortion[0], k2 = distortion[1], p1 = distortion[2], p2 = distortion[3], k3 = distortion[4],
               k4 = distortion[5], k5 = distortion[6], k6 = distortion[7];
  const double x = normalized.x(), y = normalized.y();
  const double r2 = x * x + y * y;
  const double radial = (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1.0 + r2 * (k4 + r2 * (k5 + r2 * k6)));
  return {x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
          y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y};
}

Eigen::Vector2d PinholeCamera::Undistort(const Eigen::Vector2d& distorted) const {
  if (!HasDistortion()) return distorted;
  // Gauss-Newton from the distorted point, with the Jacobian of eq. 2 by central differences
  // (exact enough at h = 1e-6 for a smooth polynomial ratio). Quadratic convergence: 3-5
  // iterations to 1e-12 for Kinect-class distortion.
  Eigen::Vector2d x = distorted;
  constexpr double h = 1e-6;
  for (int iteration = 0; iteration < 20; ++iteration) {
    const Eigen::Vector2d error = Distort(x) - distorted;
    if (error.squaredNorm() < 1e-24) break;
    Eigen::Matrix2d jacobian;
    jacobian.col(0) = (Distort(x + Eigen::Vector2d(h, 0)) - Distort(x - Eigen::Vector2d(h, 0))) / (2 * h);
    jacobian.col(1) = (Distort(x + Eigen::Vector2d(0, h)) - Distort(x - Eigen::Vector2d(0, h))) / (2 * h);
    const double det = jacobian.determinant();
    // A singular Jacobian (beyond the fold of a wild polynomial) falls back to the plain step.
    x -= std::abs(det) > 1e-9 ? Eigen::Vector2d(jacobian.inverse() * error) : error;
  }
  return x;
}

Eigen::Vector2d PinholeCamera::Project(const Eigen::Vector3d& point_in_camera) const {
  const Eigen::Vector2d normalized = point_in_camera.head<2>() / point_in_camera.z();
  const Eigen::Vector2d d = HasDistortion() ? Distort(normalized) : normalized;
  return {fx * d.x() + cx, fy * d.y() + cy};
}

Eigen::Vector3d PinholeCamera::Unproject(const Eigen::Vector2d& pixel, double depth) const {
  const Eigen::Vector2d distorted((pixel.x() - cx) / fx, (pixel.y() - cy) / fy);
  const Eigen::Vector2d normalized = Undistort(distorted);
  return {normalized.x() * depth, normalized.y() * depth, depth};
}

PinholeCamera PinholeCamera::WithoutDistortion() const {
  PinholeCamera camera = *this;
  camera.distortion = {};
  return camera;
}

PinholeCamera PinholeCamera::Scaled(int level) const {
  PinholeCamera camera = WithoutDistortion();
  const double scale = std::ldexp(1.0, -level);
  camera.width = width >> level;
  camera.height = height >> level;
  camera.fx = fx * scale;
  camera.fy = fy * scale;
  // Pixel centres: a pixel's centre at u maps to (u + 0.5) * scale - 0.5.
  camera.cx = (cx + 0.5) * scale - 0.5;
  camera.cy = (cy + 0.5) * scale - 0.5;
  return camera;
}

std::string PinholeCamera::ToString() const {
  std::ostringstream out;
  out << width << "x" << height << " fx=" << fx << " fy=" << fy << " cx=" << cx << " cy=" << cy << " dist=[";
  for (int i = 0; i < kDistortionCoefficients; ++i) out << (i > 0 ? " " : "") << distortion[i];
  out << "]";
  return out.str();
}

}  // namespace rgbd
