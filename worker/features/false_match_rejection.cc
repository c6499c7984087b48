#include "worker/features/false_match_rejection.h"

#include <algorithm>
#include <numeric>
#include <random>

#include <Eigen/SVD>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"

namespace rgbd {

bool FalseMatchOptions::Check(std::string* why) const {
  if (!(uv_threshold_px > 0)) return *why = "rejection.uv_threshold_px must be > 0", false;
  if (!(xyz_threshold_m > 0)) return *why = "rejection.xyz_threshold_m must be > 0", false;
  if (sample_size < 1) return *why = "rejection.sample_size must be >= 1", false;
  if (max_iterations < 1) return *why = "rejection.max_iterations must be >= 1", false;
  if (min_image_inliers < 1) return *why = "rejection.min_image_inliers must be >= 1", false;
  if (!(max_depth_m > 0)) return *why = "rejection.max_depth_m must be > 0", false;
  return true;
}

bool TriangulateTrack(const std::vector<TrackObservation>& observations, const PinholeCamera& camera,
                      const std::vector<Rigid3d>& world_from_camera, Eigen::Vector3d* point_in_world) {
  if (observations.size() < 2) return false;
  // Each view gives two rows of A X = 0 with X homogeneous: x (P3 X) - P1 X, y (P3 X) - P2 X.
  Eigen::MatrixXd a(2 * observations.size(), 4);
  for (size_t k = 0; k < observations.size(); ++k) {
    const TrackObservation& o = observations[k];
    const Eigen::Matrix<double, 3, 4> camera_from_world =
        world_from_camera[o.frame].inverse().matrix().topRows<3>();
    const double x = (o.pixel.x() - camera.cx) / camera.fx;
    const double y = (o.pixel.y() - camera.cy) / camera.fy;
    a.row(2 * k) = x * camera_from_world.row(2) - camera_from_world.row(0);
    a.row(2 * k + 1) = y * camera_from_world.row(2) - camera_from_world.row(1);
  }
  const Eigen::JacobiSVD<Eigen::MatrixXd> svd(a, Eigen::ComputeFullV);
  const Eigen::Vector4d x = svd.matrixV().col(3);
  if (std::abs(x(3)) < 1e-12) return false;  // a point at infinity (no parallax)
  const Eigen::Vector3d point = x.head<3>() / x(3);
  for (const TrackObservation& o : observations) {
    if ((world_from_camera[o.frame].inverse() * point).z() <= 0) return false;
  }
  *point_in_world = point;
  return true;
}

namespace {

// Steps 3-18: the RANSAC over means of sampled 3D points. Returns the mean of the largest set of
// points within the threshold of a sample mean (or of all points when every set is empty).
Eigen::Vector3d RobustTrackPoint(const std::vector<Eigen::Vector3d>& points, const FalseMatchOptions& options,
                                 std::mt19937_64* rng) {
  const int n = static_cast<int>(points.size());
  const int sample_size = std::min(options.sample_size, n);
  // With n <= sample_size the only sample is all points: one iteration suffices.
  const int iterations = sample_size == n ? 1 : options.max_iterations;
  const double threshold2 = options.xyz_threshold_m * options.xyz_threshold_m;
  std::vector<int> order(n);
  std::iota(order.begin(), order.end(), 0);
  std::vector<char> best_set, set(n);
  int best_count = 0;
  for (int iteration = 0; iteration < iterations && best_count < n; ++iteration) {
    // Partial Fisher-Yates: the first sample_size entries of `order` are a uniform sample.
    for (int k = 0; k < sample_size; ++k) {
      std::uniform_int_distribution<int> pick(k, n - 1);
      std::swap(order[k], order[pick(*rng)]);
    }
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    for (int k = 0; k < sample_size; ++k) mean += points[order[k]];
    mean /= sample_size;
    int count = 0;
    for (int k = 0; k < n; ++k) {
      set[k] = (points[k] - mean).squaredNorm() < threshold2;
      count += set[k];
    }
    if (count > best_count) {
      best_count = count;
      best_set = set;
    }
  }
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  if (best_count == 0) {
    for (const Eigen::Vector3d& p : points) sum += p;
    return sum / n;
  }
  for (int k = 0; k < n; ++k) {
    if (best_set[k]) sum += points[k];
  }
  return sum / best_count;  // step 18
}

int CountImageInliers(const std::vector<TrackObservation>& observations, const PinholeCamera& ideal,
                      const std::vector<Rigid3d>& camera_from_world, const Eigen::Vector3d& point,
                      double threshold_px) {
  int count = 0;
  for (const TrackObservation& o : observations) {
    const Eigen::Vector3d in_camera = camera_from_world[o.frame] * point;
    count += in_camera.z() > 0 && (ideal.Project(in_camera) - o.pixel).norm() < threshold_px;
  }
  return count;
}

// The point of a track without depth: every pair of observations is triangulated (a RANSAC with
// exhaustive minimal samples, tracks are short) and the point with the most image inliers is
// re-triangulated from its inliers, so one false observation cannot spoil the track.
bool RobustTriangulation(const std::vector<TrackObservation>& observations, const PinholeCamera& ideal,
                         const std::vector<Rigid3d>& world_from_camera,
                         const std::vector<Rigid3d>& camera_from_world, double threshold_px,
                         Eigen::Vector3d* point_in_world) {
  const size_t n = observations.size();
  constexpr size_t kMaxPairs = 64;
  int best_count = 0;
  Eigen::Vector3d best_point;
  size_t pairs = 0;
  for (size_t a = 0; a < n && pairs < kMaxPairs; ++a) {
    for (size_t b = a + 1; b < n && pairs < kMaxPairs; ++b, ++pairs) {
      Eigen::Vector3d point;
      if (!TriangulateTrack({observations[a], observations[b]}, ideal, world_from_camera, &point)) continue;
      const int count = CountImageInliers(observations, ideal, camera_from_world, point, threshold_px);
      if (count > best_count) {
        best_count = count;
        best_point = point;
      }
    }
  }
  if (best_count < 2) return false;
  std::vector<TrackObservation> inliers;
  for (const TrackObservation& o : observations) {
    const Eigen::Vector3d in_camera = camera_from_world[o.frame] * best_point;
    if (in_camera.z() > 0 && (ideal.Project(in_camera) - o.pixel).norm() < threshold_px) inliers.push_back(o);
  }
  Eigen::Vector3d refined;
  if (TriangulateTrack(inliers, ideal, world_from_camera, &refined) &&
      CountImageInliers(observations, ideal, camera_from_world, refined, threshold_px) >= best_count) {
    best_point = refined;
  }
  *point_in_world = best_point;
  return true;
}

}  // namespace

absl::StatusOr<FalseMatchResult> RejectFalseMatches(const std::vector<Track>& tracks,
                                                    const PinholeCamera& camera,
                                                    const std::vector<Rigid3d>& world_from_camera,
                                                    const FalseMatchOptions& options) {
  std::string why;
  if (!options.Check(&why)) return absl::InvalidArgumentError(why);
  FalseMatchResult result;
  FalseMatchStats& stats = result.stats;
  stats.tracks_in = static_cast<int>(tracks.size());
  const int num_frames = static_cast<int>(world_from_camera.size());
  std::vector<Rigid3d> camera_from_world(world_from_camera.size());
  for (int j = 0; j < num_frames; ++j) camera_from_world[j] = world_from_camera[j].inverse();

  const PinholeCamera ideal = camera.WithoutDistortion();
  std::mt19937_64 rng(options.random_seed);
  std::vector<Eigen::Vector3d> points;
  for (size_t i = 0; i < tracks.size(); ++i) {
    const Track& track = tracks[i];
    stats.observations_in += static_cast<int>(track.observations.size());
    points.clear();
    for (const TrackObservation& o : track.observations) {
      if (o.frame < 0 || o.frame >= num_frames) {
        return absl::InvalidArgumentError(
            absl::StrCat("Algorithm 1: track ", i, " observes frame ", o.frame, " but only ", num_frames,
                         " poses were given"));
      }
      if (o.has_point) points.push_back(o.point_in_world);
    }
    const int needed = track.observations.size() == 2 && options.accept_two_view_tracks
                           ? 2
                           : options.min_image_inliers;
    if (static_cast<int>(track.observations.size()) < needed) {
      ++stats.tracks_rejected;  // cannot reach the image inliers it needs
      ++stats.tracks_too_short;
      continue;
    }

    Track kept;
    if (!points.empty()) {
      kept.point_in_world = RobustTrackPoint(points, options, &rng);
      kept.has_point = true;
      kept.point_from_depth = true;
    } else {
      ++stats.tracks_without_depth;
      if (!options.triangulate_without_depth) {
        ++stats.tracks_untriangulable;
        kept = track;
        kept.has_point = false;
        stats.observations_kept += static_cast<int>(kept.observations.size());
        ++stats.tracks_kept;
        result.tracks.push_back(std::move(kept));
        result.source.push_back(static_cast<int>(i));
        continue;
      }
      if (!RobustTriangulation(track.observations, ideal, world_from_camera, camera_from_world,
                               options.uv_threshold_px, &kept.point_in_world)) {
        ++stats.tracks_untriangulable;
        ++stats.tracks_rejected;
        continue;
      }
      kept.has_point = true;
    }

    // Steps 19-29: back-projection into every frame of the track.
    const double threshold2 = options.uv_threshold_px * options.uv_threshold_px;
    for (const TrackObservation& o : track.observations) {
      const Eigen::Vector3d point_in_camera = camera_from_world[o.frame] * kept.point_in_world;
      if (point_in_camera.z() <= 0) continue;
      if ((ideal.Project(point_in_camera) - o.pixel).squaredNorm() < threshold2) {
        kept.observations.push_back(o);
      }
    }
    if (static_cast<int>(kept.observations.size()) < needed) {
      ++stats.tracks_rejected;
      continue;
    }
    stats.observations_kept += static_cast<int>(kept.observations.size());
    ++stats.tracks_kept;
    result.tracks.push_back(std::move(kept));
    result.source.push_back(static_cast<int>(i));
  }
  return result;
}

}  // namespace rgbd
