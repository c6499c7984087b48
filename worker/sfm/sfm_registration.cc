#include "worker/sfm/sfm_registration.h"

#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <future>
#include <limits>
#include <map>
#include <numeric>
#include <random>
#include <set>

#include "absl/status/status.h"
#include "absl/strings/str_format.h"
#include "common/util/status_macros.h"

namespace rgbd {

bool ControlPointOptions::Check(std::string* why) const {
  if (!(check_fraction >= 0.0 && check_fraction < 1.0)) {
    if (why) *why = "control_points.check_fraction must be in [0, 1)";
    return false;
  }
  if (!(max_check_depth_m > 0.0)) {
    if (why) *why = "control_points.max_check_depth_m must be > 0";
    return false;
  }
  if (!(min_ray_angle_deg >= 0.0 && min_ray_angle_deg < 180.0)) {
    if (why) *why = "control_points.min_ray_angle_deg must be in [0, 180)";
    return false;
  }
  if (num_folds == 1 || num_folds < 0 || (num_folds >= 2 && (fold < 0 || fold >= num_folds))) {
    if (why) *why = "control_points.num_folds must be 0 or >= 2, with fold in [0, num_folds)";
    return false;
  }
  return true;
}

bool SfmRegistrationOptions::Check(std::string* why) const {
  if (min_track_views < 2) {
    if (why) *why = "min_track_views must be >= 2";
    return false;
  }
  if (!(seeded_centre_prior_m >= 0.0)) {
    if (why) *why = "seeded_centre_prior_m must be >= 0";
    return false;
  }
  if (cross_validation_folds == 1 || cross_validation_folds < 0) {
    if (why) *why = "cross_validation_folds must be 0 or >= 2";
    return false;
  }
  if (!(min_registered_share >= 0.0 && min_registered_share <= 1.0)) {
    if (why) *why = "min_registered_share must be in [0, 1]";
    return false;
  }
  return sfm.Check(why) && seeded.Check(why) && control_points.Check(why) && registration.Check(why);
}

const char* ToString(SfmPathChoice choice) {
  switch (choice) {
    case SfmPathChoice::kBestRegistration:
      return "best-registration";
    case SfmPathChoice::kIncrementalFirst:
      return "incremental-first";
    case SfmPathChoice::kSeededOnly:
      return "seeded-only";
  }
  return "unknown";
}

const char* ToString(SfmPath path) {
  switch (path) {
    case SfmPath::kIncremental:
      return "incremental";
    case SfmPath::kSeeded:
      return "seeded";
  }
  return "unknown";
}

Eigen::Matrix3d SfmPointCovariance(const SfmResult& sfm, const SfmPoint& point, const PinholeCamera& camera,
                                   double sigma_px) {
  Eigen::Matrix3d information = Eigen::Matrix3d::Zero();
  int views = 0;
  for (int frame : point.frames) {
    const Rigid3d* sfm_from_camera = sfm.SfmFromCamera(frame);
    if (sfm_from_camera == nullptr) continue;
    const Eigen::Matrix3d camera_from_sfm = sfm_from_camera->rotation().transpose();
    const Eigen::Vector3d p = camera_from_sfm * (point.point_in_sfm - sfm_from_camera->translation());
    if (!(p.z() > 0.0)) continue;
    // d(f x / z, f y / z) / dp, then chained with dp / dX = camera_from_sfm.
    Eigen::Matrix<double, 2, 3> d_pixel;
    d_pixel << camera.fx / p.z(), 0.0, -camera.fx * p.x() / (p.z() * p.z()), 0.0, camera.fy / p.z(),
        -camera.fy * p.y() / (p.z() * p.z());
    const Eigen::Matrix<double, 2, 3> jacobian = d_pixel * camera_from_sfm;
    information += jacobian.transpose() * jacobian;
    ++views;
  }
  const double inf = std::numeric_limits<double>::infinity();
  Eigen::FullPivLU<Eigen::Matrix3d> lu(information);
  if (views < 2 || !lu.isInvertible() || !(sigma_px > 0.0)) return Eigen::Matrix3d::Constant(inf);
  return lu.inverse() * (sigma_px * sigma_px);
}

absl::StatusOr<ControlPoints> SelectControlPoints(const SfmResult& sfm, const std::vector<Track>& tracks,
                                                  const std::vector<Rigid3d>& world_from_camera,
                                                  const ControlPointOptions& options) {
  std::string why;
  if (!options.Check(&why)) return absl::InvalidArgumentError(why);
  ControlPoints out;
  out.num_sfm_points = static_cast<int>(sfm.points.size());
  auto depth_in = [&](int frame, const Eigen::Vector3d& point_in_world) {
    if (frame < 0 || frame >= static_cast<int>(world_from_camera.size()))
      return std::numeric_limits<double>::infinity();
    return (world_from_camera[frame].inverse() * point_in_world).z();
  };
  // The depth observation of SfM point k in frame f, or nullptr.
  auto depth_observation = [&](const SfmPoint& point, int frame) -> const TrackObservation* {
    if (point.track < 0 || point.track >= static_cast<int>(tracks.size())) return nullptr;
    for (const TrackObservation& o : tracks[point.track].observations) {
      if (o.frame == frame && o.has_point) return &o;
    }
    return nullptr;
  };
  if (options.source == DepthPointSource::kBestDepthFrame) {
    std::map<int, int> count;
    for (const SfmPoint& p : sfm.points) {
      for (int frame : p.frames) count[frame] += depth_observation(p, frame) != nullptr;
    }
    int best = 0;
    for (const auto& [frame, n] : count) {
      if (n > best) {
        best = n;
        out.depth_frame = frame;
      }
    }
  }
  struct Pair {
    Eigen::Vector3d sfm, depth;
    int track;
    double depth_m;
  };
  std::vector<Pair> pairs;
  for (const SfmPoint& p : sfm.points) {
    if (p.track < 0 || p.track >= static_cast<int>(tracks.size())) {
      return absl::InvalidArgumentError(absl::StrFormat("SfM point refers to track %d of %d", p.track, tracks.size()));
    }
    const Track& track = tracks[p.track];
    if (options.min_ray_angle_deg > 0.0) {
      double max_angle = 0.0;
      std::vector<Eigen::Vector3d> rays;
      for (int frame : p.frames) {
        const Rigid3d* pose = sfm.SfmFromCamera(frame);
        if (pose != nullptr) rays.push_back((p.point_in_sfm - pose->translation()).normalized());
      }
      for (size_t a = 0; a < rays.size(); ++a) {
        for (size_t b = a + 1; b < rays.size(); ++b) {
          max_angle = std::max(max_angle, std::acos(std::clamp(rays[a].dot(rays[b]), -1.0, 1.0)));
        }
      }
      if (max_angle * 180.0 / M_PI < options.min_ray_angle_deg) {
        ++out.num_small_angle;
        continue;
      }
    }
    Pair pair{p.point_in_sfm, Eigen::Vector3d::Zero(), p.track, std::numeric_limits<double>::infinity()};
    if (options.source == DepthPointSource::kTrackDepthMean) {
      if (!(track.has_point && track.point_from_depth)) {
        ++out.num_without_depth;
        continue;
      }
      pair.depth = track.point_in_world;
      for (int frame : p.frames) pair.depth_m = std::min(pair.depth_m, std::max(0.0, depth_in(frame, pair.depth)));
    } else {
      const TrackObservation* o = out.depth_frame >= 0 ? depth_observation(p, out.depth_frame) : nullptr;
      if (o == nullptr) {
        ++out.num_without_depth;
        continue;
      }
      pair.depth = o->point_in_world;
      pair.depth_m = depth_in(out.depth_frame, pair.depth);
    }
    pairs.push_back(pair);
  }
  std::vector<int> order(pairs.size());
  std::iota(order.begin(), order.end(), 0);
  std::mt19937_64 rng(options.random_seed);
  std::shuffle(order.begin(), order.end(), rng);
  const size_t num_check = static_cast<size_t>(options.check_fraction * static_cast<double>(pairs.size()));
  for (size_t k = 0; k < order.size(); ++k) {
    const Pair& pair = pairs[order[k]];
    const bool is_check = options.num_folds >= 2
                              ? static_cast<int>(k % static_cast<size_t>(options.num_folds)) == options.fold
                              : k < num_check;
    if (is_check) {
      if (pair.depth_m > options.max_check_depth_m) {
        ++out.num_check_beyond_depth;
        continue;
      }
      out.check_sfm.push_back(pair.sfm);
      out.check_depth.push_back(pair.depth);
      out.check_tracks.push_back(pair.track);
    } else {
      out.control_sfm.push_back(pair.sfm);
      out.control_depth.push_back(pair.depth);
      out.control_tracks.push_back(pair.track);
    }
  }
  return out;
}

std::string SfmRegistrationResult::BriefReport() const {
  std::string text =
      absl::StrFormat("%s path (incremental registered %d", ToString(sfm_path), incremental_registered_images);
  if (incremental_inlier_share >= -0.5 || seeded_inlier_share >= -0.5) {
    text += absl::StrFormat("; rigid inlier share incremental %.3f, seeded %.3f", incremental_inlier_share,
                            seeded_inlier_share);
  }
  text += "); " + sfm.BriefReport();
  text += absl::StrFormat("; control points %d, check points %d (%d without depth, %d below the ray angle)",
                          static_cast<int>(control_points.control_sfm.size()),
                          static_cast<int>(control_points.check_sfm.size()), control_points.num_without_depth,
                          control_points.num_small_angle);
  if (success) {
    text += "; " + registration.BriefReport() + "; " + check_points.BriefReport();
    if (cross_validated_check_points.num_points > 0) {
      text += absl::StrFormat("; cross-validated (%d folds): ", cross_validation_folds_registered) +
              cross_validated_check_points.BriefReport();
    }
  } else {
    text += "; failed: " + message;
  }
  return text;
}

absl::StatusOr<SfmRegistrationResult> RunSfmAndRegister(const RgbFrontEndResult& front_end,
                                                        const std::vector<Rigid3d>& initial_world_from_camera,
                                                        const SfmRegistrationOptions& options) {
  // The front end's re-timed poses (colour camera at the colour timestamps) when it made them.
  const std::vector<Rigid3d>& world_from_camera =
      front_end.poses_retimed && front_end.world_from_camera.size() == initial_world_from_camera.size()
          ? front_end.world_from_camera
          : initial_world_from_camera;
  std::string why;
  if (!options.Check(&why)) return absl::InvalidArgumentError(why);
  for (int frame : front_end.key_frames) {
    if (frame < 0 || frame >= static_cast<int>(world_from_camera.size())) {
      return absl::InvalidArgumentError(
          absl::StrFormat("key frame %d has no initial pose (%d poses)", frame, world_from_camera.size()));
    }
  }
  const auto start = std::chrono::steady_clock::now();
  SfmRegistrationResult result;
  const std::vector<Track> tracks = front_end.KeyFrameTracks(options.min_track_views);
  std::vector<Track> all_frame_tracks;  // seeded_all_frames: the same tracks with all their observations
  if (options.seeded_all_frames) all_frame_tracks = front_end.TracksSeenInKeyFrames(options.min_track_views);
  auto finish = [&]() {
    result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    return result;
  };
  // One registered RGB model: its control points, Algorithms 2-3 and eq. 19.
  struct Candidate {
    SfmPath path = SfmPath::kIncremental;
    SfmResult sfm;
    ControlPoints control_points;
    RegistrationReport registration;
    bool registered = false;
    std::string message;
    const std::vector<Track>* tracks = nullptr;  // the tracks the model's points index
    double inlier_share() const {
      return registered && !control_points.control_sfm.empty()
                 ? static_cast<double>(registration.rigid.num_inliers) / control_points.control_sfm.size()
                 : -1.0;
    }
  };
  auto register_model = [&](SfmPath path, SfmResult sfm,
                            const std::vector<Track>& model_tracks) -> absl::StatusOr<Candidate> {
    Candidate c;
    c.path = path;
    c.sfm = std::move(sfm);
    c.tracks = &model_tracks;
    if (!c.sfm.success) {
      c.message = std::string(ToString(path)) + " sfm: " + ToString(c.sfm.status);
      return c;
    }
    ASSIGN_OR_RETURN(c.control_points,
                     SelectControlPoints(c.sfm, model_tracks, world_from_camera, options.control_points));
    absl::StatusOr<RegistrationReport> registration =
        RegisterSfmToDepth(c.control_points.control_sfm, c.control_points.control_depth, options.registration);
    if (!registration.ok()) {
      c.message = "registration: " + std::string(registration.status().message());
      return c;
    }
    c.registration = *registration;
    if (!c.registration.success) {
      c.message = "registration: no consistent scale / rigid transform";
      return c;
    }
    c.registered = true;
    return c;
  };
  auto run_seeded = [&]() -> absl::StatusOr<Candidate> {
    // The cameras and tracks of the seeded model (seeded_all_frames: every frame, and the key-frame
    // tracks' observations in all of them).
    std::vector<int> frames = front_end.key_frames;
    const std::vector<Track>* model_tracks = &tracks;
    SeededSfmOptions seeded = options.seeded;
    if (options.seeded_all_frames) {  // the key frames build the model, then the other frames join
      std::vector<char> is_key(world_from_camera.size(), 0);
      for (int k : front_end.key_frames) is_key[k] = 1;
      for (int i = 0; i < static_cast<int>(world_from_camera.size()); ++i) {
        if (!is_key[i]) frames.push_back(i);
      }
      seeded.num_model_frames = static_cast<int>(front_end.key_frames.size());
      model_tracks = &all_frame_tracks;
    }
    double mean_distance = 0.0;
    absl::StatusOr<std::vector<Rigid3d>> seed = SeedPosesInSfmFrame(world_from_camera, frames, &mean_distance);
    if (!seed.ok()) {
      if (seed.status().code() != absl::StatusCode::kFailedPrecondition) return seed.status();
      Candidate c;
      c.path = SfmPath::kSeeded;
      c.message = "seeded sfm: " + std::string(seed.status().message());
      return c;
    }
    result.seed_mean_distance_m = mean_distance;
    if (options.seeded_centre_prior_m > 0.0 && mean_distance > 0.0) {
      seeded.bundle_adjustment.refine_poses = true;
      seeded.bundle_adjustment.centre_prior_sigma = options.seeded_centre_prior_m / mean_distance;
    }
    ASSIGN_OR_RETURN(SfmResult sfm, RunSeededSfm(*model_tracks, front_end.camera, frames, *seed, seeded));
    return register_model(SfmPath::kSeeded, std::move(sfm), *model_tracks);
  };

  Candidate chosen;
  // kBestRegistration builds both models whatever the incremental one gives: the seeded one then
  // runs beside it on a second thread (each bundle adjustment is single-threaded; chess seq-01:
  // 30 s incremental, 10 s seeded, one after the other until session 18). The two share only
  // const inputs; run_seeded writes result.seed_mean_distance_m, which nothing else touches before
  // the future is read. A std::async future's destructor waits for the task, and it is declared
  // after everything run_seeded reads, so an early return waits for it first.
  std::future<absl::StatusOr<Candidate>> seeded_future;
  const bool seeded_always = options.seeded_fallback && options.path_choice == SfmPathChoice::kBestRegistration;
  if (seeded_always && options.parallel_paths) seeded_future = std::async(std::launch::async, run_seeded);
  auto seeded_candidate = [&]() { return seeded_future.valid() ? seeded_future.get() : run_seeded(); };
  if (options.path_choice == SfmPathChoice::kSeededOnly) {
    ASSIGN_OR_RETURN(chosen, run_seeded());
  } else {
    ASSIGN_OR_RETURN(SfmResult incremental,
                     RunIncrementalSfm(tracks, front_end.camera, front_end.key_frames, options.sfm));
    result.incremental_registered_images = incremental.success ? incremental.num_registered_images : 0;
    result.incremental_report = incremental.BriefReport();
    const double share = front_end.key_frames.empty() ? 0.0
                                                      : static_cast<double>(result.incremental_registered_images) /
                                                            static_cast<double>(front_end.key_frames.size());
    const bool insufficient = !incremental.success || share < options.min_registered_share;
    if (options.seeded_fallback && insufficient) {
      ASSIGN_OR_RETURN(chosen, seeded_candidate());
    } else {
      ASSIGN_OR_RETURN(chosen, register_model(SfmPath::kIncremental, std::move(incremental), tracks));
      if (seeded_always) {
        ASSIGN_OR_RETURN(Candidate seeded, seeded_candidate());
        result.incremental_inlier_share = chosen.inlier_share();
        result.seeded_inlier_share = seeded.inlier_share();
        if (seeded.inlier_share() > chosen.inlier_share()) chosen = std::move(seeded);
      }
    }
  }
  result.sfm_path = chosen.path;
  if (chosen.path != SfmPath::kSeeded) result.seed_mean_distance_m = 0.0;
  result.sfm = std::move(chosen.sfm);
  result.control_points = std::move(chosen.control_points);
  result.registration = std::move(chosen.registration);
  if (!chosen.registered) {
    result.message = chosen.message;
    return finish();
  }
  // Eq. 19 for the registered key frames (seeded_all_frames registers other frames too).
  const std::set<int> key_frames(front_end.key_frames.begin(), front_end.key_frames.end());
  for (size_t k = 0; k < result.sfm.registered_frames.size(); ++k) {
    if (!key_frames.count(result.sfm.registered_frames[k])) continue;
    result.key_frames.push_back(result.sfm.registered_frames[k]);
    result.depthworld_from_camera.push_back(
        DepthworldFromCamera(result.registration.depthworld_from_sfm, result.sfm.sfm_from_camera[k]));
  }
  if (!result.control_points.check_sfm.empty()) {
    const Sim3d& sim = result.registration.depthworld_from_sfm;
    absl::StatusOr<CheckPointReport> check =
        EvaluateCheckPoints(sim, result.control_points.check_sfm, result.control_points.check_depth);
    if (check.ok()) result.check_points = *check;
    // The precise subset (see the header): the gate looks only at each point's predicted noise.
    const double max_depth = options.control_points.max_check_depth_m;
    result.precise_check_sigma_m = kKinectDepthSigmaPerSquareMetre * max_depth * max_depth;
    std::map<int, const SfmPoint*> point_of_track;
    for (const SfmPoint& p : result.sfm.points) point_of_track[p.track] = &p;
    std::vector<Eigen::Vector3d> precise_sfm, precise_depth;
    for (size_t k = 0; k < result.control_points.check_tracks.size(); ++k) {
      const auto it = point_of_track.find(result.control_points.check_tracks[k]);
      if (it == point_of_track.end()) continue;
      const Eigen::Matrix3d covariance =
          SfmPointCovariance(result.sfm, *it->second, front_end.camera, result.sfm.reprojection_rmse_px);
      if (!covariance.allFinite()) continue;
      const double sigma = sim.scale * std::sqrt(std::max(0.0, covariance.eigenvalues().real().maxCoeff()));
      if (sigma > result.precise_check_sigma_m) continue;
      precise_sfm.push_back(result.control_points.check_sfm[k]);
      precise_depth.push_back(result.control_points.check_depth[k]);
    }
    if (!precise_sfm.empty()) {
      absl::StatusOr<CheckPointReport> precise = EvaluateCheckPoints(sim, precise_sfm, precise_depth);
      if (precise.ok()) result.precise_check_points = *precise;
    }
  }
  // Cross-validated check points: the same model, its pairs dealt into folds, each fold checked
  // against Algorithms 2-3 on the other folds.
  if (options.cross_validation_folds >= 2 && chosen.tracks != nullptr) {
    const std::vector<Track>& chosen_tracks = *chosen.tracks;
    // Each fold's check points mapped by its own registration, then evaluated together.
    std::vector<Eigen::Vector3d> mapped, depth;
    for (int fold = 0; fold < options.cross_validation_folds; ++fold) {
      ControlPointOptions fold_options = options.control_points;
      fold_options.num_folds = options.cross_validation_folds;
      fold_options.fold = fold;
      ASSIGN_OR_RETURN(const ControlPoints points,
                       SelectControlPoints(result.sfm, chosen_tracks, world_from_camera, fold_options));
      if (points.check_sfm.empty()) continue;
      absl::StatusOr<RegistrationReport> registration =
          RegisterSfmToDepth(points.control_sfm, points.control_depth, options.registration);
      if (!registration.ok() || !registration->success) continue;
      ++result.cross_validation_folds_registered;
      for (size_t k = 0; k < points.check_sfm.size(); ++k) {
        mapped.push_back(registration->depthworld_from_sfm * points.check_sfm[k]);
        depth.push_back(points.check_depth[k]);
      }
    }
    if (!mapped.empty()) {
      absl::StatusOr<CheckPointReport> pooled = EvaluateCheckPoints(Sim3d(), mapped, depth);
      if (pooled.ok()) result.cross_validated_check_points = *pooled;
    }
  }
  result.success = true;
  return finish();
}

}  // namespace rgbd
