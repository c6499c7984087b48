#include "worker/odometry/icp.h"

#include <omp.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace rgbd {
namespace {

using Vector6d = Eigen::Matrix<double, 6, 1>;
using Matrix6d = Eigen::Matrix<double, 6, 6>;

// Sums of one Gauss-Newton iteration: J^T W J (upper triangle, row-major) and J^T W r, for the
// geometric and the photometric term separately.
struct NormalEquations {
  double geometric_hessian[21] = {};
  double geometric_gradient[6] = {};
  double photometric_hessian[21] = {};
  double photometric_gradient[6] = {};
  double squared_residuals = 0.0;  // sum of r^2 over geometric inliers
  double depth_weights = 0.0;      // sum of the geometric inliers' depth-noise weights
  int inliers = 0;
  int candidates = 0;

  void Add(const NormalEquations& other) {
    for (int i = 0; i < 21; ++i) {
      geometric_hessian[i] += other.geometric_hessian[i];
      photometric_hessian[i] += other.photometric_hessian[i];
    }
    for (int i = 0; i < 6; ++i) {
      geometric_gradient[i] += other.geometric_gradient[i];
      photometric_gradient[i] += other.photometric_gradient[i];
    }
    squared_residuals += other.squared_residuals;
    depth_weights += other.depth_weights;
    inliers += other.inliers;
    candidates += other.candidates;
  }
};

// Sums of one image row, in float (a row holds at most a few hundred terms, so float keeps ~6
// digits), flushed into the double NormalEquations at the row's end.
struct RowSums {
  float hessian[21];
  float gradient[6];
  void Clear() {
    for (float& h : hessian) h = 0.0f;
    for (float& g : gradient) g = 0.0f;
  }
  void FlushInto(double hessian_out[21], double gradient_out[6]) const {
    for (int i = 0; i < 21; ++i) hessian_out[i] += hessian[i];
    for (int i = 0; i < 6; ++i) gradient_out[i] += gradient[i];
  }
};

inline void Accumulate(const float jacobian[6], float residual, float weight, RowSums* sums) {
  int k = 0;
  for (int i = 0; i < 6; ++i) {
    const float wj = weight * jacobian[i];
    for (int j = i; j < 6; ++j) sums->hessian[k++] += wj * jacobian[j];
    sums->gradient[i] += wj * residual;
  }
}

Matrix6d ToMatrix(const double upper[21]) {
  Matrix6d matrix;
  int k = 0;
  for (int i = 0; i < 6; ++i) {
    for (int j = i; j < 6; ++j) {
      matrix(i, j) = upper[k];
      matrix(j, i) = upper[k];
      ++k;
    }
  }
  return matrix;
}

inline float RobustWeight(RobustLoss loss, float residual, float scale) {
  const float magnitude = std::abs(residual);
  switch (loss) {
    case RobustLoss::kNone:
      return 1.0f;
    case RobustLoss::kHuber:
      return magnitude <= scale ? 1.0f : scale / magnitude;
    case RobustLoss::kTukey: {
      if (magnitude >= scale) return 0.0f;
      const float x = residual / scale;
      const float a = 1.0f - x * x;
      return a * a;
    }
  }
  return 1.0f;
}

// Bilinear sample of a CV_32FC1 image at (x, y); requires 0 <= x < cols - 1, 0 <= y < rows - 1.
inline float Bilinear(const cv::Mat& image, float x, float y) {
  const int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
  const float ax = x - static_cast<float>(x0), ay = y - static_cast<float>(y0);
  const float* r0 = image.ptr<float>(y0) + x0;
  const float* r1 = image.ptr<float>(y0 + 1) + x0;
  return (1.0f - ay) * ((1.0f - ax) * r0[0] + ax * r0[1]) + ay * ((1.0f - ax) * r1[0] + ax * r1[1]);
}

struct LevelSettings {
  int stride = 1;
  float max_distance = 0.1f;
  float min_normal_cos = 0.7f;
  bool photometric = false;
};

NormalEquations BuildNormalEquations(const DepthLevel& source, const DepthLevel& target,
                                     const Rigid3d& target_from_source, const LevelSettings& level,
                                     const IcpOptions& options) {
  const Eigen::Matrix3f rotation = target_from_source.linear().cast<float>();
  const Eigen::Vector3f translation = target_from_source.translation().cast<float>();
  const PixelProjector project(target.camera);
  const float max_u = static_cast<float>(target.vertex_map.cols) - 0.5f;
  const float max_v = static_cast<float>(target.vertex_map.rows) - 0.5f;
  const float max_distance_sq = level.max_distance * level.max_distance;
  const float robust_scale = static_cast<float>(options.robust_scale);
  const float photo_scale = static_cast<float>(options.photometric_robust_scale);
  const float fx = project.fx, fy = project.fy;
  const bool depth_weights = options.depth_noise_weights;
  const float noise_coefficient = static_cast<float>(options.depth_noise_coefficient);
  const float noise_floor_sq = static_cast<float>(options.depth_noise_floor * options.depth_noise_floor);
  const int rows = source.vertex_map.rows, cols = source.vertex_map.cols;
  const int stride = level.stride;

  NormalEquations total;
  // threads == 0: automatic. OpenMP's dynamic adjustment then sizes the team by the machine's
  // load, so a busy machine runs fewer threads instead of stalling on descheduled ones at every
  // barrier (measured: 2 threads on 2 loaded cores were 10x slower than 1, docs/odometry.md).
  const bool automatic = options.threads == 0;
  if (automatic) omp_set_dynamic(1);
  const int threads = automatic ? omp_get_num_procs() : options.threads;
#pragma omp parallel num_threads(threads)
  {
    NormalEquations local;
    RowSums geometric_row, photometric_row;
#pragma omp for schedule(static) nowait
    for (int v = 0; v < rows; v += stride) {
      geometric_row.Clear();
      photometric_row.Clear();
      const cv::Vec3f* source_vertices = source.vertex_map.ptr<cv::Vec3f>(v);
      const cv::Vec3f* source_normals = source.normal_map.ptr<cv::Vec3f>(v);
      const float* source_intensity = level.photometric ? source.intensity.ptr<float>(v) : nullptr;
      for (int u = 0; u < cols; u += stride) {
        const cv::Vec3f& ps = source_vertices[u];
        const cv::Vec3f& ns = source_normals[u];
        if (std::isnan(ps[2]) || std::isnan(ns[2])) continue;
        ++local.candidates;
        const Eigen::Vector3f point = rotation * Eigen::Vector3f(ps[0], ps[1], ps[2]) + translation;
        if (!(point.z() > 0.0f)) continue;
        const Eigen::Vector2f pixel = project(point);
        if (!(pixel.x() >= -0.5f && pixel.x() < max_u && pixel.y() >= -0.5f && pixel.y() < max_v)) {
          continue;
        }
        const int ut = static_cast<int>(pixel.x() + 0.5f), vt = static_cast<int>(pixel.y() + 0.5f);
        const cv::Vec3f& q = target.vertex_map.at<cv::Vec3f>(vt, ut);
        const cv::Vec3f& nq = target.normal_map.at<cv::Vec3f>(vt, ut);
        if (std::isnan(q[2]) || std::isnan(nq[2])) continue;
        const Eigen::Vector3f target_point(q[0], q[1], q[2]);
        const Eigen::Vector3f target_normal(nq[0], nq[1], nq[2]);
        const Eigen::Vector3f difference = point - target_point;
        if (difference.squaredNorm() > max_distance_sq) continue;
        const Eigen::Vector3f rotated_normal = rotation * Eigen::Vector3f(ns[0], ns[1], ns[2]);
        if (rotated_normal.dot(target_normal) < level.min_normal_cos) continue;

        const float residual = target_normal.dot(difference);
        float weight = RobustWeight(options.loss, residual, robust_scale);
        if (depth_weights) {
          // The residual's information: 1 / (floor^2 + sigma_z^2), sigma_z = k z^2 (Khoshelham &
          // Elberink 2012), i.e. flat near the camera and z^-4 far from it.
          const float sigma_z = noise_coefficient * point.z() * point.z();
          const float depth_weight = 1.0f / (noise_floor_sq + sigma_z * sigma_z);
          weight *= depth_weight;
          local.depth_weights += depth_weight;
        }
        const Eigen::Vector3f moment = point.cross(target_normal);
        const float jacobian[6] = {moment.x(),        moment.y(),        moment.z(),
                                   target_normal.x(), target_normal.y(), target_normal.z()};
        Accumulate(jacobian, residual, weight, &geometric_row);
        local.squared_residuals += static_cast<double>(residual * residual);
        ++local.inliers;

        if (level.photometric && pixel.x() >= 0.0f && pixel.y() >= 0.0f &&
            pixel.x() < static_cast<float>(target.intensity.cols - 1) &&
            pixel.y() < static_cast<float>(target.intensity.rows - 1)) {
          const float photo_residual = Bilinear(target.intensity, pixel.x(), pixel.y()) - source_intensity[u];
          const float gx = Bilinear(target.intensity_dx, pixel.x(), pixel.y());
          const float gy = Bilinear(target.intensity_dy, pixel.x(), pixel.y());
          // d intensity / d point through the pinhole projection (distortion's Jacobian dropped).
          const float inv_z = 1.0f / point.z();
          const Eigen::Vector3f gradient(gx * fx * inv_z, gy * fy * inv_z,
                                         -(gx * fx * point.x() + gy * fy * point.y()) * inv_z * inv_z);
          const Eigen::Vector3f photo_moment = point.cross(gradient);
          const float photo_jacobian[6] = {photo_moment.x(), photo_moment.y(), photo_moment.z(),
                                           gradient.x(),     gradient.y(),     gradient.z()};
          const float photo_weight = RobustWeight(RobustLoss::kHuber, photo_residual, photo_scale);
          Accumulate(photo_jacobian, photo_residual, photo_weight, &photometric_row);
        }
      }
      geometric_row.FlushInto(local.geometric_hessian, local.geometric_gradient);
      if (level.photometric) {
        photometric_row.FlushInto(local.photometric_hessian, local.photometric_gradient);
      }
    }
#pragma omp critical
    total.Add(local);
  }
  if (depth_weights && total.depth_weights > 0.0) {
    // Relative weights: the geometric term keeps its total weight (one per inlier), so its balance
    // with the photometric term does not change with how far the scene is.
    const double scale = total.inliers / total.depth_weights;
    for (double& h : total.geometric_hessian) h *= scale;
    for (double& g : total.geometric_gradient) g *= scale;
  }
  return total;
}

absl::Status CheckLevel(const DepthLevel& level, const char* what, int index) {
  if (level.vertex_map.type() != CV_32FC3 || level.normal_map.type() != CV_32FC3 ||
      level.vertex_map.size() != level.normal_map.size() || level.vertex_map.cols != level.camera.width ||
      level.vertex_map.rows != level.camera.height) {
    return absl::InvalidArgumentError(
        absl::StrCat(what, " level ", index, ": maps must be CV_32FC3 of the camera's size"));
  }
  return absl::OkStatus();
}

}  // namespace

bool IcpOptions::Check(std::string* why) const {
  auto fail = [why](const std::string& message) {
    if (why != nullptr) *why = message;
    return false;
  };
  if (iterations_per_level.empty()) return fail("iterations_per_level is empty");
  for (int iterations : iterations_per_level) {
    if (iterations < 0) return fail("iterations_per_level must be >= 0");
  }
  if (max_correspondence_distance.empty()) return fail("max_correspondence_distance is empty");
  for (double distance : max_correspondence_distance) {
    if (!(distance > 0.0)) return fail("max_correspondence_distance must be > 0");
  }
  if (!(max_normal_angle_deg > 0.0 && max_normal_angle_deg <= 180.0)) {
    return fail("max_normal_angle_deg must be in (0, 180]");
  }
  if (!(robust_scale > 0.0)) return fail("robust_scale must be > 0");
  if (stride_per_level.empty()) return fail("stride_per_level is empty");
  for (int stride : stride_per_level) {
    if (stride < 1) return fail("stride_per_level must be >= 1");
  }
  if (!(photometric_weight >= 0.0)) return fail("photometric_weight must be >= 0");
  if (!(photometric_robust_scale > 0.0)) return fail("photometric_robust_scale must be > 0");
  if (!(convergence_rotation >= 0.0) || !(convergence_translation >= 0.0)) {
    return fail("convergence thresholds must be >= 0");
  }
  if (!(damping >= 0.0)) return fail("damping must be >= 0");
  if (!(depth_noise_coefficient > 0.0) || !(depth_noise_floor > 0.0)) {
    return fail("depth_noise_coefficient and depth_noise_floor must be > 0");
  }
  if (threads < 0) return fail("threads must be >= 0");
  return true;
}

std::string IcpResult::BriefReport() const {
  return absl::StrFormat("ICP: %d/%d inliers (%.1f%%), rmse %.2f mm, %d iterations, %s, condition %.2e", inliers,
                         candidates, 100.0 * inlier_fraction, 1000.0 * rmse, iterations,
                         converged ? "converged" : "not converged", hessian_condition);
}

absl::StatusOr<IcpResult> AlignPointToPlane(const DepthPyramid& source, const DepthPyramid& target,
                                            const Rigid3d& initial_target_from_source, const IcpOptions& options) {
  std::string why;
  if (!options.Check(&why)) return absl::InvalidArgumentError(why);
  const int num_levels =
      std::min({source.num_levels(), target.num_levels(), static_cast<int>(options.iterations_per_level.size())});
  if (num_levels == 0) return absl::InvalidArgumentError("empty pyramid");
  for (int level = 0; level < num_levels; ++level) {
    if (auto status = CheckLevel(source.levels[level], "source", level); !status.ok()) return status;
    if (auto status = CheckLevel(target.levels[level], "target", level); !status.ok()) return status;
  }
  const float min_normal_cos = static_cast<float>(std::cos(options.max_normal_angle_deg * M_PI / 180.0));

  IcpResult result;
  Rigid3d target_from_source = initial_target_from_source;
  int finest_used = num_levels;
  for (int level = num_levels - 1; level >= 0; --level) {
    if (options.iterations_per_level[level] > 0) finest_used = level;
  }
  for (int level = num_levels - 1; level >= 0; --level) {
    const DepthLevel& source_level = source.levels[level];
    const DepthLevel& target_level = target.levels[level];
    LevelSettings settings;
    settings.stride = options.stride_per_level[std::min<size_t>(level, options.stride_per_level.size() - 1)];
    const size_t gate_index = std::min<size_t>(level, options.max_correspondence_distance.size() - 1);
    settings.max_distance = static_cast<float>(options.max_correspondence_distance[gate_index]);
    settings.min_normal_cos = min_normal_cos;
    settings.photometric = options.photometric_weight > 0.0 && source_level.has_intensity() &&
                           target_level.has_intensity() &&
                           source_level.intensity.size() == source_level.vertex_map.size() &&
                           target_level.intensity.size() == target_level.vertex_map.size();
    for (int iteration = 0; iteration < options.iterations_per_level[level]; ++iteration) {
      const NormalEquations equations =
          BuildNormalEquations(source_level, target_level, target_from_source, settings, options);
      ++result.iterations;
      const Matrix6d geometric_hessian = ToMatrix(equations.geometric_hessian);
      if (level == finest_used) {
        result.inliers = equations.inliers;
        result.candidates = equations.candidates;
        result.inlier_fraction =
            equations.candidates > 0 ? static_cast<double>(equations.inliers) / equations.candidates : 0.0;
        result.rmse = equations.inliers > 0 ? std::sqrt(equations.squared_residuals / equations.inliers) : 0.0;
        result.hessian = geometric_hessian;
        Eigen::SelfAdjointEigenSolver<Matrix6d> eigen(geometric_hessian, Eigen::EigenvaluesOnly);
        result.hessian_eigenvalues = eigen.eigenvalues();
        const double largest = result.hessian_eigenvalues(5);
        result.hessian_condition = largest > 0.0 ? std::max(0.0, result.hessian_eigenvalues(0)) / largest : 0.0;
      }
      if (equations.inliers < 6) break;
      Matrix6d hessian = geometric_hessian;
      Vector6d gradient = Eigen::Map<const Vector6d>(equations.geometric_gradient);
      if (settings.photometric) {
        hessian += options.photometric_weight * ToMatrix(equations.photometric_hessian);
        gradient += options.photometric_weight * Eigen::Map<const Vector6d>(equations.photometric_gradient);
      }
      const double lambda = options.damping * hessian.trace() / 6.0 + 1e-12;
      hessian.diagonal().array() += lambda;
      const Vector6d update = -hessian.ldlt().solve(gradient);
      if (!update.allFinite()) break;
      target_from_source = Orthonormalized(ExpSe3(update) * target_from_source);
      const bool small = update.head<3>().norm() < options.convergence_rotation &&
                         update.tail<3>().norm() < options.convergence_translation;
      if (small) {
        if (level == finest_used) result.converged = true;
        break;
      }
    }
  }
  result.target_from_source = target_from_source;
  return result;
}

}  // namespace rgbd
