#include "worker/features/track_refinement.h"

#include <Eigen/Dense>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <mutex>
#include <opencv2/imgproc.hpp>
#include <string>
#include <thread>

namespace rgbd {
namespace {

// An undistorted grey image and its gradients (central differences), all CV_32F.
struct GradientImage {
  cv::Mat image, gx, gy;
};

GradientImage WithGradients(const cv::Mat& grey) {
  GradientImage g;
  g.image = grey;
  // Plain central differences (ksize 1, no smoothing): the gradient of the image being sampled.
  cv::Sobel(grey, g.gx, CV_32F, 1, 0, 1, 0.5);
  cv::Sobel(grey, g.gy, CV_32F, 0, 1, 1, 0.5);
  return g;
}

// Bilinear sample at (x, y); false when the 2x2 neighbourhood leaves the image.
inline bool Sample(const cv::Mat& m, double x, double y, float* out) {
  const int x0 = static_cast<int>(std::floor(x));
  const int y0 = static_cast<int>(std::floor(y));
  if (x0 < 0 || y0 < 0 || x0 + 1 >= m.cols || y0 + 1 >= m.rows) return false;
  const float ax = static_cast<float>(x - x0);
  const float ay = static_cast<float>(y - y0);
  const float* r0 = m.ptr<float>(y0) + x0;
  const float* r1 = m.ptr<float>(y0 + 1) + x0;
  *out = (1 - ay) * ((1 - ax) * r0[0] + ax * r0[1]) + ay * ((1 - ax) * r1[0] + ax * r1[1]);
  return true;
}

// The local Jacobian at `x_ref` of the infinite homography H = K R K^-1 mapping the reference
// camera's pixels to camera j's (R = R_j^T R_ref: a pure rotation's exact image motion).
Eigen::Matrix2d InfiniteHomographyJacobian(const PinholeCamera& k, const Eigen::Matrix3d& j_from_ref,
                                           const Eigen::Vector2d& x_ref) {
  Eigen::Matrix3d K;
  K << k.fx, 0, k.cx, 0, k.fy, k.cy, 0, 0, 1;
  const Eigen::Matrix3d H = K * j_from_ref * K.inverse();
  const Eigen::Vector3d hx = H * Eigen::Vector3d(x_ref.x(), x_ref.y(), 1.0);
  const Eigen::Vector2d h = hx.head<2>() / hx.z();
  return (H.topLeftCorner<2, 2>() - h * H.block<1, 2>(2, 0)) / hx.z();
}

// Aligns the template (samples `tmpl` at the offsets `grid`) in `target` around `x_j`: Gauss-Newton
// on (d, alpha, beta) of  I_j(x_j + d + A u) = alpha T(u) + beta. Returns false when it leaves the
// image or does not converge; *zncc is the final normalised cross-correlation.
bool Align(const std::vector<float>& tmpl, const std::vector<Eigen::Vector2d>& grid, const GradientImage& target,
           const Eigen::Vector2d& x_j, const Eigen::Matrix2d& A, int max_iterations, Eigen::Vector2d* d_out,
           double* zncc) {
  const size_t n = tmpl.size();
  std::vector<Eigen::Vector2d> offsets(n);
  for (size_t i = 0; i < n; ++i) offsets[i] = A * grid[i];
  double mean_t = 0, var_t = 0;
  for (float t : tmpl) mean_t += t;
  mean_t /= n;
  for (float t : tmpl) var_t += (t - mean_t) * (t - mean_t);
  if (var_t < 1e-6 * n) return false;  // a flat reference patch places nothing
  Eigen::Vector2d d(0, 0);
  // Brightness model started from the moments at d = 0.
  double alpha = 1.0, beta = 0.0;
  {
    double mean_i = 0, var_i = 0;
    std::vector<float> s(n);
    for (size_t i = 0; i < n; ++i) {
      if (!Sample(target.image, x_j.x() + offsets[i].x(), x_j.y() + offsets[i].y(), &s[i])) return false;
      mean_i += s[i];
    }
    mean_i /= n;
    for (float v : s) var_i += (v - mean_i) * (v - mean_i);
    alpha = std::sqrt(std::max(var_i, 1e-9) / var_t);
    beta = mean_i - alpha * mean_t;
  }
  bool converged = false;
  for (int it = 0; it < max_iterations && !converged; ++it) {
    Eigen::Matrix4d H = Eigen::Matrix4d::Zero();
    Eigen::Vector4d g = Eigen::Vector4d::Zero();
    for (size_t i = 0; i < n; ++i) {
      const double x = x_j.x() + d.x() + offsets[i].x();
      const double y = x_j.y() + d.y() + offsets[i].y();
      float v, gx, gy;
      if (!Sample(target.image, x, y, &v) || !Sample(target.gx, x, y, &gx) || !Sample(target.gy, x, y, &gy)) {
        return false;
      }
      const double r = v - (alpha * tmpl[i] + beta);
      const Eigen::Vector4d J(gx, gy, -tmpl[i], -1.0);
      H.noalias() += J * J.transpose();
      g.noalias() += J * r;
    }
    const Eigen::Vector4d step = H.ldlt().solve(-g);
    if (!step.allFinite()) return false;
    d += step.head<2>();
    alpha += step(2);
    beta += step(3);
    if (d.norm() > 10.0) return false;
    converged = step.head<2>().norm() < 1e-3;
  }
  if (!converged) return false;
  // ZNCC of the aligned patch.
  std::vector<float> s(n);
  double mean_i = 0;
  for (size_t i = 0; i < n; ++i) {
    if (!Sample(target.image, x_j.x() + d.x() + offsets[i].x(), x_j.y() + d.y() + offsets[i].y(), &s[i])) {
      return false;
    }
    mean_i += s[i];
  }
  mean_i /= n;
  double cross = 0, var_i = 0;
  for (size_t i = 0; i < n; ++i) {
    cross += (s[i] - mean_i) * (tmpl[i] - mean_t);
    var_i += (s[i] - mean_i) * (s[i] - mean_i);
  }
  *zncc = var_i > 0 ? cross / std::sqrt(var_i * var_t) : 0.0;
  *d_out = d;
  return true;
}

}  // namespace

bool TrackRefinementOptions::Check(std::string* why) const {
  if (half_window < 1 || half_window > 32) {
    *why = "half_window must be in [1, 32]";
    return false;
  }
  if (max_iterations < 1) {
    *why = "max_iterations must be >= 1";
    return false;
  }
  if (!(max_shift_px > 0)) {
    *why = "max_shift_px must be > 0";
    return false;
  }
  if (!(min_zncc >= -1 && min_zncc <= 1)) {
    *why = "min_zncc must be in [-1, 1]";
    return false;
  }
  if (threads < 0) {
    *why = "threads must be >= 0";
    return false;
  }
  return true;
}

cv::Mat UndistortedGrey(const cv::Mat& color, const PinholeCamera& camera) {
  cv::Mat grey;
  if (color.channels() == 3) {
    cv::cvtColor(color, grey, cv::COLOR_BGR2GRAY);
  } else {
    grey = color;
  }
  cv::Mat grey_f;
  grey.convertTo(grey_f, CV_32F);
  if (!camera.HasDistortion()) return grey_f;
  // Ideal pixel -> ray -> distorted pixel: the map cv::remap wants (destination to source).
  const PinholeCamera ideal = camera.WithoutDistortion();
  cv::Mat map(grey_f.size(), CV_32FC2);
  for (int v = 0; v < map.rows; ++v) {
    auto* row = map.ptr<cv::Vec2f>(v);
    for (int u = 0; u < map.cols; ++u) {
      const Eigen::Vector2d raw = camera.Project(ideal.Unproject(Eigen::Vector2d(u, v), 1.0));
      row[u] = cv::Vec2f(static_cast<float>(raw.x()), static_cast<float>(raw.y()));
    }
  }
  cv::Mat out;
  cv::remap(grey_f, out, map, cv::noArray(), cv::INTER_LINEAR, cv::BORDER_CONSTANT, 0);
  return out;
}

TrackRefinementStats RefineTrackObservations(const PinholeCamera& ideal, const std::map<int, cv::Mat>& images,
                                             const std::vector<Rigid3d>& world_from_camera,
                                             const TrackRefinementOptions& options, std::vector<Track>* tracks) {
  const auto start = std::chrono::steady_clock::now();
  TrackRefinementStats stats;
  std::map<int, GradientImage> gradient;
  for (const auto& [frame, image] : images) gradient[frame] = WithGradients(image);

  std::vector<Eigen::Vector2d> grid;
  for (int y = -options.half_window; y <= options.half_window; ++y) {
    for (int x = -options.half_window; x <= options.half_window; ++x) grid.emplace_back(x, y);
  }
  const auto rotation = [&](int frame) -> Eigen::Matrix3d {
    if (frame < 0 || frame >= static_cast<int>(world_from_camera.size())) return Eigen::Matrix3d::Identity();
    return world_from_camera[frame].rotation();
  };

  std::atomic<size_t> next{0};
  std::mutex mutex;
  std::vector<double> shifts;
  const auto work = [&] {
    TrackRefinementStats local;
    std::vector<double> local_shifts;
    std::vector<float> tmpl(grid.size());
    for (size_t t = next++; t < tracks->size(); t = next++) {
      Track& track = (*tracks)[t];
      std::vector<int> in_images;  // observation indices with an image, by frame
      for (size_t o = 0; o < track.observations.size(); ++o) {
        if (gradient.count(track.observations[o].frame)) in_images.push_back(static_cast<int>(o));
      }
      if (in_images.size() < 2) continue;
      std::sort(in_images.begin(), in_images.end(),
                [&](int a, int b) { return track.observations[a].frame < track.observations[b].frame; });
      ++local.tracks;
      // The reference: the middle key frame of the track (the smallest rotation to the others).
      const int ref = in_images[in_images.size() / 2];
      const TrackObservation& r = track.observations[ref];
      const GradientImage& ref_image = gradient.at(r.frame);
      bool ok = true;
      for (size_t i = 0; i < grid.size() && ok; ++i) {
        ok = Sample(ref_image.image, r.pixel.x() + grid[i].x(), r.pixel.y() + grid[i].y(), &tmpl[i]);
      }
      for (int o : in_images) {
        if (o == ref) continue;
        ++local.observations;
        TrackObservation& obs = track.observations[o];
        Eigen::Matrix2d A = Eigen::Matrix2d::Identity();
        if (options.rotation_prewarp) {
          const Eigen::Matrix3d j_from_ref = rotation(obs.frame).transpose() * rotation(r.frame);
          A = InfiniteHomographyJacobian(ideal, j_from_ref, r.pixel);
        }
        Eigen::Vector2d d;
        double zncc = 0.0;
        if (ok && Align(tmpl, grid, gradient.at(obs.frame), obs.pixel, A, options.max_iterations, &d, &zncc) &&
            d.norm() <= options.max_shift_px && zncc >= options.min_zncc) {
          obs.pixel += d;
          ++local.refined;
          local_shifts.push_back(d.norm());
        } else {
          ++local.rejected;
        }
      }
    }
    std::lock_guard lock(mutex);
    stats.tracks += local.tracks;
    stats.observations += local.observations;
    stats.refined += local.refined;
    stats.rejected += local.rejected;
    shifts.insert(shifts.end(), local_shifts.begin(), local_shifts.end());
  };
  const int threads =
      options.threads > 0 ? options.threads : std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
  std::vector<std::thread> pool;
  for (int i = 1; i < threads; ++i) pool.emplace_back(work);
  work();
  for (std::thread& t : pool) t.join();
  if (!shifts.empty()) {
    std::nth_element(shifts.begin(), shifts.begin() + shifts.size() / 2, shifts.end());
    stats.median_shift_px = shifts[shifts.size() / 2];
  }
  stats.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return stats;
}

}  // namespace rgbd
