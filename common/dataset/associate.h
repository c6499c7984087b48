// Association of two timestamp sequences, as the TUM benchmark's associate.py does it: every pair
// closer than max_dt is a candidate; candidates are taken by increasing time difference, each
// element used at most once. The result is sorted by the first sequence's order.
#pragma once

#include <cstddef>
#include <utility>
#include <vector>

namespace rgbd {

struct TimestampMatch {
  size_t first = 0;   // index into the first sequence
  size_t second = 0;  // index into the second sequence
};

// Both inputs must be sorted ascending.
std::vector<TimestampMatch> AssociateTimestamps(const std::vector<double>& first, const std::vector<double>& second,
                                                double max_dt);

}  // namespace rgbd
