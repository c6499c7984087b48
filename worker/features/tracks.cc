#include "worker/features/tracks.h"

#include <algorithm>
#include <map>

namespace rgbd {

int TrackBuilder::NodeOf(int frame, int keypoint) {
  const auto [it, inserted] = node_of_key_.try_emplace(Key(frame, keypoint), static_cast<int>(elements_.size()));
  if (inserted) {
    elements_.push_back({frame, keypoint});
    parent_.push_back(it->second);
  }
  return it->second;
}

int TrackBuilder::Find(int node) const {
  int root = node;
  while (parent_[root] != root) root = parent_[root];
  while (parent_[node] != root) {  // path compression
    const int next = parent_[node];
    parent_[node] = root;
    node = next;
  }
  return root;
}

void TrackBuilder::AddMatches(int frame_a, int frame_b, const std::vector<FeatureMatch>& matches) {
  if (frame_a == frame_b) return;
  for (const FeatureMatch& match : matches) {
    const int a = Find(NodeOf(frame_a, match.index_a));
    const int b = Find(NodeOf(frame_b, match.index_b));
    if (a != b) parent_[std::max(a, b)] = std::min(a, b);
  }
}

std::vector<std::vector<TrackElement>> TrackBuilder::Build(TrackBuildStats* stats) const {
  std::map<int, std::vector<TrackElement>> components;  // keyed by root: the smallest node id
  for (int node = 0; node < static_cast<int>(elements_.size()); ++node) {
    components[Find(node)].push_back(elements_[node]);
  }
  TrackBuildStats local;
  std::vector<std::vector<TrackElement>> tracks;
  tracks.reserve(components.size());
  for (auto& [root, track] : components) {
    std::sort(track.begin(), track.end(), [](const TrackElement& x, const TrackElement& y) {
      return x.frame != y.frame ? x.frame < y.frame : x.keypoint < y.keypoint;
    });
    bool conflict = false;
    for (size_t k = 1; k < track.size(); ++k) conflict |= track[k].frame == track[k - 1].frame;
    if (conflict) {
      ++local.num_conflicting_tracks;
      continue;
    }
    if (track.size() < 2) continue;
    local.num_observations += static_cast<int>(track.size());
    tracks.push_back(std::move(track));
  }
  local.num_tracks = static_cast<int>(tracks.size());
  if (stats) *stats = local;
  return tracks;
}

}  // namespace rgbd
