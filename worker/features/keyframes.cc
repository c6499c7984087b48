#include "worker/features/keyframes.h"

namespace rgbd {

bool KeyFrameOptions::Check(std::string* why) const {
  if (!(min_baseline_m >= 0)) return *why = "key_frames.min_baseline_m must be >= 0", false;
  if (!(max_correspondence_ratio > 0 && max_correspondence_ratio <= 1)) {
    return *why = "key_frames.max_correspondence_ratio must be in (0, 1]", false;
  }
  if (!(min_correspondence_ratio >= 0 && min_correspondence_ratio < max_correspondence_ratio)) {
    return *why = "key_frames.min_correspondence_ratio must be in [0, max_correspondence_ratio)", false;
  }
  return true;
}

KeyFrameDecision DecideKeyFrame(const Rigid3d& world_from_previous_key, const Rigid3d& world_from_candidate,
                                int num_candidate_features, int num_matches_with_previous_key,
                                const KeyFrameOptions& options) {
  KeyFrameDecision decision;
  decision.baseline_m = (world_from_candidate.translation() - world_from_previous_key.translation()).norm();
  decision.correspondence_ratio =
      num_candidate_features > 0
          ? static_cast<double>(num_matches_with_previous_key) / num_candidate_features
          : 1.0;
  decision.is_key_frame = decision.correspondence_ratio < options.max_correspondence_ratio &&
                          (decision.baseline_m > options.min_baseline_m ||
                           decision.correspondence_ratio < options.min_correspondence_ratio);
  return decision;
}

}  // namespace rgbd
