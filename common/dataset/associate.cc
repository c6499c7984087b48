#include "common/dataset/associate.h"

#include <algorithm>
#include <cmath>

namespace rgbd {

std::vector<TimestampMatch> AssociateTimestamps(const std::vector<double>& first, const std::vector<double>& second,
                                                double max_dt) {
  struct Candidate {
    double dt;
    size_t first, second;
  };
  std::vector<Candidate> candidates;
  size_t lower = 0;
  for (size_t a = 0; a < first.size(); ++a) {
    while (lower < second.size() && second[lower] < first[a] - max_dt) ++lower;
    for (size_t b = lower; b < second.size() && second[b] <= first[a] + max_dt; ++b) {
      candidates.push_back({std::abs(second[b] - first[a]), a, b});
    }
  }
  std::sort(candidates.begin(), candidates.end(), [](const Candidate& x, const Candidate& y) {
    return x.dt != y.dt ? x.dt < y.dt : (x.first != y.first ? x.first < y.first : x.second < y.second);
  });
  std::vector<bool> first_used(first.size()), second_used(second.size());
  std::vector<TimestampMatch> matches;
  for (const Candidate& candidate : candidates) {
    if (first_used[candidate.first] || second_used[candidate.second]) continue;
    first_used[candidate.first] = second_used[candidate.second] = true;
    matches.push_back({candidate.first, candidate.second});
  }
  std::sort(matches.begin(), matches.end(),
            [](const TimestampMatch& x, const TimestampMatch& y) { return x.first < y.first; });
  return matches;
}

}  // namespace rgbd
