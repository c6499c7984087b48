#include "worker/dense/pose_refinement.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <vector>

namespace rgbd {
namespace {

// Bilinear sample of a CV_32FC1 image; false outside [0, w - 1) x [0, h - 1).
bool Sample(const cv::Mat& image, double x, double y, float* value) {
  if (!(x >= 0.0 && y >= 0.0 && x < image.cols - 1 && y < image.rows - 1)) return false;
  const int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
  const float ax = static_cast<float>(x - x0), ay = static_cast<float>(y - y0);
  const float* row0 = image.ptr<float>(y0) + x0;
  const float* row1 = image.ptr<float>(y0 + 1) + x0;
  *value = (1 - ay) * ((1 - ax) * row0[0] + ax * row0[1]) + ay * ((1 - ax) * row1[0] + ax * row1[1]);
  return true;
}

struct Level {
  cv::Mat reference, neighbour;  // grey, CV_32FC1
  double fx, fy, cx, cy;
};

struct Residual {
  float reference = 0.0f, value = 0.0f, gx = 0.0f, gy = 0.0f;
  Eigen::Vector3d point;  // in the neighbour's frame
  bool valid = false;
};

// Samples every point at the pose; returns the number of valid samples.
int SampleAll(const Level& level, const std::vector<Eigen::Vector3d>& points, const Rigid3d& n_from_r,
              std::vector<Residual>* residuals) {
  int valid = 0;
  for (size_t i = 0; i < points.size(); ++i) {
    Residual& r = (*residuals)[i];
    r.valid = false;
    const Eigen::Vector3d& p = points[i];
    const double ur = level.fx * p.x() / p.z() + level.cx, vr = level.fy * p.y() / p.z() + level.cy;
    if (!Sample(level.reference, ur, vr, &r.reference)) continue;
    r.point = n_from_r * p;
    if (r.point.z() < 0.05) continue;
    const double u = level.fx * r.point.x() / r.point.z() + level.cx;
    const double v = level.fy * r.point.y() / r.point.z() + level.cy;
    float left, right, up, down;
    if (!Sample(level.neighbour, u, v, &r.value) || !Sample(level.neighbour, u - 1, v, &left) ||
        !Sample(level.neighbour, u + 1, v, &right) || !Sample(level.neighbour, u, v - 1, &up) ||
        !Sample(level.neighbour, u, v + 1, &down)) {
      continue;
    }
    r.gx = 0.5f * (right - left);
    r.gy = 0.5f * (down - up);
    r.valid = true;
    ++valid;
  }
  return valid;
}

// Least-squares gain and offset with reference ~ a * value + b.
void FitGain(const std::vector<Residual>& residuals, double* a, double* b) {
  double n = 0, sx = 0, sy = 0, sxx = 0, sxy = 0;
  for (const Residual& r : residuals) {
    if (!r.valid) continue;
    n += 1;
    sx += r.value;
    sy += r.reference;
    sxx += static_cast<double>(r.value) * r.value;
    sxy += static_cast<double>(r.value) * r.reference;
  }
  const double det = n * sxx - sx * sx;
  if (n < 10 || std::abs(det) < 1e-9) {
    *a = 1.0;
    *b = n > 0 ? (sy - sx) / n : 0.0;
    return;
  }
  *a = std::clamp((n * sxy - sx * sy) / det, 0.5, 2.0);
  *b = (sy - *a * sx) / n;
}

double RobustRms(const std::vector<Residual>& residuals, double a, double b, double clamp) {
  double sum = 0.0;
  int n = 0;
  for (const Residual& r : residuals) {
    if (!r.valid) continue;
    const double e = a * r.value + b - r.reference;
    sum += std::min(e * e, clamp * clamp);
    ++n;
  }
  return n > 0 ? std::sqrt(sum / n) : 0.0;
}

}  // namespace

bool PoseRefinementOptions::Check(std::string* why) const {
  auto fail = [why](const char* message) {
    if (why != nullptr) *why = message;
    return false;
  };
  if (levels < 1 || levels > 4) return fail("levels must be in [1, 4]");
  if (iterations < 1 || pixel_stride < 1 || min_pixels < 6) return fail("bad iterations / stride / min_pixels");
  if (!(huber_grey > 0.0) || min_gradient < 0.0) return fail("bad huber_grey / min_gradient");
  if (!(max_rotation_deg > 0.0) || !(max_translation_m > 0.0)) return fail("bad correction bounds");
  return true;
}

Rigid3d RefineRelativePose(const DenseView& reference, const DenseView& neighbour, const Rigid3d& n_from_r,
                           const PoseRefinementOptions& options, PoseRefinementReport* report) {
  PoseRefinementReport local;
  PoseRefinementReport& out = report != nullptr ? *report : local;
  out = PoseRefinementReport();
  if (!options.Check(nullptr) || reference.sensor_depth.empty() || reference.grey.empty() ||
      neighbour.grey.size() != reference.grey.size() || reference.sensor_depth.size() != reference.grey.size()) {
    return n_from_r;
  }
  const PinholeCamera& camera = reference.camera;
  // Points from the reference's sensor depth where its grey image has a gradient.
  std::vector<Eigen::Vector3d> points;
  const cv::Mat& grey = reference.grey;
  const int stride = options.pixel_stride;
  for (int v = 1; v + 1 < grey.rows; v += stride) {
    const float* depth = reference.sensor_depth.ptr<float>(v);
    for (int u = 1; u + 1 < grey.cols; u += stride) {
      if (depth[u] <= 0.0f) continue;
      const float gx = 0.5f * (grey.at<float>(v, u + 1) - grey.at<float>(v, u - 1));
      const float gy = 0.5f * (grey.at<float>(v + 1, u) - grey.at<float>(v - 1, u));
      if (std::hypot(gx, gy) < options.min_gradient) continue;
      points.emplace_back((u - camera.cx) / camera.fx * depth[u], (v - camera.cy) / camera.fy * depth[u], depth[u]);
    }
  }
  if (static_cast<int>(points.size()) < options.min_pixels) return n_from_r;

  std::vector<Level> levels(options.levels);
  levels[0] = {reference.grey, neighbour.grey, camera.fx, camera.fy, camera.cx, camera.cy};
  for (int l = 1; l < options.levels; ++l) {
    const Level& finer = levels[l - 1];
    Level& level = levels[l];
    cv::pyrDown(finer.reference, level.reference);
    cv::pyrDown(finer.neighbour, level.neighbour);
    level.fx = finer.fx * 0.5;
    level.fy = finer.fy * 0.5;
    level.cx = (finer.cx + 0.5) * 0.5 - 0.5;
    level.cy = (finer.cy + 0.5) * 0.5 - 0.5;
  }
  std::vector<Residual> residuals(points.size());
  const double clamp = 3.0 * options.huber_grey;
  double a = 1.0, b = 0.0;
  SampleAll(levels[0], points, n_from_r, &residuals);
  FitGain(residuals, &a, &b);
  out.initial_rms = RobustRms(residuals, a, b, clamp);

  Rigid3d pose = n_from_r;
  for (int l = options.levels - 1; l >= 0; --l) {
    const Level& level = levels[l];
    for (int iteration = 0; iteration < options.iterations; ++iteration) {
      const int valid = SampleAll(level, points, pose, &residuals);
      if (valid < options.min_pixels) return n_from_r;
      FitGain(residuals, &a, &b);
      Eigen::Matrix<double, 6, 6> hessian = Eigen::Matrix<double, 6, 6>::Zero();
      Eigen::Matrix<double, 6, 1> gradient = Eigen::Matrix<double, 6, 1>::Zero();
      for (const Residual& r : residuals) {
        if (!r.valid) continue;
        const double e = a * r.value + b - r.reference;
        const double weight = std::abs(e) <= options.huber_grey ? 1.0 : options.huber_grey / std::abs(e);
        const Eigen::Vector3d& x = r.point;
        const double inv_z = 1.0 / x.z();
        // d(pixel)/d(point) times d(point)/d(xi) with xi = (omega, v): d(point) = -[x]x omega + v.
        Eigen::Matrix<double, 2, 3> projection;
        projection << level.fx * inv_z, 0, -level.fx * x.x() * inv_z * inv_z, 0, level.fy * inv_z,
            -level.fy * x.y() * inv_z * inv_z;
        const Eigen::RowVector3d image_gradient =
            a * Eigen::RowVector2d(r.gx, r.gy) * projection;  // d(residual)/d(point)
        Eigen::Matrix<double, 1, 6> jacobian;
        jacobian.head<3>() = x.cross(image_gradient.transpose()).transpose();  // -g [x]x = (x cross g^T)^T
        jacobian.tail<3>() = image_gradient;
        hessian += weight * jacobian.transpose() * jacobian;
        gradient += weight * jacobian.transpose() * e;
      }
      Eigen::Matrix<double, 6, 1> step = Eigen::Matrix<double, 6, 1>::Zero();
      if (options.refine_translation) {
        step = -hessian.ldlt().solve(gradient);
      } else {
        step.head<3>() = -hessian.topLeftCorner<3, 3>().ldlt().solve(gradient.head<3>());
      }
      if (!step.allFinite()) return n_from_r;
      pose = Orthonormalized(ExpSe3(step) * pose);
      if (step.norm() < 1e-7) break;
    }
  }
  SampleAll(levels[0], points, pose, &residuals);
  FitGain(residuals, &a, &b);
  out.final_rms = RobustRms(residuals, a, b, clamp);
  out.pixels =
      static_cast<int>(std::count_if(residuals.begin(), residuals.end(), [](const Residual& r) { return r.valid; }));
  const Rigid3d change = pose * n_from_r.inverse();
  out.rotation_change_deg = RotationAngleDeg(change);
  out.translation_change_m = (pose.translation() - n_from_r.translation()).norm();
  if (out.final_rms >= out.initial_rms || out.pixels < options.min_pixels ||
      out.rotation_change_deg > options.max_rotation_deg || out.translation_change_m > options.max_translation_m) {
    return n_from_r;
  }
  out.refined = true;
  return pose;
}

}  // namespace rgbd
