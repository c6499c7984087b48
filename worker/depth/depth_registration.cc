#include "worker/depth/depth_registration.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

namespace rgbd {

DepthToColorMapper::DepthToColorMapper(const RgbdCalibration& calibration) : calibration_(calibration) {
  const PinholeCamera& depth = calibration.depth;
  rays_ = cv::Mat(depth.height, depth.width, CV_32FC3);
  for (int v = 0; v < depth.height; ++v) {
    for (int u = 0; u < depth.width; ++u) {
      const Eigen::Vector3d ray = depth.Unproject(Eigen::Vector2d(u, v), 1.0);
      rays_.at<cv::Vec3f>(v, u) = cv::Vec3f(static_cast<float>(ray.x()), static_cast<float>(ray.y()), 1.0f);
    }
  }
  // A depth pixel spans fx_colour / fx_depth colour pixels at the same depth (the baseline changes
  // that little at the rig's ranges).
  splat_ = std::max(1, static_cast<int>(std::ceil(calibration.color.fx / depth.fx - 0.25)));
}

void DepthToColorMapper::Map(const cv::Mat& raw_depth, double depth_min, double depth_max,
                             cv::Mat* depth_in_color) const {
  const PinholeCamera& color = calibration_.color;
  depth_in_color->create(color.height, color.width, CV_32FC1);
  depth_in_color->setTo(0.0f);
  if (raw_depth.type() != CV_16UC1 || raw_depth.cols != rays_.cols || raw_depth.rows != rays_.rows) return;
  const double metres_per_unit = 1.0 / calibration_.depth_units_per_metre;
  const Eigen::Matrix3d rotation = calibration_.color_from_depth.rotation();
  const Eigen::Vector3d translation = calibration_.color_from_depth.translation();
  const int half = splat_ / 2;
  for (int v = 0; v < raw_depth.rows; ++v) {
    const uint16_t* raw = raw_depth.ptr<uint16_t>(v);
    const cv::Vec3f* ray = rays_.ptr<cv::Vec3f>(v);
    for (int u = 0; u < raw_depth.cols; ++u) {
      if (raw[u] == 0) continue;
      const double z = raw[u] * metres_per_unit;
      if (z < depth_min || z > depth_max) continue;
      const Eigen::Vector3d point =
          rotation * Eigen::Vector3d(ray[u][0] * z, ray[u][1] * z, z) + translation;  // colour camera
      if (!(point.z() > 0.0)) continue;
      const Eigen::Vector2d pixel = color.Project(point);
      const int cu = static_cast<int>(std::lround(pixel.x())) - half;
      const int cv = static_cast<int>(std::lround(pixel.y())) - half;
      const float depth = static_cast<float>(point.z());
      for (int y = std::max(0, cv); y < std::min(color.height, cv + splat_); ++y) {
        float* row = depth_in_color->ptr<float>(y);
        for (int x = std::max(0, cu); x < std::min(color.width, cu + splat_); ++x) {
          if (row[x] == 0.0f || depth < row[x]) row[x] = depth;
        }
      }
    }
  }
}

void DepthToColorMapper::ColorOnDepthGrid(const cv::Mat& raw_depth, const cv::Mat& color, double depth_min,
                                          double depth_max, cv::Mat* color_on_depth) const {
  color_on_depth->create(rays_.rows, rays_.cols, CV_8UC3);
  color_on_depth->setTo(cv::Scalar::all(0));
  const PinholeCamera& camera = calibration_.color;
  if (raw_depth.type() != CV_16UC1 || raw_depth.cols != rays_.cols || raw_depth.rows != rays_.rows ||
      color.type() != CV_8UC3 || color.cols != camera.width || color.rows != camera.height) {
    return;
  }
  const double metres_per_unit = 1.0 / calibration_.depth_units_per_metre;
  const Eigen::Matrix3d rotation = calibration_.color_from_depth.rotation();
  const Eigen::Vector3d translation = calibration_.color_from_depth.translation();
  for (int v = 0; v < raw_depth.rows; ++v) {
    const uint16_t* raw = raw_depth.ptr<uint16_t>(v);
    const cv::Vec3f* ray = rays_.ptr<cv::Vec3f>(v);
    cv::Vec3b* out = color_on_depth->ptr<cv::Vec3b>(v);
    for (int u = 0; u < raw_depth.cols; ++u) {
      if (raw[u] == 0) continue;
      const double z = raw[u] * metres_per_unit;
      if (z < depth_min || z > depth_max) continue;
      const Eigen::Vector3d point = rotation * Eigen::Vector3d(ray[u][0] * z, ray[u][1] * z, z) + translation;
      if (!(point.z() > 0.0)) continue;
      const Eigen::Vector2d pixel = camera.Project(point);
      const double x = pixel.x(), y = pixel.y();
      if (!(x >= 0.0 && y >= 0.0 && x < camera.width - 1 && y < camera.height - 1)) continue;
      const int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
      const double a = x - x0, b = y - y0;
      const cv::Vec3b* row0 = color.ptr<cv::Vec3b>(y0);
      const cv::Vec3b* row1 = color.ptr<cv::Vec3b>(y0 + 1);
      for (int c = 0; c < 3; ++c) {
        const double value =
            (1 - b) * ((1 - a) * row0[x0][c] + a * row0[x0 + 1][c]) + b * ((1 - a) * row1[x0][c] + a * row1[x0 + 1][c]);
        out[u][c] = static_cast<uint8_t>(std::lround(value));
      }
    }
  }
}

namespace {
bool IsIdentityAffine(const std::array<double, 6>& affine) { return affine == std::array<double, 6>{1, 0, 0, 0, 1, 0}; }
}  // namespace

cv::Mat ApplyDepthToColorAffine(const cv::Mat& raw_depth, const std::array<double, 6>& affine) {
  if (raw_depth.empty() || IsIdentityAffine(affine)) return raw_depth;
  const cv::Matx23d a(affine[0], affine[1], affine[2], affine[3], affine[4], affine[5]);
  cv::Mat moved;
  // warpAffine samples dst(p) = src(A^-1 p): the depth at colour pixel p_c is the depth pixel that
  // A maps there.
  cv::warpAffine(raw_depth, moved, a, raw_depth.size(), cv::INTER_NEAREST, cv::BORDER_CONSTANT, cv::Scalar(0));
  return moved;
}

bool AppliesDepthToColorAffine(const RgbdCalibration& calibration) {
  return calibration.depth_registered_to_color && !IsIdentityAffine(calibration.depth_to_color_affine);
}

}  // namespace rgbd
