#include "worker/sfm/incremental_sfm.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/core/eigen.hpp>
#include <unordered_map>
#include <utility>

#include "absl/status/status.h"
#include "absl/strings/str_format.h"
#include "worker/estimators/similarity_transform.h"

namespace rgbd {
namespace {

struct View {
  int image = 0;  // local image index
  Eigen::Vector2d pixel = Eigen::Vector2d::Zero();
  bool used = false;  // observation currently part of the model
};

struct TrackState {
  int track = 0;  // input index
  std::vector<View> views;
  bool has_point = false;
  Eigen::Vector3d point = Eigen::Vector3d::Zero();
};

class Reconstruction {
 public:
  Reconstruction(std::vector<TrackState> tracks, int num_images, const PinholeCamera& camera, const SfmOptions& options)
      : tracks_(std::move(tracks)),
        camera_(camera),
        options_(options),
        camera_from_sfm_(num_images, Rigid3d::Identity()),
        registered_(num_images, false) {}

  std::vector<TrackState>& tracks() { return tracks_; }
  const std::vector<Rigid3d>& poses() const { return camera_from_sfm_; }
  bool registered(int image) const { return registered_[image]; }

  // Centre priors of the adjustment (sfm frame, one per image), when options' centre_prior_sigma > 0.
  void SetCentrePriors(std::vector<Eigen::Vector3d> centres) { prior_centres_ = std::move(centres); }

  void SetPose(int image, const Rigid3d& camera_from_sfm) {
    camera_from_sfm_[image] = camera_from_sfm;
    registered_[image] = true;
  }

  // Unregisters `image` and drops its observations (points may be left with < 2: FilterObservations).
  void DropImage(int image) {
    registered_[image] = false;
    for (TrackState& t : tracks_) {
      for (View& v : t.views) {
        if (v.image == image) v.used = false;
      }
    }
  }

  // Kept observations per image.
  std::vector<int> UsedObservationsPerImage() const {
    std::vector<int> count(registered_.size(), 0);
    for (const TrackState& t : tracks_) {
      if (!t.has_point) continue;
      for (const View& v : t.views) count[v.image] += v.used;
    }
    return count;
  }

  // Marks the observations in `image` of tracks with a point as used where they reproject well.
  void AddObservationsOf(int image) {
    for (TrackState& t : tracks_) {
      if (!t.has_point) continue;
      for (View& v : t.views) {
        if (v.image != image) continue;
        v.used = ReprojectionErrorPx(camera_, camera_from_sfm_[image], t.point, v.pixel) <
                 options_.triangulation.max_reprojection_error_px;
      }
    }
  }

  // Space intersection of the tracks without a point that have >= 2 registered views, one of them
  // in `image` (or any, when image < 0).
  int TriangulateNewTracks(int image) {
    int added = 0;
    for (TrackState& t : tracks_) {
      if (t.has_point) continue;
      std::vector<Rigid3d> poses;
      std::vector<Eigen::Vector2d> pixels;
      bool sees_image = image < 0;
      for (const View& v : t.views) {
        if (!registered_[v.image]) continue;
        poses.push_back(camera_from_sfm_[v.image]);
        pixels.push_back(v.pixel);
        sees_image |= v.image == image;
      }
      if (!sees_image || poses.size() < 2) continue;
      const TriangulationResult result = TriangulateMultiView(poses, pixels, camera_, options_.triangulation);
      if (!result.ok()) continue;
      t.has_point = true;
      t.point = result.point;
      for (View& v : t.views) v.used = registered_[v.image];
      ++added;
    }
    return added;
  }

  BundleAdjustmentReport Adjust(const BundleAdjustmentGauge& gauge) {
    std::vector<Eigen::Vector3d> points;
    std::vector<int> track_of;
    std::vector<BundleObservation> observations;
    for (size_t k = 0; k < tracks_.size(); ++k) {
      TrackState& t = tracks_[k];
      if (!t.has_point) continue;
      const int index = static_cast<int>(points.size());
      points.push_back(t.point);
      track_of.push_back(static_cast<int>(k));
      for (const View& v : t.views) {
        if (v.used) observations.push_back({v.image, index, v.pixel});
      }
    }
    const BundleAdjustmentReport report =
        BundleAdjust(observations, camera_, gauge, options_.bundle_adjustment, &camera_from_sfm_, &points,
                     prior_centres_.empty() ? nullptr : &prior_centres_);
    for (size_t i = 0; i < points.size(); ++i) tracks_[track_of[i]].point = points[i];
    return report;
  }

  // Drops observations above the reprojection gate and points left with < 2 observations.
  int FilterObservations() {
    int removed = 0;
    for (TrackState& t : tracks_) {
      if (!t.has_point) continue;
      int used = 0;
      for (View& v : t.views) {
        if (!v.used) continue;
        if (ReprojectionErrorPx(camera_, camera_from_sfm_[v.image], t.point, v.pixel) >=
            options_.triangulation.max_reprojection_error_px) {
          v.used = false;
          ++removed;
        } else {
          ++used;
        }
      }
      if (used < 2) {
        t.has_point = false;
        for (View& v : t.views) v.used = false;
      }
    }
    return removed;
  }

 private:
  std::vector<TrackState> tracks_;
  const PinholeCamera camera_;
  const SfmOptions& options_;
  std::vector<Rigid3d> camera_from_sfm_;
  std::vector<bool> registered_;
  std::vector<Eigen::Vector3d> prior_centres_;
};

// The registered poses, points and statistics of `reconstruction` into `result` (frame ids).
void FillResult(Reconstruction& reconstruction, const std::vector<int>& registration_order,
                const std::vector<int>& frame_of_image, const PinholeCamera& camera, SfmResult* out) {
  SfmResult& result = *out;
  const int num_images = static_cast<int>(frame_of_image.size());
  result.unregistered_frames.clear();
  for (int i = 0; i < num_images; ++i) {
    if (!reconstruction.registered(i)) result.unregistered_frames.push_back(frame_of_image[i]);
  }
  for (int image : registration_order) {
    result.registered_frames.push_back(frame_of_image[image]);
    result.sfm_from_camera.push_back(reconstruction.poses()[image].inverse());
  }
  double squared = 0.0;
  for (const TrackState& t : reconstruction.tracks()) {
    if (!t.has_point) continue;
    SfmPoint point;
    point.track = t.track;
    point.point_in_sfm = t.point;
    double point_squared = 0.0;
    for (const View& v : t.views) {
      if (!v.used) continue;
      point.frames.push_back(frame_of_image[v.image]);
      const double e = ReprojectionErrorPx(camera, reconstruction.poses()[v.image], t.point, v.pixel);
      point_squared += e * e;
    }
    squared += point_squared;
    result.num_observations += static_cast<int>(point.frames.size());
    point.rmse_px = std::sqrt(point_squared / std::max<size_t>(1, point.frames.size()));
    result.points.push_back(std::move(point));
  }
  result.num_registered_images = static_cast<int>(result.registered_frames.size());
  result.num_points = static_cast<int>(result.points.size());
  result.reprojection_rmse_px = result.num_observations > 0 ? std::sqrt(squared / result.num_observations) : 0.0;
}

// Key-frame image indices and the tracks' views in them (>= 2 distinct key frames per track).
struct TrackViews {
  std::vector<int> frame_of_image;
  std::vector<TrackState> states;
  std::vector<int> observations_per_image;
};

TrackViews BuildTrackViews(const std::vector<Track>& tracks, const std::vector<int>& frames) {
  TrackViews out;
  std::unordered_map<int, int> image_of_frame;
  for (int frame : frames) {
    if (image_of_frame.emplace(frame, static_cast<int>(out.frame_of_image.size())).second) {
      out.frame_of_image.push_back(frame);
    }
  }
  const int num_images = static_cast<int>(out.frame_of_image.size());
  out.observations_per_image.assign(num_images, 0);
  for (size_t k = 0; k < tracks.size(); ++k) {
    TrackState state;
    state.track = static_cast<int>(k);
    std::vector<bool> seen(num_images, false);
    for (const TrackObservation& o : tracks[k].observations) {
      const auto it = image_of_frame.find(o.frame);
      if (it == image_of_frame.end() || seen[it->second] || !o.pixel.allFinite()) continue;
      seen[it->second] = true;
      state.views.push_back({it->second, o.pixel, false});
    }
    if (state.views.size() < 2) continue;
    for (const View& v : state.views) ++out.observations_per_image[v.image];
    out.states.push_back(std::move(state));
  }
  return out;
}

SfmStatus StatusOfFailedPair(RelativePoseStatus status) {
  switch (status) {
    case RelativePoseStatus::kNoParallax:
      return SfmStatus::kNoParallax;
    case RelativePoseStatus::kCollinearPoints:
      return SfmStatus::kCollinearPoints;
    case RelativePoseStatus::kTooFewPoints:
      return SfmStatus::kTooFewCorrespondences;
    default:
      return SfmStatus::kInitializationFailed;
  }
}

}  // namespace

bool SfmOptions::Check(std::string* why) const {
  if (!relative_pose.Check(why) || !triangulation.Check(why) || !bundle_adjustment.Check(why)) return false;
  auto fail = [why](const char* message) {
    if (why) *why = message;
    return false;
  };
  if (max_initial_pairs < 1) return fail("sfm.max_initial_pairs must be >= 1");
  if (min_pnp_points < 4) return fail("sfm.min_pnp_points must be >= 4");
  if (min_pnp_inliers < 4 || min_pnp_inliers > min_pnp_points)
    return fail("sfm.min_pnp_inliers must be in [4, min_pnp_points]");
  if (!(pnp_reprojection_error_px > 0.0)) return fail("sfm.pnp_reprojection_error_px must be > 0");
  if (pnp_iterations < 1) return fail("sfm.pnp_iterations must be >= 1");
  if (!(pnp_confidence > 0.0 && pnp_confidence < 1.0)) return fail("sfm.pnp_confidence must be in (0, 1)");
  if (!(bundle_adjust_growth >= 1.0)) return fail("sfm.bundle_adjust_growth must be >= 1");
  return true;
}

const char* ToString(SfmStatus status) {
  switch (status) {
    case SfmStatus::kOk:
      return "ok";
    case SfmStatus::kTooFewFrames:
      return "too few key frames with observations";
    case SfmStatus::kTooFewCorrespondences:
      return "no key-frame pair shares enough tracks";
    case SfmStatus::kNoParallax:
      return "no parallax (pure rotation or too short baselines)";
    case SfmStatus::kCollinearPoints:
      return "image points on a line";
    case SfmStatus::kInitializationFailed:
      return "no initial pair";
  }
  return "unknown";
}

const Rigid3d* SfmResult::SfmFromCamera(int frame) const {
  for (size_t k = 0; k < registered_frames.size(); ++k) {
    if (registered_frames[k] == frame) return &sfm_from_camera[k];
  }
  return nullptr;
}

std::string SfmResult::BriefReport() const {
  return absl::StrFormat(
      "sfm: %s; initial pair %d-%d (%d tried, %s); %d images registered, %d unregistered, %d points, %d observations, "
      "reprojection rmse %.3f px, %.2f s",
      ToString(status), initial_frame_a, initial_frame_b, initial_pairs_tried, initial_pair.BriefReport(),
      num_registered_images, static_cast<int>(unregistered_frames.size()), num_points, num_observations,
      reprojection_rmse_px, seconds);
}

absl::StatusOr<SfmResult> RunIncrementalSfm(const std::vector<Track>& tracks, const PinholeCamera& camera,
                                            const std::vector<int>& frames, const SfmOptions& options) {
  std::string why;
  if (!options.Check(&why)) return absl::InvalidArgumentError(why);
  const auto start = std::chrono::steady_clock::now();
  SfmResult result;
  auto finish = [&]() {
    result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    return result;
  };

  std::unordered_map<int, int> image_of_frame;
  for (int frame : frames) image_of_frame.emplace(frame, static_cast<int>(image_of_frame.size()));
  std::vector<int> frame_of_image(image_of_frame.size());
  for (const auto& [frame, image] : image_of_frame) frame_of_image[image] = frame;
  const int num_images = static_cast<int>(frame_of_image.size());

  std::vector<TrackState> states;
  std::vector<int> observations_per_image(num_images, 0);
  for (size_t k = 0; k < tracks.size(); ++k) {
    TrackState state;
    state.track = static_cast<int>(k);
    std::vector<bool> seen(num_images, false);
    for (const TrackObservation& o : tracks[k].observations) {
      const auto it = image_of_frame.find(o.frame);
      if (it == image_of_frame.end() || seen[it->second] || !o.pixel.allFinite()) continue;
      seen[it->second] = true;
      state.views.push_back({it->second, o.pixel, false});
    }
    if (state.views.size() < 2) continue;
    for (const View& v : state.views) ++observations_per_image[v.image];
    states.push_back(std::move(state));
  }
  if (std::count_if(observations_per_image.begin(), observations_per_image.end(), [](int n) { return n > 0; }) < 2) {
    result.status = SfmStatus::kTooFewFrames;
    for (int frame : frame_of_image) result.unregistered_frames.push_back(frame);
    return finish();
  }

  // Candidate initial pairs by shared tracks.
  std::map<std::pair<int, int>, int> shared;
  for (const TrackState& t : states) {
    for (size_t a = 0; a < t.views.size(); ++a) {
      for (size_t b = a + 1; b < t.views.size(); ++b) {
        const int i = std::min(t.views[a].image, t.views[b].image);
        const int j = std::max(t.views[a].image, t.views[b].image);
        ++shared[{i, j}];
      }
    }
  }
  std::vector<std::pair<int, std::pair<int, int>>> candidates;
  for (const auto& [pair, count] : shared) {
    if (count >= options.relative_pose.min_num_points) candidates.push_back({count, pair});
  }
  std::sort(candidates.begin(), candidates.end(), [&](const auto& x, const auto& y) {
    if (x.first != y.first) return x.first > y.first;
    return frame_of_image[x.second.first] < frame_of_image[y.second.first] ||
           (x.second.first == y.second.first && frame_of_image[x.second.second] < frame_of_image[y.second.second]);
  });
  for (int frame : frame_of_image) result.unregistered_frames.push_back(frame);
  if (candidates.empty()) {
    result.status = SfmStatus::kTooFewCorrespondences;
    return finish();
  }

  Reconstruction reconstruction(std::move(states), num_images, camera, options);
  std::map<SfmStatus, int> failures;
  int image_a = -1, image_b = -1;
  for (const auto& [count, pair] : candidates) {
    if (result.initial_pairs_tried >= options.max_initial_pairs) break;
    ++result.initial_pairs_tried;
    // Order the pair by frame id so the earlier frame is the origin.
    int a = pair.first, b = pair.second;
    if (frame_of_image[a] > frame_of_image[b]) std::swap(a, b);
    std::vector<Eigen::Vector2d> pixels_a, pixels_b;
    std::vector<int> state_of;
    std::vector<TrackState>& all = reconstruction.tracks();
    for (size_t k = 0; k < all.size(); ++k) {
      const View* va = nullptr;
      const View* vb = nullptr;
      for (const View& v : all[k].views) {
        if (v.image == a) va = &v;
        if (v.image == b) vb = &v;
      }
      if (va == nullptr || vb == nullptr) continue;
      pixels_a.push_back(va->pixel);
      pixels_b.push_back(vb->pixel);
      state_of.push_back(static_cast<int>(k));
    }
    RelativePoseResult relative = EstimateRelativePose(pixels_a, pixels_b, camera, options.relative_pose);
    if (!relative.success) {
      ++failures[StatusOfFailedPair(relative.status)];
      if (result.initial_pairs_tried == 1) result.initial_pair = relative;
      continue;
    }
    result.initial_pair = relative;
    image_a = a;
    image_b = b;
    reconstruction.SetPose(a, Rigid3d::Identity());
    reconstruction.SetPose(b, relative.b_from_a);
    for (size_t i = 0; i < state_of.size(); ++i) {
      if (!relative.inlier_mask[i]) continue;
      TrackState& t = all[state_of[i]];
      t.has_point = true;
      t.point = relative.points_in_a[i];
      for (View& v : t.views) v.used = v.image == a || v.image == b;
    }
    break;
  }
  if (image_a < 0) {
    SfmStatus most = SfmStatus::kInitializationFailed;
    int most_count = 0;
    for (const auto& [status, count] : failures) {
      if (count > most_count) {
        most = status;
        most_count = count;
      }
    }
    result.status = most;
    return finish();
  }
  result.initial_frame_a = frame_of_image[image_a];
  result.initial_frame_b = frame_of_image[image_b];
  const BundleAdjustmentGauge gauge{image_a, image_b};
  std::vector<int> registration_order = {image_a, image_b};
  double adjusted_at = 2.0;  // registered frames at the last global BA (the initial pair's)

  // Incremental registration.
  const cv::Matx33d intrinsics(camera.fx, 0, camera.cx, 0, camera.fy, camera.cy, 0, 0, 1);
  std::vector<bool> failed(num_images, false);
  while (true) {
    int best = -1, best_count = 0;
    std::vector<int> counts(num_images, 0);
    for (const TrackState& t : reconstruction.tracks()) {
      if (!t.has_point) continue;
      for (const View& v : t.views) {
        if (!reconstruction.registered(v.image)) ++counts[v.image];
      }
    }
    for (int i = 0; i < num_images; ++i) {
      if (reconstruction.registered(i) || failed[i]) continue;
      if (counts[i] > best_count) {
        best = i;
        best_count = counts[i];
      }
    }
    if (best < 0 || best_count < options.min_pnp_points) break;

    std::vector<cv::Point3d> object;
    std::vector<cv::Point2d> image_points;
    std::vector<Eigen::Vector3d> object_eigen;
    std::vector<Eigen::Vector2d> pixels;
    for (const TrackState& t : reconstruction.tracks()) {
      if (!t.has_point) continue;
      for (const View& v : t.views) {
        if (v.image != best) continue;
        object.emplace_back(t.point.x(), t.point.y(), t.point.z());
        image_points.emplace_back(v.pixel.x(), v.pixel.y());
        object_eigen.push_back(t.point);
        pixels.push_back(v.pixel);
      }
    }
    if (!PointsAreNonCollinear(object_eigen)) {
      failed[best] = true;
      continue;
    }
    cv::Mat rvec, tvec;
    std::vector<int> inliers;
    bool solved = false;
    cv::theRNG().state = options.relative_pose.random_seed + static_cast<uint64_t>(best);
    try {
      solved = cv::solvePnPRansac(object, image_points, intrinsics, cv::noArray(), rvec, tvec, false,
                                  options.pnp_iterations, static_cast<float>(options.pnp_reprojection_error_px),
                                  options.pnp_confidence, inliers, cv::SOLVEPNP_EPNP);
    } catch (const cv::Exception&) {
      solved = false;
    }
    if (!solved || static_cast<int>(inliers.size()) < options.min_pnp_inliers) {
      failed[best] = true;
      continue;
    }
    cv::Mat rotation_cv;
    cv::Rodrigues(rvec, rotation_cv);
    Eigen::Matrix3d rotation;
    Eigen::Vector3d translation;
    cv::cv2eigen(rotation_cv, rotation);
    cv::cv2eigen(tvec, translation);
    Rigid3d camera_from_sfm = Rigid3d::Identity();
    camera_from_sfm.linear() = rotation;
    camera_from_sfm.translation() = translation;
    std::vector<Eigen::Vector3d> inlier_points;
    std::vector<Eigen::Vector2d> inlier_pixels;
    for (int i : inliers) {
      inlier_points.push_back(object_eigen[i]);
      inlier_pixels.push_back(pixels[i]);
    }
    RefinePose(inlier_points, inlier_pixels, camera, options.bundle_adjustment, &camera_from_sfm);
    reconstruction.SetPose(best, camera_from_sfm);
    registration_order.push_back(best);
    reconstruction.AddObservationsOf(best);
    reconstruction.TriangulateNewTracks(best);
    if (static_cast<double>(registration_order.size()) >= options.bundle_adjust_growth * adjusted_at) {
      reconstruction.Adjust(gauge);
      reconstruction.FilterObservations();
      adjusted_at = static_cast<double>(registration_order.size());
    }
    std::fill(failed.begin(), failed.end(), false);  // more points now: retry the others
  }

  // Final adjustment; filtering may remove observations, so adjust once more after it.
  reconstruction.Adjust(gauge);
  if (reconstruction.FilterObservations() > 0) reconstruction.Adjust(gauge);
  reconstruction.FilterObservations();

  FillResult(reconstruction, registration_order, frame_of_image, camera, &result);
  result.success = true;
  result.status = SfmStatus::kOk;
  return finish();
}

bool SeededSfmOptions::Check(std::string* why) const {
  if (!triangulation.Check(why) || !bundle_adjustment.Check(why)) return false;
  if (min_observations_per_frame < 1) {
    if (why) *why = "seeded.min_observations_per_frame must be >= 1";
    return false;
  }
  if (rounds < 1) {
    if (why) *why = "seeded.rounds must be >= 1";
    return false;
  }
  if (num_model_frames < 0) {
    if (why) *why = "seeded.num_model_frames must be >= 0";
    return false;
  }
  return true;
}

absl::StatusOr<std::vector<Rigid3d>> SeedPosesInSfmFrame(const std::vector<Rigid3d>& world_from_camera,
                                                         const std::vector<int>& frames, double* mean_distance_m) {
  if (frames.empty()) return absl::InvalidArgumentError("no key frames to seed");
  for (int frame : frames) {
    if (frame < 0 || frame >= static_cast<int>(world_from_camera.size())) {
      return absl::InvalidArgumentError(
          absl::StrFormat("key frame %d has no initial pose (%d poses)", frame, world_from_camera.size()));
    }
  }
  const Rigid3d first_from_world = world_from_camera[frames.front()].inverse();
  std::vector<Rigid3d> first_from_camera;
  double distance = 0.0;
  for (int frame : frames) {
    first_from_camera.push_back(first_from_world * world_from_camera[frame]);
    distance += first_from_camera.back().translation().norm();
  }
  distance /= static_cast<double>(frames.size());
  if (!(distance > 1e-9))
    return absl::FailedPreconditionError("the key frames share one centre: no scale to normalise");
  for (Rigid3d& pose : first_from_camera) pose.translation() /= distance;
  if (mean_distance_m != nullptr) *mean_distance_m = distance;
  return first_from_camera;
}

namespace {

// SeededSfmOptions::num_model_frames: images from `first` on join the model's points. Each one's
// rotation is refined against the points it sees (motion-only, from its seed) and its centre put back
// at the seed (the images fix rotations well, the short baselines centres poorly); then its
// observations within the reprojection gate are used.
void AddFramesToModel(int first, const std::vector<Rigid3d>& sfm_from_camera_seed, const PinholeCamera& camera,
                      const SeededSfmOptions& options, Reconstruction* reconstruction) {
  const int num_images = static_cast<int>(sfm_from_camera_seed.size());
  std::vector<std::vector<Eigen::Vector3d>> points(num_images);
  std::vector<std::vector<Eigen::Vector2d>> pixels(num_images);
  for (const TrackState& t : reconstruction->tracks()) {
    if (!t.has_point) continue;
    for (const View& v : t.views) {
      if (v.image < first) continue;
      points[v.image].push_back(t.point);
      pixels[v.image].push_back(v.pixel);
    }
  }
  for (int i = first; i < num_images; ++i) {
    if (static_cast<int>(points[i].size()) < options.min_observations_per_frame) continue;
    Rigid3d camera_from_sfm = sfm_from_camera_seed[i].inverse();
    RefinePose(points[i], pixels[i], camera, options.bundle_adjustment, &camera_from_sfm);
    camera_from_sfm.translation() = -(camera_from_sfm.rotation() * sfm_from_camera_seed[i].translation());
    reconstruction->SetPose(i, camera_from_sfm);
    reconstruction->AddObservationsOf(i);
  }
}

}  // namespace

absl::StatusOr<SfmResult> RunSeededSfm(const std::vector<Track>& tracks, const PinholeCamera& camera,
                                       const std::vector<int>& frames, const std::vector<Rigid3d>& sfm_from_camera_seed,
                                       const SeededSfmOptions& options) {
  std::string why;
  if (!options.Check(&why)) return absl::InvalidArgumentError(why);
  if (sfm_from_camera_seed.size() != frames.size()) {
    return absl::InvalidArgumentError(
        absl::StrFormat("%d seed poses for %d key frames", sfm_from_camera_seed.size(), frames.size()));
  }
  const auto start = std::chrono::steady_clock::now();
  SfmResult result;
  auto finish = [&]() {
    result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    return result;
  };
  TrackViews views = BuildTrackViews(tracks, frames);
  const int num_images = static_cast<int>(views.frame_of_image.size());
  if (std::count_if(views.observations_per_image.begin(), views.observations_per_image.end(),
                    [](int n) { return n > 0; }) < 2) {
    result.status = SfmStatus::kTooFewFrames;
    result.unregistered_frames = views.frame_of_image;
    return finish();
  }
  // Seed pose of each image (first occurrence of its frame id in `frames`).
  std::vector<Rigid3d> seed(num_images, Rigid3d::Identity());
  {
    std::vector<bool> set(num_images, false);
    for (size_t k = 0; k < frames.size(); ++k) {
      const int image =
          static_cast<int>(std::find(views.frame_of_image.begin(), views.frame_of_image.end(), frames[k]) -
                           views.frame_of_image.begin());
      if (!set[image]) seed[image] = sfm_from_camera_seed[k];
      set[image] = true;
    }
  }
  SfmOptions sfm_options;
  sfm_options.triangulation = options.triangulation;
  sfm_options.bundle_adjustment = options.bundle_adjustment;
  Reconstruction reconstruction(std::move(views.states), num_images, camera, sfm_options);
  for (int i = 0; i < num_images; ++i) reconstruction.SetPose(i, seed[i].inverse());
  {
    std::vector<Eigen::Vector3d> centres(num_images);
    for (int i = 0; i < num_images; ++i) centres[i] = seed[i].translation();
    reconstruction.SetCentrePriors(std::move(centres));  // used when bundle_adjustment.centre_prior_sigma > 0
  }

  // Gauge: the first key frame fixed; the scale by the farthest key frame's distance.
  BundleAdjustmentGauge gauge{0, -1};
  if (options.scale_gauge == SeededScaleGauge::kFarthestFromFirst) {
    double farthest = 0.0;
    for (int i = 1; i < num_images; ++i) {
      const double d = (seed[i].translation() - seed[0].translation()).norm();
      if (d > farthest) {
        farthest = d;
        gauge.scale_camera = i;
      }
    }
  }
  result.initial_frame_a = views.frame_of_image[0];
  result.initial_frame_b = gauge.scale_camera >= 0 ? views.frame_of_image[gauge.scale_camera] : -1;

  // num_model_frames: the further frames wait until the key frames' model stands.
  const int num_model_images =
      options.num_model_frames > 0 ? std::min(options.num_model_frames, num_images) : num_images;
  for (int i = num_model_images; i < num_images; ++i) reconstruction.DropImage(i);
  auto drop_weak_images = [&]() {
    const std::vector<int> used = reconstruction.UsedObservationsPerImage();
    bool dropped = false;
    for (int i = 1; i < num_images; ++i) {  // the gauge's fixed first key frame stays
      if (reconstruction.registered(i) && used[i] < options.min_observations_per_frame) {
        reconstruction.DropImage(i);
        dropped = true;
        if (i == gauge.scale_camera) gauge.scale_camera = -1;
      }
    }
    if (dropped) reconstruction.FilterObservations();
  };
  for (int round = 0; round < options.rounds; ++round) {
    reconstruction.TriangulateNewTracks(-1);
    reconstruction.Adjust(gauge);
    reconstruction.FilterObservations();
    drop_weak_images();
  }
  if (num_model_images < num_images) {
    AddFramesToModel(num_model_images, seed, camera, options, &reconstruction);
    drop_weak_images();
  }
  reconstruction.Adjust(gauge);
  reconstruction.FilterObservations();

  std::vector<int> order;
  for (int i = 0; i < num_images; ++i) {
    if (reconstruction.registered(i)) order.push_back(i);
  }
  FillResult(reconstruction, order, views.frame_of_image, camera, &result);
  if (result.num_points == 0 || result.num_registered_images < 2) {
    result.status = SfmStatus::kTooFewCorrespondences;
    return finish();
  }
  result.success = true;
  result.status = SfmStatus::kOk;
  return finish();
}

}  // namespace rgbd
