#include "worker/features/matching.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <memory>
#include <mutex>
#include <opencv2/calib3d.hpp>
#include <opencv2/flann.hpp>
#include <optional>

namespace rgbd {

bool MatchOptions::Check(std::string* why) const {
  if (!(ratio > 0 && ratio <= 1)) return *why = "match.ratio must be in (0, 1]", false;
  if (kd_trees < 1) return *why = "match.kd_trees must be >= 1", false;
  if (checks < 1) return *why = "match.checks must be >= 1", false;
  return true;
}

bool VerificationOptions::Check(std::string* why) const {
  if (!(f_threshold_px > 0)) return *why = "verification.f_threshold_px must be > 0", false;
  if (!(h_threshold_px > 0)) return *why = "verification.h_threshold_px must be > 0", false;
  if (max_iterations < 1) return *why = "verification.max_iterations must be >= 1", false;
  if (!(confidence > 0 && confidence < 1)) return *why = "verification.confidence must be in (0, 1)", false;
  if (min_matches < 8) return *why = "verification.min_matches must be >= 8 (eight-point F)", false;
  if (!(homography_ratio > 0)) return *why = "verification.homography_ratio must be > 0", false;
  return true;
}

const char* TwoViewModelName(TwoViewModel model) {
  switch (model) {
    case TwoViewModel::kNone: return "none";
    case TwoViewModel::kFundamental: return "fundamental";
    case TwoViewModel::kHomography: return "homography";
  }
  return "?";
}

namespace {

// FLANN's randomised k-d trees shuffle and pick split dimensions from the calling thread's
// cv::theRNG() (or, in an OpenCV built with OPENCV_FLANN_USE_STD_RAND, the C library's one global
// rand(): opencv2/flann/random.h), so an index depended on everything that thread (or the process)
// drew before: an earlier job or test, the RANSAC of the last pair. Each index is built from a
// fixed seed instead (the global one under a lock): it is then a function of its descriptors alone.
std::shared_ptr<cv::flann::Index> MakeIndex(const cv::Mat& descriptors, const MatchOptions& options) {
  static std::mutex rand_mutex;
  std::lock_guard<std::mutex> lock(rand_mutex);
  std::srand(0x5eed);
  cv::theRNG().state = 0x5eed;
  return std::make_shared<cv::flann::Index>(descriptors, cv::flann::KDTreeIndexParams(options.kd_trees));
}

}  // namespace

void BuildMatchIndex(FrameFeatures* features, const MatchOptions& options) {
  if (features->index || features->descriptors.rows < 2) return;
  features->index = MakeIndex(features->descriptors, options);
}

namespace {

// For every row of `query`, the two nearest rows of `train`: indices and squared distances.
void KnnTwo(const FrameFeatures& train, const cv::Mat& query, const MatchOptions& options, cv::Mat* indices,
            cv::Mat* distances) {
  std::shared_ptr<cv::flann::Index> index = train.index;
  if (!index) {
    index = MakeIndex(train.descriptors, options);
  }
  index->knnSearch(query, *indices, *distances, 2, cv::flann::SearchParams(options.checks));
}

}  // namespace

std::vector<FeatureMatch> MatchFeatures(const FrameFeatures& a, const FrameFeatures& b,
                                        const MatchOptions& options) {
  std::vector<FeatureMatch> matches;
  // The ratio test needs two neighbours in b.
  if (a.descriptors.rows < 1 || b.descriptors.rows < 2) return matches;
  cv::Mat indices_ab, distances_ab;
  KnnTwo(b, a.descriptors, options, &indices_ab, &distances_ab);

  cv::Mat indices_ba;
  if (options.symmetric) {
    if (a.descriptors.rows < 2) return matches;
    cv::Mat distances_ba;
    KnnTwo(a, b.descriptors, options, &indices_ba, &distances_ba);
  }
  // FLANN's L2 returns squared distances: d1 < r d2  <=>  d1^2 < r^2 d2^2.
  const float ratio2 = static_cast<float>(options.ratio * options.ratio);
  for (int i = 0; i < a.descriptors.rows; ++i) {
    const int best = indices_ab.at<int>(i, 0);
    const float d1 = distances_ab.at<float>(i, 0);
    const float d2 = distances_ab.at<float>(i, 1);
    if (best < 0 || !(d1 < ratio2 * d2)) continue;
    if (options.symmetric && indices_ba.at<int>(best, 0) != i) continue;
    matches.push_back({i, best, std::sqrt(d1)});
  }
  return matches;
}

bool GuidedMatchOptions::Check(std::string* why) const {
  if (!(radius_px > 0)) return *why = "guided.radius_px must be > 0", false;
  if (!(min_depth_m > 0)) return *why = "guided.min_depth_m must be > 0", false;
  return true;
}

namespace {

// b's key points bucketed on a grid of cells `cell` pixels wide (undistorted pixels), for the
// candidates near a predicted position.
class KeyPointGrid {
 public:
  KeyPointGrid(const std::vector<Eigen::Vector2d>& pixels, const PinholeCamera& camera, double cell)
      : pixels_(pixels), cell_(cell) {
    cols_ = std::max(1, static_cast<int>(std::ceil(camera.width / cell)));
    rows_ = std::max(1, static_cast<int>(std::ceil(camera.height / cell)));
    start_.assign(cols_ * rows_ + 1, 0);
    std::vector<int> cell_of(pixels.size());
    for (size_t k = 0; k < pixels.size(); ++k) {
      cell_of[k] = Cell(pixels[k]);
      ++start_[cell_of[k] + 1];
    }
    for (size_t c = 1; c < start_.size(); ++c) start_[c] += start_[c - 1];
    items_.resize(pixels.size());
    std::vector<int> fill(start_.begin(), start_.end() - 1);
    for (size_t k = 0; k < pixels.size(); ++k) items_[fill[cell_of[k]]++] = static_cast<int>(k);
  }

  // Calls visit(k) for each key point within `radius` of p (radius <= cell).
  template <typename Visit>
  void Near(const Eigen::Vector2d& p, double radius, Visit&& visit) const {
    const int cx = static_cast<int>(std::floor(p.x() / cell_)), cy = static_cast<int>(std::floor(p.y() / cell_));
    for (int y = std::max(0, cy - 1); y <= std::min(rows_ - 1, cy + 1); ++y) {
      for (int x = std::max(0, cx - 1); x <= std::min(cols_ - 1, cx + 1); ++x) {
        const int c = y * cols_ + x;
        for (int i = start_[c]; i < start_[c + 1]; ++i) {
          if ((pixels_[items_[i]] - p).squaredNorm() <= radius * radius) visit(items_[i]);
        }
      }
    }
  }

 private:
  int Cell(const Eigen::Vector2d& p) const {
    const int x = std::clamp(static_cast<int>(std::floor(p.x() / cell_)), 0, cols_ - 1);
    const int y = std::clamp(static_cast<int>(std::floor(p.y() / cell_)), 0, rows_ - 1);
    return y * cols_ + x;
  }
  const std::vector<Eigen::Vector2d>& pixels_;
  double cell_;
  int cols_ = 1, rows_ = 1;
  std::vector<int> start_, items_;
};

}  // namespace

namespace {

// The best and second-best squared descriptor distances, among the key points of `to` near where
// key point k of `from` is predicted (its point's projection, or its epipolar segment without one).
struct GuidedCandidate {
  int best = -1;
  float d1 = std::numeric_limits<float>::infinity(), d2 = std::numeric_limits<float>::infinity();
};

class GuidedSearch {
 public:
  GuidedSearch(const FrameFeatures& from, const FrameFeatures& to, const std::vector<char>& has_point,
               const std::vector<Eigen::Vector3d>& points, const Rigid3d& to_from_from, const PinholeCamera& camera,
               const GuidedMatchOptions& options)
      : from_(from),
        to_(to),
        has_point_(has_point),
        points_(points),
        rotation_(to_from_from.rotation()),
        translation_(to_from_from.translation()),
        camera_(camera),
        options_(options),
        grid_(to.undistorted_pixels, camera, options.radius_px),
        seen_(to.descriptors.rows, -1) {}

  GuidedCandidate Search(int k) {
    GuidedCandidate out;
    const float* query = from_.descriptors.ptr<float>(k);
    const int dims = from_.descriptors.cols;
    auto visit = [&](int j) {
      if (seen_[j] == k) return;
      seen_[j] = k;
      const float d = cv::normL2Sqr(query, to_.descriptors.ptr<float>(j), dims);
      if (d < out.d1) {
        out.d2 = out.d1;
        out.d1 = d;
        out.best = j;
      } else if (d < out.d2) {
        out.d2 = d;
      }
    };
    const double radius = options_.radius_px;
    if (has_point_[k]) {
      const Eigen::Vector3d p = rotation_ * points_[k] + translation_;
      if (p.z() > 1e-6) grid_.Near(Pixel(p), radius, visit);
      return out;
    }
    // The epipolar segment: the ray's points at inverse depth rho in [0, 1 / min_depth] are
    // p(rho) = R ray + t rho (the other camera, over this one's depth), a straight segment in the
    // other image where p_z > 0; clipped to the image (widened by the radius), sampled every half
    // radius.
    const Eigen::Vector2d& x = from_.undistorted_pixels[k];
    const Eigen::Vector3d direction =
        rotation_ * Eigen::Vector3d((x.x() - camera_.cx) / camera_.fx, (x.y() - camera_.cy) / camera_.fy, 1.0);
    double rho_lo = 0.0, rho_hi = 1.0 / options_.min_depth_m;
    constexpr double kMinZ = 1e-3;
    if (std::abs(translation_.z()) < 1e-12) {
      if (direction.z() < kMinZ) return out;
    } else {
      const double rho_at = (kMinZ - direction.z()) / translation_.z();  // p_z(rho_at) = kMinZ
      if (translation_.z() > 0) {
        rho_lo = std::max(rho_lo, rho_at);
      } else {
        rho_hi = std::min(rho_hi, rho_at);
      }
    }
    if (!(rho_lo <= rho_hi)) return out;
    const Eigen::Vector2d q0 = Pixel(direction + translation_ * rho_lo), q1 = Pixel(direction + translation_ * rho_hi);
    // Liang-Barsky clip of q0 + s (q1 - q0), s in [0, 1], to the widened image.
    const Eigen::Vector2d dq = q1 - q0;
    double s0 = 0.0, s1 = 1.0;
    const double bounds[4][2] = {{-dq.x(), q0.x() + radius},
                                 {dq.x(), camera_.width + radius - q0.x()},
                                 {-dq.y(), q0.y() + radius},
                                 {dq.y(), camera_.height + radius - q0.y()}};
    for (const auto& [pk, qk] : bounds) {
      if (std::abs(pk) < 1e-12) {
        if (qk < 0) return out;
        continue;
      }
      if (pk < 0) {
        s0 = std::max(s0, qk / pk);
      } else {
        s1 = std::min(s1, qk / pk);
      }
    }
    if (!(s0 <= s1)) return out;
    const Eigen::Vector2d start = q0 + s0 * dq, end = q0 + s1 * dq;
    const int samples = std::max(1, static_cast<int>(std::ceil((end - start).norm() / (0.5 * radius))));
    for (int i = 0; i <= samples; ++i) {
      grid_.Near(start + (end - start) * (static_cast<double>(i) / samples), radius, visit);
    }
    return out;
  }

 private:
  Eigen::Vector2d Pixel(const Eigen::Vector3d& p) const {
    return Eigen::Vector2d(camera_.fx * p.x() / p.z() + camera_.cx, camera_.fy * p.y() / p.z() + camera_.cy);
  }
  const FrameFeatures& from_;
  const FrameFeatures& to_;
  const std::vector<char>& has_point_;
  const std::vector<Eigen::Vector3d>& points_;
  Eigen::Matrix3d rotation_;
  Eigen::Vector3d translation_;
  const PinholeCamera& camera_;
  const GuidedMatchOptions& options_;
  KeyPointGrid grid_;
  std::vector<int> seen_;  // the query that last visited a candidate (no double visits)
};

}  // namespace

std::vector<FeatureMatch> MatchFeaturesGuided(const FrameFeatures& a, const FrameFeatures& b,
                                              const GuidedPoints& points_a, const GuidedPoints& points_b,
                                              const Rigid3d& b_from_a, const PinholeCamera& camera,
                                              const MatchOptions& options, const GuidedMatchOptions& guided) {
  std::vector<FeatureMatch> matches;
  const int na = a.descriptors.rows, nb = b.descriptors.rows;
  auto valid = [](const FrameFeatures& f, const GuidedPoints& p) {
    return f.descriptors.type() == CV_32F && p.has_point != nullptr && p.points != nullptr &&
           static_cast<int>(p.has_point->size()) == f.descriptors.rows &&
           static_cast<int>(p.points->size()) == f.descriptors.rows &&
           static_cast<int>(f.undistorted_pixels.size()) == f.descriptors.rows;
  };
  if (na < 2 || nb < 2 || a.descriptors.cols != b.descriptors.cols || !valid(a, points_a) || !valid(b, points_b)) {
    return matches;
  }
  const float ratio2 = static_cast<float>(options.ratio * options.ratio);
  auto passes = [&](const GuidedCandidate& c) { return c.best >= 0 && std::isfinite(c.d2) && c.d1 < ratio2 * c.d2; };
  GuidedSearch forward(a, b, *points_a.has_point, *points_a.points, b_from_a, camera, guided);
  // Per key point of b, the key point of a that chose it with the lowest distance (one-to-one).
  std::vector<int> chosen_by(nb, -1);
  std::vector<float> chosen_distance(nb, std::numeric_limits<float>::infinity());
  for (int k = 0; k < na; ++k) {
    const GuidedCandidate c = forward.Search(k);
    if (!passes(c) || !(c.d1 < chosen_distance[c.best])) continue;
    chosen_distance[c.best] = c.d1;
    chosen_by[c.best] = k;
  }
  // The symmetric check, searched the other way (b's points into a).
  std::optional<GuidedSearch> backward;
  if (options.symmetric)
    backward.emplace(b, a, *points_b.has_point, *points_b.points, b_from_a.inverse(), camera, guided);
  for (int j = 0; j < nb; ++j) {
    if (chosen_by[j] < 0) continue;
    if (backward && backward->Search(j).best != chosen_by[j]) continue;
    matches.push_back({chosen_by[j], j, std::sqrt(chosen_distance[j])});
  }
  std::sort(matches.begin(), matches.end(),
            [](const FeatureMatch& x, const FeatureMatch& y) { return x.index_a < y.index_a; });
  return matches;
}

VerificationResult VerifyMatches(const FrameFeatures& a, const FrameFeatures& b,
                                 const std::vector<FeatureMatch>& matches,
                                 const VerificationOptions& options) {
  VerificationResult result;
  result.num_input = static_cast<int>(matches.size());
  if (static_cast<int>(matches.size()) < options.min_matches) return result;
  std::vector<cv::Point2f> points_a, points_b;
  points_a.reserve(matches.size());
  points_b.reserve(matches.size());
  for (const FeatureMatch& match : matches) {
    const Eigen::Vector2d& pa = a.undistorted_pixels[match.index_a];
    const Eigen::Vector2d& pb = b.undistorted_pixels[match.index_b];
    points_a.emplace_back(static_cast<float>(pa.x()), static_cast<float>(pa.y()));
    points_b.emplace_back(static_cast<float>(pb.x()), static_cast<float>(pb.y()));
  }
  // OpenCV's RANSAC draws from cv::theRNG(); seed it so runs repeat.
  cv::theRNG().state = 0x5eed;
  std::vector<uchar> mask_f, mask_h;
  const cv::Mat f = cv::findFundamentalMat(points_a, points_b, cv::FM_RANSAC, options.f_threshold_px,
                                           options.confidence, options.max_iterations, mask_f);
  const cv::Mat h = cv::findHomography(points_a, points_b, cv::RANSAC, options.h_threshold_px, mask_h,
                                       options.max_iterations, options.confidence);
  auto count = [](const std::vector<uchar>& mask) {
    int n = 0;
    for (uchar m : mask) n += m != 0;
    return n;
  };
  const int inliers_f = f.empty() ? 0 : count(mask_f);
  const int inliers_h = h.empty() ? 0 : count(mask_h);
  const std::vector<uchar>* mask = nullptr;
  if (inliers_h > 0 && inliers_h >= options.homography_ratio * inliers_f) {
    result.model = TwoViewModel::kHomography;
    mask = &mask_h;
  } else if (inliers_f > 0) {
    result.model = TwoViewModel::kFundamental;
    mask = &mask_f;
  } else {
    return result;
  }
  for (size_t k = 0; k < matches.size(); ++k) {
    if ((*mask)[k]) result.inliers.push_back(matches[k]);
  }
  // Fewer inliers than a minimal model needs are no verified geometry.
  if (static_cast<int>(result.inliers.size()) < 8) {
    result.inliers.clear();
    result.model = TwoViewModel::kNone;
  }
  return result;
}

}  // namespace rgbd
