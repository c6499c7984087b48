#include "worker/evaluation/depth_consistency.h"

#include <algorithm>
#include <array>
#include <cmath>

namespace rgbd {
namespace {

// The depth image's point at integer pixel (x, y), or false where there is no depth.
bool PointAt(const cv::Mat& depth_m, const PinholeCamera& camera, int x, int y, Eigen::Vector3d* point) {
  if (x < 0 || y < 0 || x >= depth_m.cols || y >= depth_m.rows) return false;
  const float z = depth_m.at<float>(y, x);
  if (!(z > 0.0f)) return false;
  *point = {(x - camera.cx) * z / camera.fx, (y - camera.cy) * z / camera.fy, z};
  return true;
}

// The pixel a point in the camera's frame projects to (rounded), or false behind the camera.
bool PixelOf(const PinholeCamera& camera, const Eigen::Vector3d& point, int* x, int* y) {
  if (!(point.z() > 0.0)) return false;
  *x = static_cast<int>(std::lround(camera.fx * point.x() / point.z() + camera.cx));
  *y = static_cast<int>(std::lround(camera.fy * point.y() / point.z() + camera.cy));
  return true;
}

// Where a point of another frame, in b's camera, meets b's depth: b's point at that pixel and its
// normal. False off the image, on no depth, or where b's surface has no normal (an edge).
bool Associate(const cv::Mat& depth_b, const PinholeCamera& camera, const Eigen::Vector3d& in_b, double max_step,
               Eigen::Vector3d* target, Eigen::Vector3d* normal) {
  int x, y;
  if (!PixelOf(camera, in_b, &x, &y) || !PointAt(depth_b, camera, x, y, target)) return false;
  std::array<Eigen::Vector3d, 4> n;
  if (!PointAt(depth_b, camera, x - 1, y, &n[0]) || !PointAt(depth_b, camera, x + 1, y, &n[1]) ||
      !PointAt(depth_b, camera, x, y - 1, &n[2]) || !PointAt(depth_b, camera, x, y + 1, &n[3])) {
    return false;
  }
  const double step = max_step * target->z();
  for (const Eigen::Vector3d& p : n) {
    if (std::abs(p.z() - target->z()) > step) return false;
  }
  const Eigen::Vector3d cross = (n[1] - n[0]).cross(n[3] - n[2]);
  const double norm = cross.norm();
  if (!(norm > 0.0)) return false;
  *normal = cross / norm;
  return true;
}

// Accumulates |distance| samples: their truncated sum, and a histogram for the median.
class DistanceHistogram {
 public:
  explicit DistanceHistogram(double truncation) : truncation_(truncation), bins_(kBins + 1, 0) {}
  void Add(double distance) {
    const double d = std::abs(distance);
    truncated_sum_ += std::min(d, truncation_);
    within_ += d < truncation_ ? 1 : 0;
    const int bin = d >= truncation_ ? kBins : static_cast<int>(d / truncation_ * kBins);
    ++bins_[static_cast<size_t>(std::min(bin, kBins))];
    ++count_;
  }

  int64_t count() const { return count_; }
  double truncated_mean() const { return count_ > 0 ? truncated_sum_ / count_ : 0.0; }
  double within() const { return count_ > 0 ? static_cast<double>(within_) / count_ : 0.0; }
  // The median to the bin's width (truncation / kBins); the truncation when more than half are beyond.
  double median() const {
    int64_t seen = 0;
    for (int bin = 0; bin < kBins; ++bin) {
      seen += bins_[static_cast<size_t>(bin)];
      if (2 * seen >= count_) return (bin + 0.5) * truncation_ / kBins;
    }
    return truncation_;
  }

 private:
  static constexpr int kBins = 1000;
  const double truncation_;
  std::vector<int64_t> bins_;
  double truncated_sum_ = 0.0;
  int64_t within_ = 0;
  int64_t count_ = 0;
};

// Samples of a moved into b (b_from_a): each associated one goes to `add` with its distance.
template <typename Add>
void ScoreDirection(const cv::Mat& depth_a, const cv::Mat& depth_b, const PinholeCamera& camera,
                    const Rigid3d& b_from_a, int stride, double max_step, Add add) {
  Eigen::Vector3d point, target, normal;
  for (int y = 0; y < depth_a.rows; y += stride) {
    for (int x = 0; x < depth_a.cols; x += stride) {
      if (!PointAt(depth_a, camera, x, y, &point)) continue;
      const Eigen::Vector3d in_b = b_from_a * point;
      if (!Associate(depth_b, camera, in_b, max_step, &target, &normal)) continue;
      add(normal.dot(in_b - target), point.z(), target.z());
    }
  }
}

}  // namespace

nlohmann::json DepthConsistencyScore::ToJson() const {
  return {{"pairs", pairs},
          {"samples", samples},
          {"truncated_mean_m", truncated_mean_m},
          {"median_abs_m", median_abs_m},
          {"within_truncation", within_truncation},
          {"median_sigmas", median_sigmas}};
}

std::vector<std::pair<int, int>> SelectConsistencyPairs(const std::vector<cv::Mat>& depth_m,
                                                        const std::vector<double>& timestamps,
                                                        const PinholeCamera& camera,
                                                        const std::vector<Rigid3d>& reference,
                                                        const DepthConsistencyOptions& options) {
  const int n = static_cast<int>(std::min({depth_m.size(), timestamps.size(), reference.size()}));
  // The overlap is judged on a coarse grid: it only ranks and gates pairs.
  const int stride = 4 * std::max(1, options.stride);
  std::vector<std::pair<double, std::pair<int, int>>> candidates;
  for (int a = 0; a < n; ++a) {
    for (int b = a + 1; b < n; ++b) {
      if (std::abs(timestamps[b] - timestamps[a]) < options.min_time_gap_s) continue;
      const Rigid3d b_from_a = reference[b].inverse() * reference[a];
      int64_t valid = 0, landed = 0;
      Eigen::Vector3d point, target;
      for (int y = 0; y < depth_m[a].rows; y += stride) {
        for (int x = 0; x < depth_m[a].cols; x += stride) {
          if (!PointAt(depth_m[a], camera, x, y, &point)) continue;
          ++valid;
          const Eigen::Vector3d in_b = b_from_a * point;
          int u, v;
          // Landing on b's depth near the point: seen by both, not occluded.
          if (PixelOf(camera, in_b, &u, &v) && PointAt(depth_m[b], camera, u, v, &target) &&
              std::abs(target.z() - in_b.z()) < 0.1) {
            ++landed;
          }
        }
      }
      const double overlap = valid > 0 ? static_cast<double>(landed) / valid : 0.0;
      if (overlap >= options.min_overlap) candidates.push_back({overlap, {a, b}});
    }
  }
  std::stable_sort(candidates.begin(), candidates.end(),
                   [](const auto& l, const auto& r) { return l.first > r.first; });
  if (candidates.size() > static_cast<size_t>(std::max(0, options.max_pairs))) {
    candidates.resize(static_cast<size_t>(std::max(0, options.max_pairs)));
  }
  std::vector<std::pair<int, int>> pairs;
  for (const auto& candidate : candidates) pairs.push_back(candidate.second);
  std::sort(pairs.begin(), pairs.end());
  return pairs;
}

DepthConsistencyScore ScoreDepthConsistency(const std::vector<cv::Mat>& depth_m, const PinholeCamera& camera,
                                            const std::vector<Rigid3d>& poses,
                                            const std::vector<std::pair<int, int>>& pairs,
                                            const DepthConsistencyOptions& options) {
  DistanceHistogram histogram(options.truncation_m);
  DistanceHistogram sigmas(10.0);  // the normalised distances, to 10 sigmas
  DepthConsistencyScore score;
  const int stride = std::max(1, options.stride);
  for (const auto& [a, b] : pairs) {
    if (a < 0 || b < 0 || static_cast<size_t>(std::max(a, b)) >= std::min(depth_m.size(), poses.size())) continue;
    const Rigid3d b_from_a = poses[b].inverse() * poses[a];
    auto add = [&](double distance, double z_a, double z_b) {
      histogram.Add(distance);
      const double sigma_a = std::max(options.noise_coefficient * z_a * z_a, options.min_noise_sigma_m);
      const double sigma_b = std::max(options.noise_coefficient * z_b * z_b, options.min_noise_sigma_m);
      sigmas.Add(distance / std::sqrt(sigma_a * sigma_a + sigma_b * sigma_b));
    };
    ScoreDirection(depth_m[a], depth_m[b], camera, b_from_a, stride, options.max_depth_step, add);
    ScoreDirection(depth_m[b], depth_m[a], camera, b_from_a.inverse(), stride, options.max_depth_step, add);
    ++score.pairs;
  }
  score.samples = histogram.count();
  score.truncated_mean_m = histogram.truncated_mean();
  score.median_abs_m = histogram.median();
  score.within_truncation = histogram.within();
  score.median_sigmas = sigmas.median();
  return score;
}

}  // namespace rgbd
