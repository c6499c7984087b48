#include "worker/calibration/edge_alignment.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <opencv2/imgproc.hpp>

namespace rgbd {
namespace {

float Bilinear(const cv::Mat& image, double u, double v) {
  const int u0 = static_cast<int>(u), v0 = static_cast<int>(v);
  const float a = static_cast<float>(u - u0), b = static_cast<float>(v - v0);
  const float* row0 = image.ptr<float>(v0);
  const float* row1 = image.ptr<float>(v0 + 1);
  return (1 - b) * ((1 - a) * row0[u0] + a * row0[u0 + 1]) + b * ((1 - a) * row1[u0] + a * row1[u0 + 1]);
}

// The search's parameters: the colour focal lengths' scale, the principal point, and the
// image-plane translation of color_from_depth (added to the initial one).
struct Candidate {
  std::array<double, 6> p = {1.0, 0.0, 0.0, 0.0, 0.0, 0.0};  // scale, cx, cy, tx, ty, inset
};

PinholeCamera CameraOf(const PinholeCamera& initial, const Candidate& c) {
  PinholeCamera camera = initial;
  camera.fx = initial.fx * c.p[0];
  camera.fy = initial.fy * c.p[0];
  camera.cx = c.p[1];
  camera.cy = c.p[2];
  return camera;
}

Rigid3d ExtrinsicOf(const Rigid3d& initial, const Candidate& c) {
  Rigid3d color_from_depth = initial;
  color_from_depth.translation() += Eigen::Vector3d(c.p[3], c.p[4], 0.0);
  return color_from_depth;
}

}  // namespace

std::vector<DepthEdge> FindDepthEdges(const cv::Mat& raw_depth, const RgbdCalibration& calibration,
                                      const DepthEdgeOptions& options) {
  std::vector<DepthEdge> edges;
  if (raw_depth.empty() || raw_depth.type() != CV_16UC1) return edges;
  const double scale = 1.0 / calibration.depth_units_per_metre;
  const int stride = std::max(1, options.pixel_stride);
  const int offsets[4][2] = {{1, 0}, {-1, 0}, {0, 1}, {0, -1}};
  for (int v = 1; v < raw_depth.rows - 1; v += stride) {
    for (int u = 1; u < raw_depth.cols - 1; u += stride) {
      const double z = raw_depth.at<uint16_t>(v, u) * scale;
      if (z < options.depth_min || z > options.depth_max) continue;
      const double jump = std::max(options.min_jump_m, options.min_jump_relative * z);
      for (const auto& o : offsets) {
        uint16_t raw = 0;
        for (int step = 1; step <= 1 + std::max(0, options.max_gap_px) && raw == 0; ++step) {
          const int x = u + step * o[0], y = v + step * o[1];
          if (x < 0 || y < 0 || x >= raw_depth.cols || y >= raw_depth.rows) break;
          raw = raw_depth.at<uint16_t>(y, x);
        }
        if (raw != 0 && raw * scale - z >= jump) {
          // The silhouette runs between the two pixels: the edge point is half a pixel out, at the
          // near depth (the pixel itself would sit half a pixel inside every silhouette).
          const Eigen::Vector2d silhouette(u + 0.5 * o[0], v + 0.5 * o[1]);
          const Eigen::Vector3d point = calibration.depth.Unproject(silhouette, z);
          const Eigen::Vector2d outward(o[0], o[1]);
          edges.push_back({point, calibration.depth.Unproject(silhouette + outward, z) - point});
        }
      }
    }
  }
  return edges;
}

cv::Mat ColorGradientMagnitude(const cv::Mat& color, double blur_px) {
  cv::Mat grey;
  if (color.channels() == 3) {
    cv::cvtColor(color, grey, cv::COLOR_BGR2GRAY);
  } else {
    grey = color;
  }
  cv::Mat smooth;
  grey.convertTo(smooth, CV_32F);
  if (blur_px > 0.0) cv::GaussianBlur(smooth, smooth, cv::Size(0, 0), blur_px);
  cv::Mat gx, gy, magnitude;
  cv::Sobel(smooth, gx, CV_32F, 1, 0, 3);
  cv::Sobel(smooth, gy, CV_32F, 0, 1, 3);
  cv::magnitude(gx, gy, magnitude);
  return magnitude;
}

EdgeFrame MakeEdgeFrame(const cv::Mat& raw_depth, const cv::Mat& color, const RgbdCalibration& calibration,
                        const EdgeAlignmentOptions& options) {
  EdgeFrame frame;
  frame.edges = FindDepthEdges(raw_depth, calibration, options.edges);
  frame.coarse_gradient = ColorGradientMagnitude(color, options.coarse_blur_px);
  frame.fine_gradient = ColorGradientMagnitude(color, options.fine_blur_px);
  return frame;
}

double EdgeAlignmentScore(const std::vector<EdgeFrame>& frames, const PinholeCamera& color,
                          const Rigid3d& color_from_depth, bool fine, long* used, double inset_px) {
  double sum = 0.0;
  long count = 0;
  for (const EdgeFrame& frame : frames) {
    const cv::Mat& gradient = fine ? frame.fine_gradient : frame.coarse_gradient;
    if (gradient.empty()) continue;
    const double u_max = gradient.cols - 1.001, v_max = gradient.rows - 1.001;
    for (const DepthEdge& edge : frame.edges) {
      const Eigen::Vector3d in_color = color_from_depth * (edge.point - inset_px * edge.outward);
      if (in_color.z() <= 1e-6) continue;
      const Eigen::Vector2d pixel = color.Project(in_color);
      if (!(pixel.x() >= 0.0 && pixel.y() >= 0.0 && pixel.x() < u_max && pixel.y() < v_max)) continue;
      sum += Bilinear(gradient, pixel.x(), pixel.y());
      ++count;
    }
  }
  if (used != nullptr) *used = count;
  return count > 0 ? sum / count : 0.0;
}

nlohmann::json ColorCameraJson(const PinholeCamera& color, const Rigid3d& color_from_depth) {
  const Eigen::Vector3d t = color_from_depth.translation();
  return {{"fx", color.fx},
          {"fy", color.fy},
          {"cx", color.cx},
          {"cy", color.cy},
          {"color_from_depth_translation", {t.x(), t.y(), t.z()}}};
}

ColorCameraEstimate EstimateColorCamera(const std::vector<EdgeFrame>& frames, const RgbdCalibration& initial,
                                        const EdgeAlignmentOptions& options) {
  ColorCameraEstimate estimate;
  const PinholeCamera& camera0 = initial.color;
  const Rigid3d& extrinsic0 = initial.color_from_depth;
  auto score = [&](const Candidate& c, bool fine) {
    ++estimate.evaluations;
    return EdgeAlignmentScore(frames, CameraOf(camera0, c), ExtrinsicOf(extrinsic0, c), fine, nullptr, c.p[5]);
  };
  Candidate best;
  best.p = {1.0, camera0.cx, camera0.cy, 0.0, 0.0, 0.0};
  estimate.initial_score = score(best, true);

  // Grid over the focal length's scale and the horizontal principal-point shift, coarse gradient.
  double best_score = score(best, false);
  const Candidate start = best;
  const int focal_steps = static_cast<int>(std::round(options.focal_range / options.focal_grid_step));
  const int shift_steps = static_cast<int>(std::round(options.shift_range_px / options.shift_grid_step_px));
  for (int i = -focal_steps; i <= focal_steps; ++i) {
    for (int j = -shift_steps; j <= shift_steps; ++j) {
      Candidate c = start;
      c.p[0] = 1.0 + i * options.focal_grid_step;
      c.p[1] = camera0.cx + j * options.shift_grid_step_px;
      const double s = score(c, false);
      if (s > best_score) {
        best_score = s;
        best = c;
      }
    }
  }

  // Coordinate search with shrinking steps, on the coarse and then on the fine gradient.
  for (const bool fine : {false, true}) {
    std::array<double, 6> step = {0.005, 2.0, 2.0, 0.005, 0.005, 0.5};
    const std::array<double, 6> min_step = {0.0002, 0.1, 0.1, 0.0002, 0.0002, 0.05};
    const int parameters = options.max_inset_px > 0.0 ? 6 : 5;
    best_score = score(best, fine);
    for (int round = 0; round < options.max_rounds; ++round) {
      bool improved = false;
      for (int k = 0; k < parameters; ++k) {
        for (const double sign : {1.0, -1.0}) {
          Candidate c = best;
          c.p[k] += sign * step[k];
          if ((k == 3 || k == 4) && std::hypot(c.p[3], c.p[4]) > options.max_translation_m) continue;
          if (k == 5 && (c.p[5] < 0.0 || c.p[5] > options.max_inset_px)) continue;
          const double s = score(c, fine);
          if (s > best_score) {
            best_score = s;
            best = c;
            improved = true;
            break;
          }
        }
      }
      if (improved) continue;
      bool finished = true;
      for (int k = 0; k < parameters; ++k) {
        step[k] *= 0.5;
        if (step[k] >= min_step[k]) finished = false;
      }
      if (finished) break;
    }
  }
  estimate.color = CameraOf(camera0, best);
  estimate.color_from_depth = ExtrinsicOf(extrinsic0, best);
  estimate.silhouette_inset_px = best.p[5];
  estimate.score = EdgeAlignmentScore(frames, estimate.color, estimate.color_from_depth, true, &estimate.edges,
                                      estimate.silhouette_inset_px);
  return estimate;
}

}  // namespace rgbd
