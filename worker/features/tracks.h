// Tracks: the union of pairwise matches into multi-view feature tracks, the paper's
// D = {p_j^i | 1 <= i <= N, 1 <= j <= M} (Tang et al. 2016, §3.3.1): track i is one scene point seen
// as key point p_j^i in each of its frames j.
//
// Pairwise matches (frame a, key point k) <-> (frame b, key point l) are joined with a union-find;
// each connected component is a track. A component holding two different key points of the same
// frame is contradictory (at least one of its matches is false) and is dropped as a whole; the
// count is reported.
#pragma once

#include <cstdint>
#include <unordered_map>
#include <vector>

#include "worker/features/matching.h"

namespace rgbd {

// One observation of a track: key point `keypoint` of frame `frame`.
struct TrackElement {
  int frame = 0;
  int keypoint = 0;
};

struct TrackBuildStats {
  int num_tracks = 0;              // tracks returned (>= 2 observations, no conflict)
  int num_conflicting_tracks = 0;  // components dropped for two key points in one frame
  int num_observations = 0;        // observations in the returned tracks
};

class TrackBuilder {
 public:
  // Adds the matches between key points of frames a and b (a != b). Frames are any integer ids.
  void AddMatches(int frame_a, int frame_b, const std::vector<FeatureMatch>& matches);

  // The tracks, each sorted by frame; order of tracks by their first observation.
  std::vector<std::vector<TrackElement>> Build(TrackBuildStats* stats = nullptr) const;

 private:
  static uint64_t Key(int frame, int keypoint) {
    return (static_cast<uint64_t>(static_cast<uint32_t>(frame)) << 32) | static_cast<uint32_t>(keypoint);
  }
  int NodeOf(int frame, int keypoint);
  int Find(int node) const;

  std::unordered_map<uint64_t, int> node_of_key_;
  std::vector<TrackElement> elements_;
  mutable std::vector<int> parent_;
};

}  // namespace rgbd
