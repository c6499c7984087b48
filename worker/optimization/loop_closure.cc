#include "worker/optimization/loop_closure.h"

#include <algorithm>
#include <cmath>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "worker/estimators/ransac.h"
#include "worker/estimators/similarity_transform.h"

namespace rgbd {

bool LoopClosureOptions::Check(std::string* why) const {
  auto fail = [why](const std::string& message) {
    if (why != nullptr) *why = message;
    return false;
  };
  if (min_frame_gap < 1) return fail("min_frame_gap must be >= 1");
  if (!(max_distance_m > 0)) return fail("max_distance_m must be > 0");
  if (!(max_angle_deg > 0)) return fail("max_angle_deg must be > 0");
  if (max_candidates_per_frame < 1) return fail("max_candidates_per_frame must be >= 1");
  if (min_matches < 3) return fail("min_matches must be >= 3");
  if (!match.Check(why)) return false;
  if (!(ransac_threshold_m > 0)) return fail("ransac_threshold_m must be > 0");
  if (ransac_max_trials < 1) return fail("ransac_max_trials must be >= 1");
  if (min_inliers < 3) return fail("min_inliers must be >= 3");
  if (!(min_inlier_ratio >= 0 && min_inlier_ratio <= 1)) return fail("min_inlier_ratio must be in [0, 1]");
  if (!(max_disagreement_m > 0) || !(max_disagreement_deg > 0)) return fail("max_disagreement_* must be > 0");
  return true;
}

absl::StatusOr<LoopKeyFrame> MakeLoopKeyFrame(const RgbdFrame& frame, int frame_index,
                                              const RgbdCalibration& calibration, const SiftOptions& sift,
                                              double max_depth_m) {
  if (!calibration.depth_registered_to_color) {
    return absl::FailedPreconditionError("loop closure needs depth registered to the colour image");
  }
  if (frame.depth.empty() || frame.depth.type() != CV_16UC1) {
    return absl::InvalidArgumentError(absl::StrCat("frame ", frame_index, " has no 16-bit depth"));
  }
  LoopKeyFrame key_frame;
  key_frame.frame = frame_index;
  absl::StatusOr<FrameFeatures> features = ExtractSiftFeatures(frame.color, calibration.color, sift);
  if (!features.ok()) return features.status();
  key_frame.features = std::move(*features);
  const int n = key_frame.features.size();
  key_frame.points_in_camera.assign(n, Eigen::Vector3d::Zero());
  key_frame.has_point.assign(n, false);
  for (int k = 0; k < n; ++k) {
    const Eigen::Vector2d& raw = key_frame.features.raw_pixels[k];
    const int u = static_cast<int>(std::lround(raw.x())), v = static_cast<int>(std::lround(raw.y()));
    if (u < 0 || v < 0 || u >= frame.depth.cols || v >= frame.depth.rows) continue;
    const double z = frame.depth.at<uint16_t>(v, u) / calibration.depth_units_per_metre;
    if (!(z > 0) || z > max_depth_m) continue;
    key_frame.has_point[k] = true;
    key_frame.points_in_camera[k] = calibration.color.Unproject(raw, z);  // eq. 9
  }
  return key_frame;
}

bool VerifyLoop(const LoopKeyFrame& a, const LoopKeyFrame& b, const std::vector<FeatureMatch>& matches,
                const LoopClosureOptions& options, LoopEdge* edge) {
  std::vector<Eigen::Vector3d> points_in_a, points_in_b;
  for (const FeatureMatch& match : matches) {
    if (match.index_a < 0 || match.index_a >= static_cast<int>(a.has_point.size())) continue;
    if (match.index_b < 0 || match.index_b >= static_cast<int>(b.has_point.size())) continue;
    if (!a.has_point[match.index_a] || !b.has_point[match.index_b]) continue;
    points_in_a.push_back(a.points_in_camera[match.index_a]);
    points_in_b.push_back(b.points_in_camera[match.index_b]);
  }
  if (static_cast<int>(points_in_a.size()) < options.min_inliers) return false;
  RansacOptions ransac_options;
  ransac_options.max_error = options.ransac_threshold_m;
  ransac_options.max_num_trials = options.ransac_max_trials;
  ransac_options.random_seed = options.random_seed + static_cast<uint64_t>(a.frame) * 7919u + b.frame;
  // X = point in b, Y = point in a: the model is a_from_b.
  const RANSAC<RigidTransformEstimator> ransac(ransac_options);
  const RansacReport<Rigid3d> report = ransac.Estimate(points_in_b, points_in_a);
  if (!report.success || report.num_inliers < options.min_inliers ||
      report.num_inliers < options.min_inlier_ratio * static_cast<double>(points_in_a.size())) {
    return false;
  }
  LoopEdge result;
  result.frame_a = a.frame;
  result.frame_b = b.frame;
  std::vector<Eigen::Vector3d> inliers_a, inliers_b;
  for (size_t i = 0; i < points_in_a.size(); ++i) {
    if (!report.inlier_mask[i]) continue;
    inliers_a.push_back(points_in_a[i]);
    inliers_b.push_back(points_in_b[i]);
  }
  result.a_from_b = report.model;
  // Eq. 17 on the inliers; keep the sample's model if the refit is degenerate.
  Rigid3d refined;
  if (EstimateRigid3d(inliers_b, inliers_a, &refined)) result.a_from_b = refined;
  result.points_in_a = std::move(inliers_a);
  result.points_in_b = std::move(inliers_b);
  *edge = std::move(result);
  return true;
}

absl::StatusOr<std::vector<LoopEdge>> DetectLoopClosures(std::vector<LoopKeyFrame>& key_frames,
                                                         const std::vector<Rigid3d>& world_from_camera,
                                                         const LoopClosureOptions& options, LoopClosureStats* stats) {
  std::string why;
  if (!options.Check(&why)) return absl::InvalidArgumentError(absl::StrCat("loop closure options: ", why));
  for (const LoopKeyFrame& key_frame : key_frames) {
    if (key_frame.frame < 0 || key_frame.frame >= static_cast<int>(world_from_camera.size())) {
      return absl::InvalidArgumentError(absl::StrCat("loop key frame ", key_frame.frame, " has no pose"));
    }
  }
  LoopClosureStats local;
  LoopClosureStats& s = stats != nullptr ? *stats : local;
  s = LoopClosureStats();
  std::vector<LoopEdge> loops;
  const double cos_max_angle = std::cos(options.max_angle_deg * M_PI / 180.0);
  for (size_t ib = 0; ib < key_frames.size(); ++ib) {
    LoopKeyFrame& b = key_frames[ib];
    const Rigid3d& world_from_b = world_from_camera[b.frame];
    struct Candidate {
      size_t index;
      std::vector<FeatureMatch> matches;
    };
    std::vector<Candidate> candidates;
    for (size_t ia = 0; ia < ib; ++ia) {
      LoopKeyFrame& a = key_frames[ia];
      if (b.frame - a.frame < options.min_frame_gap) continue;
      ++s.pairs_considered;
      const Rigid3d& world_from_a = world_from_camera[a.frame];
      if ((world_from_a.translation() - world_from_b.translation()).norm() > options.max_distance_m) continue;
      if (world_from_a.rotation().col(2).dot(world_from_b.rotation().col(2)) < cos_max_angle) continue;
      ++s.pose_candidates;
      BuildMatchIndex(&a.features, options.match);
      std::vector<FeatureMatch> matches = MatchFeatures(a.features, b.features, options.match);
      if (static_cast<int>(matches.size()) < options.min_matches) continue;
      candidates.push_back({ia, std::move(matches)});
    }
    std::sort(candidates.begin(), candidates.end(),
              [](const Candidate& x, const Candidate& y) { return x.matches.size() > y.matches.size(); });
    if (static_cast<int>(candidates.size()) > options.max_candidates_per_frame) {
      candidates.resize(options.max_candidates_per_frame);
    }
    for (const Candidate& candidate : candidates) {
      ++s.appearance_candidates;
      const LoopKeyFrame& a = key_frames[candidate.index];
      LoopEdge edge;
      if (!VerifyLoop(a, b, candidate.matches, options, &edge)) {
        ++s.rejected_ransac;
        continue;
      }
      const Rigid3d estimated_a_from_b = world_from_camera[a.frame].inverse() * world_from_b;
      const Rigid3d difference = estimated_a_from_b.inverse() * edge.a_from_b;
      if (difference.translation().norm() > options.max_disagreement_m ||
          RotationAngleDeg(difference) > options.max_disagreement_deg) {
        ++s.rejected_disagreement;
        continue;
      }
      ++s.verified;
      loops.push_back(std::move(edge));
    }
  }
  return loops;
}

}  // namespace rgbd
