#include "worker/estimators/ransac.h"

#include <cmath>
#include <limits>

namespace rgbd {

bool RansacOptions::Check(std::string* why) const {
  auto fail = [why](const char* reason) {
    if (why != nullptr) *why = reason;
    return false;
  };
  if (!(max_error > 0.0) || !std::isfinite(max_error)) return fail("RansacOptions.max_error must be > 0 and finite");
  if (!(confidence > 0.0 && confidence < 1.0)) return fail("RansacOptions.confidence must lie in (0, 1)");
  if (max_num_trials < 1) return fail("RansacOptions.max_num_trials must be >= 1");
  if (min_num_trials < 0 || min_num_trials > max_num_trials)
    return fail("RansacOptions.min_num_trials must lie in [0, max_num_trials]");
  if (sample_size < 0) return fail("RansacOptions.sample_size must be >= 0 (0: the estimator's minimum)");
  return true;
}

int RansacRequiredTrials(int num_inliers, int num_data, int sample_size, double confidence) {
  if (num_data <= 0 || num_inliers <= 0) return std::numeric_limits<int>::max();
  const double inlier_ratio = static_cast<double>(num_inliers) / num_data;
  const double all_inlier_probability = std::pow(inlier_ratio, sample_size);
  if (all_inlier_probability >= 1.0) return 1;
  if (all_inlier_probability <= 0.0) return std::numeric_limits<int>::max();
  const double trials = std::log(1.0 - confidence) / std::log(1.0 - all_inlier_probability);
  if (!(trials < static_cast<double>(std::numeric_limits<int>::max()))) return std::numeric_limits<int>::max();
  return static_cast<int>(std::ceil(trials));
}

}  // namespace rgbd
