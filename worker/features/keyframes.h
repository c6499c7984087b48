// Key-frame selection (Tang et al. 2016, §3.3.2, eq. 8):
//   key frame  <=>  R_c < 90 %  and  B_l > 10 cm,
// where B_l is the Euclidean distance between the candidate's and the previous key frame's camera
// centres from the initial (depth odometry) poses, and R_c (after Seo et al. [37]) is the share of
// the candidate's features that match the previous key frame (verified matches / candidate's key
// points). Otherwise the next frame is the candidate. The first frame is always a key frame.
//
// Extension (off by default, min_correspondence_ratio = 0): eq. 8 has no lower bound on the
// overlap, so on a rotation-dominant sequence the first frame 10 cm away may share almost nothing
// with the previous key frame (fr1/rpy: R_c < 1 %). With min_correspondence_ratio > 0 a candidate
// whose R_c has fallen below it becomes a key frame whatever its baseline (still needing R_c < 90 %),
// which keeps consecutive key frames connected for the SfM.
#pragma once

#include <string>

#include "common/geometry/rigid3.h"

namespace rgbd {

struct KeyFrameOptions {
  double min_baseline_m = 0.10;            // B_l must exceed this (paper: 10 cm)
  double max_correspondence_ratio = 0.90;  // R_c must stay below this (paper: 90 %)
  double min_correspondence_ratio = 0.0;   // R_c below this forces a key frame (0 = eq. 8 only)

  bool Check(std::string* why) const;
};

struct KeyFrameDecision {
  bool is_key_frame = false;
  double baseline_m = 0.0;            // B_l
  double correspondence_ratio = 0.0;  // R_c in [0, 1]
};

// Eq. 8 for one candidate. `num_candidate_features` = 0 gives R_c = 1 (no overlap can be measured:
// not a key frame).
KeyFrameDecision DecideKeyFrame(const Rigid3d& world_from_previous_key, const Rigid3d& world_from_candidate,
                                int num_candidate_features, int num_matches_with_previous_key,
                                const KeyFrameOptions& options = {});

}  // namespace rgbd
