#include "worker/depth/depth_preprocessing.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/imgproc.hpp>

#include "absl/strings/str_cat.h"

namespace rgbd {
namespace {

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

// Grey image (CV_32F in [0, 1]) -> per-pixel gradients (Sobel / 8 = central difference, smoothed).
void ComputeGradients(const cv::Mat& grey, cv::Mat* dx, cv::Mat* dy) {
  cv::Sobel(grey, *dx, CV_32F, 1, 0, 3, 1.0 / 8.0, 0.0, cv::BORDER_REPLICATE);
  cv::Sobel(grey, *dy, CV_32F, 0, 1, 3, 1.0 / 8.0, 0.0, cv::BORDER_REPLICATE);
}

void HalveIntensity(const cv::Mat& full, cv::Mat* half) {
  cv::resize(full, *half, cv::Size(full.cols / 2, full.rows / 2), 0, 0, cv::INTER_AREA);
}

}  // namespace

bool DepthPreprocessOptions::Check(std::string* why) const {
  auto fail = [why](const std::string& message) {
    if (why != nullptr) *why = message;
    return false;
  };
  if (!(depth_min >= 0.0)) return fail("depth_min must be >= 0");
  if (!(depth_max > depth_min)) return fail("depth_max must exceed depth_min");
  if (pyramid_levels < 1 || pyramid_levels > 6) return fail("pyramid_levels must be in 1..6");
  if (finest_level_stride < 1 || finest_level_stride > 16) return fail("finest_level_stride must be in 1..16");
  if (bilateral_diameter < 0 || (bilateral_diameter > 0 && bilateral_diameter % 2 == 0)) {
    return fail("bilateral_diameter must be 0 or odd");
  }
  if (!(bilateral_sigma_space > 0.0)) return fail("bilateral_sigma_space must be > 0");
  if (!(bilateral_sigma_depth > 0.0)) return fail("bilateral_sigma_depth must be > 0");
  if (!(pyramid_depth_jump > 0.0)) return fail("pyramid_depth_jump must be > 0");
  if (!(normal_max_depth_step > 0.0 && normal_max_depth_step < 1.0)) {
    return fail("normal_max_depth_step must be in (0, 1)");
  }
  return true;
}

RayTable::RayTable(const PinholeCamera& camera) : camera_(camera) {
  rays_.create(camera.height, camera.width, CV_32FC2);
  for (int v = 0; v < camera.height; ++v) {
    cv::Vec2f* row = rays_.ptr<cv::Vec2f>(v);
    for (int u = 0; u < camera.width; ++u) {
      const Eigen::Vector2d distorted((u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy);
      const Eigen::Vector2d normalized = camera.Undistort(distorted);
      row[u] = cv::Vec2f(static_cast<float>(normalized.x()), static_cast<float>(normalized.y()));
    }
  }
}

PinholeCamera PyramidCamera(const PinholeCamera& camera, int level) {
  PinholeCamera scaled = camera.Scaled(level);
  scaled.distortion = camera.distortion;
  return scaled;
}

int DepthLevel::CountValid() const {
  int count = 0;
  for (int v = 0; v < vertex_map.rows; ++v) {
    const cv::Vec3f* vertex = vertex_map.ptr<cv::Vec3f>(v);
    const cv::Vec3f* normal = normal_map.ptr<cv::Vec3f>(v);
    for (int u = 0; u < vertex_map.cols; ++u) {
      if (!std::isnan(vertex[u][2]) && !std::isnan(normal[u][2])) ++count;
    }
  }
  return count;
}

void RawDepthToMetres(const cv::Mat& raw_depth, double units_per_metre, double depth_min, double depth_max,
                      cv::Mat* depth_m) {
  depth_m->create(raw_depth.size(), CV_32FC1);
  const float scale = static_cast<float>(1.0 / units_per_metre);
  const float lo = static_cast<float>(depth_min), hi = static_cast<float>(depth_max);
  for (int v = 0; v < raw_depth.rows; ++v) {
    const uint16_t* in = raw_depth.ptr<uint16_t>(v);
    float* out = depth_m->ptr<float>(v);
    for (int u = 0; u < raw_depth.cols; ++u) {
      const float z = static_cast<float>(in[u]) * scale;
      out[u] = (z >= lo && z <= hi && in[u] != 0) ? z : 0.0f;
    }
  }
}

void ComputeVertexMap(const cv::Mat& depth_m, const RayTable& rays, cv::Mat* vertex_map, int stride) {
  vertex_map->create(depth_m.size(), CV_32FC3);
  if (stride > 1) vertex_map->setTo(cv::Scalar::all(kNaN));
  for (int v = 0; v < depth_m.rows; v += stride) {
    const float* depth = depth_m.ptr<float>(v);
    const cv::Vec2f* ray = rays.rays().ptr<cv::Vec2f>(v);
    cv::Vec3f* out = vertex_map->ptr<cv::Vec3f>(v);
    for (int u = 0; u < depth_m.cols; u += stride) {
      const float z = depth[u];
      out[u] = z > 0.0f ? cv::Vec3f(z * ray[u][0], z * ray[u][1], z) : cv::Vec3f(kNaN, kNaN, kNaN);
    }
  }
}

void ComputeNormalMap(const cv::Mat& vertex_map, double max_depth_step, cv::Mat* normal_map) {
  normal_map->create(vertex_map.size(), CV_32FC3);
  normal_map->setTo(cv::Scalar::all(kNaN));
  const float step = static_cast<float>(max_depth_step);
  for (int v = 1; v + 1 < vertex_map.rows; ++v) {
    const cv::Vec3f* up = vertex_map.ptr<cv::Vec3f>(v - 1);
    const cv::Vec3f* row = vertex_map.ptr<cv::Vec3f>(v);
    const cv::Vec3f* down = vertex_map.ptr<cv::Vec3f>(v + 1);
    cv::Vec3f* out = normal_map->ptr<cv::Vec3f>(v);
    for (int u = 1; u + 1 < vertex_map.cols; ++u) {
      const float z = row[u][2];
      const float zl = row[u - 1][2], zr = row[u + 1][2], zu = up[u][2], zd = down[u][2];
      // NaN compares false, so holes fail this test too.
      const float limit = step * z;
      if (!(std::abs(zl - z) <= limit && std::abs(zr - z) <= limit && std::abs(zu - z) <= limit &&
            std::abs(zd - z) <= limit)) {
        continue;
      }
      const cv::Vec3f dx = row[u + 1] - row[u - 1];
      const cv::Vec3f dy = down[u] - up[u];
      cv::Vec3f n = dx.cross(dy);
      const float norm = std::sqrt(n.dot(n));
      if (!(norm > 0.0f)) continue;
      n *= 1.0f / norm;
      if (n.dot(row[u]) > 0.0f) n = -n;
      out[u] = n;
    }
  }
}

void ComputeNormalMapFromDepth(const cv::Mat& depth_m, const RayTable& rays, double max_depth_step, cv::Mat* normal_map,
                               int stride) {
  normal_map->create(depth_m.size(), CV_32FC3);
  const float step = static_cast<float>(max_depth_step);
  const cv::Vec3f invalid(kNaN, kNaN, kNaN);
  if (stride > 1) normal_map->setTo(cv::Scalar::all(kNaN));
  for (int v = 0; v < depth_m.rows; v += stride) {
    cv::Vec3f* out = normal_map->ptr<cv::Vec3f>(v);
    if (v == 0 || v + 1 == depth_m.rows) {
      for (int u = 0; u < depth_m.cols; ++u) out[u] = invalid;
      continue;
    }
    const float* up = depth_m.ptr<float>(v - 1);
    const float* row = depth_m.ptr<float>(v);
    const float* down = depth_m.ptr<float>(v + 1);
    const cv::Vec2f* ray_up = rays.rays().ptr<cv::Vec2f>(v - 1);
    const cv::Vec2f* ray_row = rays.rays().ptr<cv::Vec2f>(v);
    const cv::Vec2f* ray_down = rays.rays().ptr<cv::Vec2f>(v + 1);
    out[0] = invalid;
    out[depth_m.cols - 1] = invalid;
    for (int u = stride > 1 ? stride : 1; u + 1 < depth_m.cols; u += stride) {
      out[u] = invalid;
      const float z = row[u];
      const float zl = row[u - 1], zr = row[u + 1], zu = up[u], zd = down[u];
      const float limit = step * z;
      // Zero (no depth) neighbours fail the test: z > 0 and limit < z for step < 1.
      if (!(z > 0.0f && std::abs(zl - z) <= limit && std::abs(zr - z) <= limit && std::abs(zu - z) <= limit &&
            std::abs(zd - z) <= limit)) {
        continue;
      }
      const cv::Vec3f left(zl * ray_row[u - 1][0], zl * ray_row[u - 1][1], zl);
      const cv::Vec3f right(zr * ray_row[u + 1][0], zr * ray_row[u + 1][1], zr);
      const cv::Vec3f above(zu * ray_up[u][0], zu * ray_up[u][1], zu);
      const cv::Vec3f below(zd * ray_down[u][0], zd * ray_down[u][1], zd);
      cv::Vec3f n = (right - left).cross(below - above);
      const float norm = std::sqrt(n.dot(n));
      if (!(norm > 0.0f)) continue;
      n *= 1.0f / norm;
      const cv::Vec3f centre(z * ray_row[u][0], z * ray_row[u][1], z);
      if (n.dot(centre) > 0.0f) n = -n;
      out[u] = n;
    }
  }
}

void DownsampleDepth(const cv::Mat& depth_m, double max_jump, cv::Mat* half) {
  const int rows = depth_m.rows / 2, cols = depth_m.cols / 2;
  half->create(rows, cols, CV_32FC1);
  const float jump = static_cast<float>(max_jump);
  for (int v = 0; v < rows; ++v) {
    const float* a = depth_m.ptr<float>(2 * v);
    const float* b = depth_m.ptr<float>(2 * v + 1);
    float* out = half->ptr<float>(v);
    for (int u = 0; u < cols; ++u) {
      const float values[4] = {a[2 * u], a[2 * u + 1], b[2 * u], b[2 * u + 1]};
      float nearest = std::numeric_limits<float>::max();
      for (float z : values) {
        if (z > 0.0f) nearest = std::min(nearest, z);
      }
      if (nearest == std::numeric_limits<float>::max()) {
        out[u] = 0.0f;
        continue;
      }
      float sum = 0.0f;
      int count = 0;
      for (float z : values) {
        if (z > 0.0f && z - nearest <= jump) {
          sum += z;
          ++count;
        }
      }
      out[u] = sum / static_cast<float>(count);
    }
  }
}

absl::Status BuildPyramidFromMaps(const cv::Mat& vertex_map, const cv::Mat& normal_map, const cv::Mat& intensity,
                                  const PinholeCamera& camera, int num_levels, double max_jump, DepthPyramid* pyramid) {
  if (vertex_map.type() != CV_32FC3 || normal_map.type() != CV_32FC3) {
    return absl::InvalidArgumentError("model maps must be CV_32FC3");
  }
  if (vertex_map.size() != normal_map.size() || vertex_map.cols != camera.width || vertex_map.rows != camera.height) {
    return absl::InvalidArgumentError(absl::StrCat("model maps are ", vertex_map.cols, "x", vertex_map.rows,
                                                   ", camera is ", camera.width, "x", camera.height));
  }
  if (!intensity.empty() && (intensity.type() != CV_32FC1 || intensity.size() != vertex_map.size())) {
    return absl::InvalidArgumentError("model intensity must be CV_32FC1 of the maps' size");
  }
  if (num_levels < 1) return absl::InvalidArgumentError("num_levels must be >= 1");
  pyramid->levels.resize(num_levels);
  for (int level = 0; level < num_levels; ++level) {
    DepthLevel& out = pyramid->levels[level];
    out.camera = PyramidCamera(camera, level);
    if (level == 0) {
      vertex_map.copyTo(out.vertex_map);
      normal_map.copyTo(out.normal_map);
      if (!intensity.empty()) intensity.copyTo(out.intensity);
    } else {
      const DepthLevel& fine = pyramid->levels[level - 1];
      const int rows = fine.vertex_map.rows / 2, cols = fine.vertex_map.cols / 2;
      out.vertex_map.create(rows, cols, CV_32FC3);
      out.normal_map.create(rows, cols, CV_32FC3);
      const float jump = static_cast<float>(max_jump);
      for (int v = 0; v < rows; ++v) {
        for (int u = 0; u < cols; ++u) {
          float nearest = std::numeric_limits<float>::max();
          for (int k = 0; k < 4; ++k) {
            const cv::Vec3f& p = fine.vertex_map.at<cv::Vec3f>(2 * v + k / 2, 2 * u + k % 2);
            const cv::Vec3f& n = fine.normal_map.at<cv::Vec3f>(2 * v + k / 2, 2 * u + k % 2);
            if (!std::isnan(p[2]) && !std::isnan(n[2])) nearest = std::min(nearest, p[2]);
          }
          cv::Vec3f point(0, 0, 0), normal(0, 0, 0);
          int count = 0;
          if (nearest != std::numeric_limits<float>::max()) {
            for (int k = 0; k < 4; ++k) {
              const cv::Vec3f& p = fine.vertex_map.at<cv::Vec3f>(2 * v + k / 2, 2 * u + k % 2);
              const cv::Vec3f& n = fine.normal_map.at<cv::Vec3f>(2 * v + k / 2, 2 * u + k % 2);
              if (!std::isnan(p[2]) && !std::isnan(n[2]) && p[2] - nearest <= jump) {
                point += p;
                normal += n;
                ++count;
              }
            }
          }
          const float norm = std::sqrt(normal.dot(normal));
          if (count == 0 || !(norm > 0.0f)) {
            out.vertex_map.at<cv::Vec3f>(v, u) = cv::Vec3f(kNaN, kNaN, kNaN);
            out.normal_map.at<cv::Vec3f>(v, u) = cv::Vec3f(kNaN, kNaN, kNaN);
          } else {
            out.vertex_map.at<cv::Vec3f>(v, u) = point * (1.0f / static_cast<float>(count));
            out.normal_map.at<cv::Vec3f>(v, u) = normal * (1.0f / norm);
          }
        }
      }
      if (fine.has_intensity()) HalveIntensity(fine.intensity, &out.intensity);
    }
    // Depth of a model level: the z of its vertices (0 where none).
    out.depth.create(out.vertex_map.size(), CV_32FC1);
    for (int v = 0; v < out.vertex_map.rows; ++v) {
      const cv::Vec3f* p = out.vertex_map.ptr<cv::Vec3f>(v);
      float* z = out.depth.ptr<float>(v);
      for (int u = 0; u < out.vertex_map.cols; ++u) z[u] = std::isnan(p[u][2]) ? 0.0f : p[u][2];
    }
    if (out.has_intensity()) {
      ComputeGradients(out.intensity, &out.intensity_dx, &out.intensity_dy);
    } else {
      out.intensity.release();
      out.intensity_dx.release();
      out.intensity_dy.release();
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<DepthPreprocessor> DepthPreprocessor::Create(const RgbdCalibration& calibration,
                                                            const DepthPreprocessOptions& options) {
  std::string why;
  if (!options.Check(&why)) return absl::InvalidArgumentError(why);
  const PinholeCamera& camera = calibration.depth;
  if (camera.width <= 0 || camera.height <= 0 || !(camera.fx > 0.0) || !(camera.fy > 0.0)) {
    return absl::InvalidArgumentError(absl::StrCat("bad depth camera: ", camera.ToString()));
  }
  if (!(calibration.depth_units_per_metre > 0.0)) {
    return absl::InvalidArgumentError("depth_units_per_metre must be > 0");
  }
  if ((camera.width >> (options.pyramid_levels - 1)) < 8 || (camera.height >> (options.pyramid_levels - 1)) < 8) {
    return absl::InvalidArgumentError("image too small for the pyramid");
  }
  DepthPreprocessor preprocessor;
  preprocessor.options_ = options;
  preprocessor.camera_ = camera;
  preprocessor.units_per_metre_ = calibration.depth_units_per_metre;
  preprocessor.intensity_registered_ = calibration.depth_registered_to_color;
  for (int level = 0; level < options.pyramid_levels; ++level) {
    preprocessor.rays_.emplace_back(PyramidCamera(camera, level));
  }
  // Undistortion map: pinhole pixel -> raw pixel, via eq. 2 forwards.
  preprocessor.undistort_map_x_.create(camera.height, camera.width, CV_32FC1);
  preprocessor.undistort_map_y_.create(camera.height, camera.width, CV_32FC1);
  for (int v = 0; v < camera.height; ++v) {
    for (int u = 0; u < camera.width; ++u) {
      const Eigen::Vector2d normalized((u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy);
      const Eigen::Vector2d pixel = camera.Project(normalized.homogeneous());
      preprocessor.undistort_map_x_.at<float>(v, u) = static_cast<float>(pixel.x());
      preprocessor.undistort_map_y_.at<float>(v, u) = static_cast<float>(pixel.y());
    }
  }
  return preprocessor;
}

absl::Status DepthPreprocessor::Process(const RgbdFrame& frame, DepthPyramid* pyramid) {
  if (frame.depth.empty()) return absl::InvalidArgumentError("frame has no depth image");
  if (frame.depth.type() != CV_16UC1) return absl::InvalidArgumentError("depth must be CV_16UC1");
  if (frame.depth.cols != camera_.width || frame.depth.rows != camera_.height) {
    return absl::InvalidArgumentError(absl::StrCat("depth is ", frame.depth.cols, "x", frame.depth.rows,
                                                   ", calibration says ", camera_.width, "x", camera_.height));
  }
  const int num_levels = options_.pyramid_levels;
  pyramid->levels.resize(num_levels);
  smoothed_levels_.resize(num_levels);
  const bool with_intensity = options_.compute_intensity && intensity_registered_ && !frame.color.empty() &&
                              frame.color.size() == frame.depth.size() && frame.color.type() == CV_8UC3;

  DepthLevel& base = pyramid->levels[0];
  base.camera = rays_[0].camera();
  RawDepthToMetres(frame.depth, units_per_metre_, options_.depth_min, options_.depth_max, &base.depth);
  cv::Mat& smoothed = smoothed_levels_[0];
  if (options_.bilateral_diameter > 0) {
    cv::bilateralFilter(base.depth, smoothed, options_.bilateral_diameter, options_.bilateral_sigma_depth,
                        options_.bilateral_sigma_space, cv::BORDER_REPLICATE);
    // Keep holes holes (the filter fills them with a blend of their neighbours).
    for (int v = 0; v < smoothed.rows; ++v) {
      const float* raw = base.depth.ptr<float>(v);
      float* out = smoothed.ptr<float>(v);
      for (int u = 0; u < smoothed.cols; ++u) {
        if (raw[u] == 0.0f) out[u] = 0.0f;
      }
    }
  } else {
    base.depth.copyTo(smoothed);
  }
  if (with_intensity) {
    cv::cvtColor(frame.color, grey_u8_, cv::COLOR_BGR2GRAY);
    grey_u8_.convertTo(base.intensity, CV_32F, 1.0 / 255.0);
  }
  for (int level = 0; level < num_levels; ++level) {
    DepthLevel& out = pyramid->levels[level];
    out.camera = rays_[level].camera();
    if (level > 0) {
      const DepthLevel& fine = pyramid->levels[level - 1];
      DownsampleDepth(fine.depth, options_.pyramid_depth_jump, &out.depth);
      DownsampleDepth(smoothed_levels_[level - 1], options_.pyramid_depth_jump, &smoothed_levels_[level]);
      if (with_intensity) HalveIntensity(fine.intensity, &out.intensity);
    }
    const int stride = level == 0 ? options_.finest_level_stride : 1;
    ComputeVertexMap(out.depth, rays_[level], &out.vertex_map, stride);
    ComputeNormalMapFromDepth(smoothed_levels_[level], rays_[level], options_.normal_max_depth_step, &out.normal_map,
                              stride);
    if (with_intensity) {
      ComputeGradients(out.intensity, &out.intensity_dx, &out.intensity_dy);
    } else {
      out.intensity.release();
      out.intensity_dx.release();
      out.intensity_dy.release();
    }
  }
  return absl::OkStatus();
}

void DepthPreprocessor::UndistortDepth(const cv::Mat& depth_m, cv::Mat* undistorted) const {
  if (!camera_.HasDistortion()) {
    depth_m.copyTo(*undistorted);
    return;
  }
  cv::remap(depth_m, *undistorted, undistort_map_x_, undistort_map_y_, cv::INTER_NEAREST, cv::BORDER_CONSTANT,
            cv::Scalar(0));
}

}  // namespace rgbd
