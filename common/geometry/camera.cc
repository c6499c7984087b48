#include "common/geometry/camera.h"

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
  const double k1 = distortion[0], k2 = distortion[1], p1 = distortion[2], p2 = distortion[3],
               k3 = distortion[4];
  const double x = normalized.x(), y = normalized.y();
  const double r2 = x * x + y * y;
  const double radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
  return {x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
          y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y};
}

Eigen::Vector2d PinholeCamera::Undistort(const Eigen::Vector2d& distorted) const {
  if (!HasDistortion()) return distorted;
  // Fixed-point iteration x <- (x_d - tangential(x)) / radial(x), as cv::undistortPoints does.
  Eigen::Vector2d x = distorted;
  for (int iteration = 0; iteration < 20; ++iteration) {
    const Eigen::Vector2d error = Distort(x) - distorted;
    if (error.squaredNorm() < 1e-24) break;
    x -= error;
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
  camera.distortion = {0, 0, 0, 0, 0};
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
  out << width << "x" << height << " fx=" << fx << " fy=" << fy << " cx=" << cx << " cy=" << cy
      << " dist=[" << distortion[0] << " " << distortion[1] << " " << distortion[2] << " "
      << distortion[3] << " " << distortion[4] << "]";
  return out.str();
}

}  // namespace rgbd
