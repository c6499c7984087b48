#include "worker/features/matching.h"

#include <cstdlib>
#include <memory>
#include <mutex>
#include <opencv2/calib3d.hpp>
#include <opencv2/flann.hpp>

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
