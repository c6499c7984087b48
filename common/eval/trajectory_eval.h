// Trajectory accuracy as the TUM RGB-D benchmark defines it (Sturm et al., IROS 2012).
//
// ATE: estimated and true poses are associated by timestamp (within max_dt, associate.h), the
// estimated positions are aligned to the true ones by the one rigid transform (Horn / Umeyama,
// no scale for RGB-D; with scale for monocular results) that minimises the squared residuals, and
// the statistics of the remaining position residuals are reported.
//
// RPE over `delta` seconds: for every estimated pose i, the pose j closest in time to t_i + delta
// (only pairs whose interval is at least delta - max_dt, so the end of the sequence does not
// contribute shortened intervals); both are associated with the ground truth within max_dt; the
// error is E = (gt_i^-1 gt_j)^-1 (est_i^-1 est_j), reported as the norm of its translation (and,
// separately, the angle of its rotation).
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "absl/status/statusor.h"
#include "common/dataset/dataset.h"

namespace rgbd {

struct ErrorStatistics {
  double rmse = 0.0;
  double mean = 0.0;
  double median = 0.0;
  double std = 0.0;  // population standard deviation
  double min = 0.0;
  double max = 0.0;
  size_t count = 0;
};
ErrorStatistics ComputeStatistics(std::vector<double> errors);

struct EvalOptions {
  double max_dt = 0.02;         // association window, seconds
  double rpe_delta = 1.0;       // RPE interval, seconds
  bool align_scale = false;     // ATE with a similarity (monocular / RGB-only models)
};

struct TrajectoryEvaluation {
  size_t pairs = 0;                      // associated (estimate, ground truth) pairs
  ErrorStatistics ate;                   // metres
  ErrorStatistics rpe_translation;       // metres per rpe_delta
  ErrorStatistics rpe_rotation_deg;      // degrees per rpe_delta
  Rigid3d gt_from_est = Rigid3d::Identity();  // the ATE alignment (rotation and translation)
  double scale = 1.0;                    // the ATE alignment's scale (1 unless align_scale)
  nlohmann::json ToJson() const;         // {"pairs", "ate": {...}, "rpe_1s": {...}, ...}
  std::string ToText() const;
};

// Fails when fewer than 3 pairs associate (the alignment is undetermined).
absl::StatusOr<TrajectoryEvaluation> EvaluateTrajectory(const std::vector<StampedPose>& ground_truth,
                                                        const std::vector<StampedPose>& estimate,
                                                        const EvalOptions& options = {});

}  // namespace rgbd
