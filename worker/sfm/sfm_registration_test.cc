#include "worker/sfm/sfm_registration.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <random>

#include "worker/sfm/sfm_test_scene.h"

namespace rgbd {
namespace {

using testing_sfm::LookingAt;
using testing_sfm::MakeTracks;
using testing_sfm::RandomPoints;

RgbFrontEndResult SyntheticFrontEnd(const std::vector<Rigid3d>& world_from_camera, double depth_noise_m) {
  RgbFrontEndResult front_end;
  front_end.camera = PinholeCamera{};
  const std::vector<Eigen::Vector3d> points = RandomPoints(500, {0.4, 0, 2.5}, {1.8, 1.2, 0.6}, 31);
  front_end.tracks = MakeTracks(points, world_from_camera, front_end.camera, 0.5, depth_noise_m, 32);
  for (size_t i = 0; i < world_from_camera.size(); ++i) front_end.key_frames.push_back(static_cast<int>(i));
  return front_end;
}

std::vector<Rigid3d> Cameras() {
  std::vector<Rigid3d> cameras;
  for (int i = 0; i < 5; ++i) cameras.push_back(LookingAt({0.2 * i, 0.03 * i, 0.05 * (i % 2)}, {0.1 * i, 0, 2.5}));
  return cameras;
}

TEST(SfmRegistrationTest, RegistersKeyFramesIntoTheDepthWorld) {
  const std::vector<Rigid3d> world_from_camera = Cameras();
  const RgbFrontEndResult front_end = SyntheticFrontEnd(world_from_camera, 0.005);
  SfmRegistrationOptions options;
  options.path_choice = SfmPathChoice::kIncrementalFirst;  // the images-only model (five-point, PnP, BA)
  const absl::StatusOr<SfmRegistrationResult> result = RunSfmAndRegister(front_end, world_from_camera, options);
  ASSERT_TRUE(result.ok()) << result.status();
  ASSERT_TRUE(result->success) << result->BriefReport();
  EXPECT_EQ(result->sfm_path, SfmPath::kIncremental);
  EXPECT_EQ(result->key_frames.size(), 5u);
  EXPECT_GT(result->control_points.control_sfm.size(), 200u);
  EXPECT_GT(result->check_points.num_points, 50);
  // 0.5 px noise at 2-3 m over a 0.8 m span of cameras: about 1-2 cm of triangulation error in depth.
  for (int axis = 0; axis < 3; ++axis) EXPECT_LT(result->check_points.rmse[axis], 0.03) << axis;
  // The scale is metres per baseline unit: the initial pair's true baseline.
  const double true_baseline = (world_from_camera[result->sfm.initial_frame_a].translation() -
                                world_from_camera[result->sfm.initial_frame_b].translation())
                                   .norm();
  EXPECT_NEAR(result->registration.depthworld_from_sfm.scale, true_baseline, 0.01 * true_baseline);
  for (size_t k = 0; k < result->key_frames.size(); ++k) {
    const Rigid3d& truth = world_from_camera[result->key_frames[k]];
    EXPECT_LT((result->depthworld_from_camera[k].translation() - truth.translation()).norm(), 0.01) << k;
    EXPECT_LT(RotationAngleDeg(truth.inverse() * result->depthworld_from_camera[k]), 0.2) << k;
  }
}

TEST(SfmRegistrationTest, PaperControlPointsFromTheBestDepthFrame) {
  const std::vector<Rigid3d> world_from_camera = Cameras();
  const RgbFrontEndResult front_end = SyntheticFrontEnd(world_from_camera, 0.005);
  SfmRegistrationOptions options;
  options.control_points.source = DepthPointSource::kBestDepthFrame;
  const absl::StatusOr<SfmRegistrationResult> result = RunSfmAndRegister(front_end, world_from_camera, options);
  ASSERT_TRUE(result.ok()) << result.status();
  ASSERT_TRUE(result->success) << result->BriefReport();
  EXPECT_GE(result->control_points.depth_frame, 0);
  for (int axis = 0; axis < 3; ++axis) EXPECT_LT(result->check_points.rmse[axis], 0.02) << axis;
}

TEST(SfmRegistrationTest, PointsWithoutDepthAreDiscarded) {
  const std::vector<Rigid3d> world_from_camera = Cameras();
  RgbFrontEndResult front_end = SyntheticFrontEnd(world_from_camera, 0.0);
  for (size_t k = 0; k < front_end.tracks.size(); k += 2) front_end.tracks[k].point_from_depth = false;
  const std::vector<Track> tracks = front_end.KeyFrameTracks(2);
  const absl::StatusOr<SfmResult> sfm = RunIncrementalSfm(tracks, front_end.camera, front_end.key_frames, {});
  ASSERT_TRUE(sfm.ok() && sfm->success);
  const absl::StatusOr<ControlPoints> points = SelectControlPoints(*sfm, tracks, world_from_camera, {});
  ASSERT_TRUE(points.ok());
  EXPECT_GT(points->num_without_depth, sfm->num_points / 3);
  EXPECT_EQ(points->num_without_depth + points->num_small_angle + points->control_sfm.size() +
                points->check_sfm.size() + points->num_check_beyond_depth,
            static_cast<size_t>(sfm->num_points));
  for (int track : points->control_tracks) EXPECT_TRUE(tracks[track].point_from_depth);
}

TEST(SfmRegistrationTest, CrossValidationFoldsCheckEveryPairOnce) {
  const std::vector<Rigid3d> world_from_camera = Cameras();
  const RgbFrontEndResult front_end = SyntheticFrontEnd(world_from_camera, 0.005);
  const std::vector<Track> tracks = front_end.KeyFrameTracks(2);
  const absl::StatusOr<SfmResult> sfm = RunIncrementalSfm(tracks, front_end.camera, front_end.key_frames, {});
  ASSERT_TRUE(sfm.ok() && sfm->success);
  // The folds partition the pairs: every track is held out in exactly one fold (a check point, or
  // dropped there when its depth is beyond 3 m), a control point in the others.
  std::map<int, int> times_checked;
  size_t pairs = 0, held_out = 0;
  for (int fold = 0; fold < 4; ++fold) {
    ControlPointOptions options;
    options.num_folds = 4;
    options.fold = fold;
    const absl::StatusOr<ControlPoints> points = SelectControlPoints(*sfm, tracks, world_from_camera, options);
    ASSERT_TRUE(points.ok()) << points.status();
    const size_t fold_held_out = points->check_sfm.size() + points->num_check_beyond_depth;
    if (fold == 0) pairs = points->control_sfm.size() + fold_held_out;
    EXPECT_EQ(points->control_sfm.size() + fold_held_out, pairs);
    EXPECT_NEAR(static_cast<double>(fold_held_out), pairs / 4.0, 1.0);
    held_out += fold_held_out;
    for (int track : points->check_tracks) ++times_checked[track];
  }
  EXPECT_GT(pairs, 300u);
  EXPECT_EQ(held_out, pairs);
  EXPECT_GT(times_checked.size(), pairs * 9 / 10);
  for (const auto& [track, n] : times_checked) EXPECT_EQ(n, 1) << track;
  ControlPointOptions bad;
  bad.num_folds = 3;
  bad.fold = 3;
  EXPECT_FALSE(SelectControlPoints(*sfm, tracks, world_from_camera, bad).ok());
  bad.num_folds = 1;
  bad.fold = 0;
  EXPECT_FALSE(SelectControlPoints(*sfm, tracks, world_from_camera, bad).ok());

  // Pooled over the folds, the check points are all the pairs, at the noise of the single split.
  SfmRegistrationOptions options;
  options.path_choice = SfmPathChoice::kIncrementalFirst;
  const absl::StatusOr<SfmRegistrationResult> result = RunSfmAndRegister(front_end, world_from_camera, options);
  ASSERT_TRUE(result.ok() && result->success);
  EXPECT_EQ(result->cross_validation_folds_registered, 5);
  const CheckPointReport& pooled = result->cross_validated_check_points;
  EXPECT_LE(static_cast<size_t>(pooled.num_points), result->control_points.control_sfm.size() +
                                                        result->control_points.check_sfm.size() +
                                                        result->control_points.num_check_beyond_depth);
  EXPECT_GT(pooled.num_points, 4 * result->check_points.num_points);
  for (int axis = 0; axis < 3; ++axis) {
    EXPECT_LT(pooled.rmse[axis], 0.03) << axis;
    EXPECT_LT(pooled.rmse[axis], 1.5 * result->check_points.rmse[axis] + 0.002) << axis;
  }
  options.cross_validation_folds = 0;  // off
  const absl::StatusOr<SfmRegistrationResult> off = RunSfmAndRegister(front_end, world_from_camera, options);
  ASSERT_TRUE(off.ok() && off->success);
  EXPECT_EQ(off->cross_validated_check_points.num_points, 0);
  options.cross_validation_folds = 1;
  EXPECT_FALSE(RunSfmAndRegister(front_end, world_from_camera, options).ok());
}

// A mostly rotating camera (as TUM fr1/rpy): 9 key frames turning -20..20 deg in yaw with some
// pitch and roll while the centre moves 5 cm per key frame.
std::vector<Rigid3d> RotatingCameras() {
  std::vector<Rigid3d> cameras;
  for (int i = 0; i < 9; ++i) {
    const double s = (i - 4) / 4.0;  // -1 .. 1
    const Eigen::Vector3d centre(0.2 * s, 0.02 * std::sin(3.0 * s), 0.03 * std::cos(2.0 * s));
    const double yaw = 20.0 * s * M_PI / 180.0, pitch = 6.0 * std::sin(2.5 * s) * M_PI / 180.0;
    Rigid3d pose = LookingAt(centre, centre + Eigen::Vector3d(std::sin(yaw), std::sin(pitch), std::cos(yaw)));
    pose.linear() =
        pose.linear() * Eigen::AngleAxisd(5.0 * s * M_PI / 180.0, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    cameras.push_back(pose);
  }
  return cameras;
}

TEST(SfmRegistrationTest, SeededPathRegistersAMostlyRotatingCamera) {
  const std::vector<Rigid3d> world_from_camera = RotatingCameras();
  RgbFrontEndResult front_end;
  front_end.camera = PinholeCamera{};
  const std::vector<Eigen::Vector3d> points = RandomPoints(2000, {0, 0, 1.2}, {1.1, 0.7, 0.4}, 41);
  front_end.tracks = MakeTracks(points, world_from_camera, front_end.camera, 0.5, 0.005, 42);
  // Short key-frame tracks, as on fr1/rpy: each track keeps 2 consecutive key-frame views, one in
  // 25 keeps 3, so too few points reach a third key frame for PnP to chain the incremental SfM.
  std::mt19937_64 rng(43);
  for (Track& track : front_end.tracks) {
    const size_t length = rng() % 25 == 0 ? 3 : 2;
    if (track.observations.size() <= length) continue;
    const size_t begin = rng() % (track.observations.size() - length + 1);
    track.observations =
        std::vector<TrackObservation>(track.observations.begin() + begin, track.observations.begin() + begin + length);
  }
  for (size_t i = 0; i < world_from_camera.size(); ++i) front_end.key_frames.push_back(static_cast<int>(i));

  // The initial (depth odometry) poses: the truth with 3 mm / 0.05 deg errors.
  std::vector<Rigid3d> initial = world_from_camera;
  std::normal_distribution<double> noise(0.0, 1.0);
  for (size_t i = 1; i < initial.size(); ++i) {
    initial[i].translation() += 0.003 * Eigen::Vector3d(noise(rng), noise(rng), noise(rng));
    const Eigen::Vector3d w = 0.05 * M_PI / 180.0 * Eigen::Vector3d(noise(rng), noise(rng), noise(rng));
    initial[i].linear() = initial[i].linear() * Eigen::AngleAxisd(w.norm(), w.normalized()).toRotationMatrix();
  }
  SfmRegistrationOptions options;
  const absl::StatusOr<SfmRegistrationResult> result = RunSfmAndRegister(front_end, initial, options);
  ASSERT_TRUE(result.ok()) << result.status();
  ASSERT_TRUE(result->success) << result->BriefReport();
  EXPECT_EQ(result->sfm_path, SfmPath::kSeeded) << result->incremental_report;
  EXPECT_LT(result->incremental_registered_images, 0.6 * 9) << result->incremental_report;
  EXPECT_GE(result->key_frames.size(), 8u) << result->BriefReport();
  EXPECT_LT(result->sfm.reprojection_rmse_px, 1.0);  // 0.5 px noise + the seeds' errors
  // The SfM frame is the first key frame's, scaled by 1 / (mean distance from it): the registration
  // must recover exactly that similarity.
  double mean_distance = 0.0;
  for (const Rigid3d& pose : initial) mean_distance += (pose.translation() - initial[0].translation()).norm();
  mean_distance /= static_cast<double>(initial.size());
  EXPECT_NEAR(result->seed_mean_distance_m, mean_distance, 1e-9);
  const Sim3d& s = result->registration.depthworld_from_sfm;
  EXPECT_NEAR(s.scale, mean_distance, 0.05 * mean_distance) << result->BriefReport();
  // Tolerances: two-view points under ~2.5 deg rays at 0.8-1.6 m with 0.5 px noise have 2-6 cm depth
  // errors; the rigid fit over them was measured at 0.6 deg / 2 cm (scale 0.2 %), check points
  // at (2.1, 1.7, 5.6) cm per axis. A wrong frame or a drifting scale is far outside these.
  EXPECT_LT(testing_sfm::RotationErrorDeg(s.rotation, world_from_camera[0].linear()), 1.0);
  EXPECT_LT((s.translation - world_from_camera[0].translation()).norm(), 0.03);
  for (int axis = 0; axis < 3; ++axis) EXPECT_LT(result->check_points.rmse[axis], 0.08) << axis;
  // The 4-degree ray-angle gate of the control points leaves out most of these ~2.5-degree points.
  EXPECT_GT(result->check_points.num_points, 10);
  EXPECT_GT(result->control_points.num_small_angle, 0);
  // Eq. 19 colour cameras against the truth.
  for (size_t k = 0; k < result->key_frames.size(); ++k) {
    const Rigid3d& truth = world_from_camera[result->key_frames[k]];
    EXPECT_LT((result->depthworld_from_camera[k].translation() - truth.translation()).norm(), 0.03) << k;
    EXPECT_LT(RotationAngleDeg(truth.inverse() * result->depthworld_from_camera[k]), 1.0) << k;
  }
  // Without the fallback the incremental result stands (and does not cover the key frames).
  SfmRegistrationOptions incremental_only;
  incremental_only.seeded_fallback = false;
  const absl::StatusOr<SfmRegistrationResult> plain = RunSfmAndRegister(front_end, initial, incremental_only);
  ASSERT_TRUE(plain.ok());
  EXPECT_EQ(plain->sfm_path, SfmPath::kIncremental);
  EXPECT_LT(plain->key_frames.size(), 0.6 * 9);
  // The seeded model built beside the incremental one (the default) or after it: the same result.
  SfmRegistrationOptions sequential;
  sequential.parallel_paths = false;
  const absl::StatusOr<SfmRegistrationResult> serial = RunSfmAndRegister(front_end, initial, sequential);
  ASSERT_TRUE(serial.ok());
  EXPECT_EQ(serial->sfm_path, result->sfm_path);
  EXPECT_EQ(serial->key_frames, result->key_frames);
  EXPECT_EQ(serial->incremental_registered_images, result->incremental_registered_images);
  EXPECT_EQ(serial->registration.depthworld_from_sfm.scale, result->registration.depthworld_from_sfm.scale);
  EXPECT_EQ(serial->check_points.rmse, result->check_points.rmse);
}

// The seeded adjustment with the centre prior (SfmRegistrationOptions::seeded_centre_prior_m):
// seeds whose rotations are off by ~0.3 deg per axis (as fr1/rpy's initial poses: colour / depth
// timing, odometry) and whose centres are right within 1 mm. The images must pull the rotations
// back towards the truth while the centres stay put; structure only (the poses held) keeps the
// rotation errors and with them the points' parallax errors.
TEST(SfmRegistrationTest, CentrePriorLetsTheImagesFixTheRotations) {
  const std::vector<Rigid3d> world_from_camera = RotatingCameras();
  RgbFrontEndResult front_end;
  front_end.camera = PinholeCamera{};
  const std::vector<Eigen::Vector3d> points = RandomPoints(1500, {0, 0, 1.2}, {1.1, 0.7, 0.4}, 51);
  front_end.tracks = MakeTracks(points, world_from_camera, front_end.camera, 0.5, 0.003, 52);
  for (size_t i = 0; i < world_from_camera.size(); ++i) front_end.key_frames.push_back(static_cast<int>(i));
  std::vector<Rigid3d> initial = world_from_camera;
  std::mt19937_64 rng(53);
  std::normal_distribution<double> noise(0.0, 1.0);
  for (size_t i = 1; i < initial.size(); ++i) {
    initial[i].translation() += 0.001 * Eigen::Vector3d(noise(rng), noise(rng), noise(rng));
    const Eigen::Vector3d w = 0.3 * M_PI / 180.0 * Eigen::Vector3d(noise(rng), noise(rng), noise(rng));
    initial[i].linear() = initial[i].linear() * Eigen::AngleAxisd(w.norm(), w.normalized()).toRotationMatrix();
  }
  // Rotation error of each registered key frame against the truth, relative to the first key frame
  // (the registration's own rotation error cancels).
  auto relative_rotation_rms_deg = [&](const SfmRegistrationResult& r) {
    double sum = 0.0;
    int n = 0;
    const size_t first = std::find(r.key_frames.begin(), r.key_frames.end(), 0) - r.key_frames.begin();
    if (first == r.key_frames.size()) return 1e9;
    for (size_t k = 0; k < r.key_frames.size(); ++k) {
      if (k == first) continue;
      const Rigid3d estimated = r.depthworld_from_camera[first].inverse() * r.depthworld_from_camera[k];
      const Rigid3d truth = world_from_camera[0].inverse() * world_from_camera[r.key_frames[k]];
      const double e = RotationAngleDeg(truth.inverse() * estimated);
      sum += e * e;
      ++n;
    }
    return std::sqrt(sum / std::max(n, 1));
  };
  SfmRegistrationOptions options;
  options.path_choice = SfmPathChoice::kSeededOnly;
  options.cross_validation_folds = 0;  // not what this test is about (CrossValidationFolds... is); ~3x faster
  ASSERT_GT(options.seeded_centre_prior_m, 0.0);
  const absl::StatusOr<SfmRegistrationResult> refined = RunSfmAndRegister(front_end, initial, options);
  ASSERT_TRUE(refined.ok()) << refined.status();
  ASSERT_TRUE(refined->success) << refined->BriefReport();
  SfmRegistrationOptions held = options;
  held.seeded_centre_prior_m = 0.0;
  held.seeded.bundle_adjustment.refine_poses = false;
  const absl::StatusOr<SfmRegistrationResult> structure_only = RunSfmAndRegister(front_end, initial, held);
  ASSERT_TRUE(structure_only.ok() && structure_only->success) << structure_only->BriefReport();
  const double refined_error = relative_rotation_rms_deg(*refined);
  const double seed_error = relative_rotation_rms_deg(*structure_only);
  std::printf("relative rotation RMS: seeds %.3f deg, refined with the centre prior %.3f deg\n", seed_error,
              refined_error);
  EXPECT_GT(seed_error, 0.3);
  EXPECT_LT(refined_error, 0.5 * seed_error);
  EXPECT_NEAR(refined->registration.depthworld_from_sfm.scale, refined->seed_mean_distance_m,
              0.02 * refined->seed_mean_distance_m);
  for (int axis = 0; axis < 3; ++axis) {
    EXPECT_LT(refined->check_points.rmse[axis], structure_only->check_points.rmse[axis]) << axis;
  }
}

// SfmPointCovariance against the scatter of noisy two-view triangulations: 10 cm baseline, point at
// 2 m (a 2.9 deg ray angle), 1 px noise. The depth sigma is then ~ sqrt(2) Z^2 sigma / (f b).
TEST(SfmRegistrationTest, PointCovarianceMatchesTheTriangulationScatter) {
  const PinholeCamera camera;
  SfmResult sfm;
  sfm.registered_frames = {0, 1};
  sfm.sfm_from_camera = {LookingAt({0, 0, 0}, {0.05, 0, 2}), LookingAt({0.1, 0, 0}, {0.05, 0, 2})};
  SfmPoint point;
  point.point_in_sfm = {0.05, 0.02, 2.0};
  point.frames = {0, 1};
  const double sigma_px = 1.0;
  const Eigen::Matrix3d predicted = SfmPointCovariance(sfm, point, camera, sigma_px);
  ASSERT_TRUE(predicted.allFinite());
  const std::vector<Rigid3d> camera_from_sfm = {sfm.sfm_from_camera[0].inverse(), sfm.sfm_from_camera[1].inverse()};
  TriangulationOptions loose;
  loose.max_reprojection_error_px = 1e9;
  loose.min_triangulation_angle_deg = 0.0;
  std::mt19937_64 rng(5);
  std::normal_distribution<double> noise(0.0, sigma_px);
  Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
  const int trials = 4000;
  for (int k = 0; k < trials; ++k) {
    std::vector<Eigen::Vector2d> pixels;
    for (const Rigid3d& pose : camera_from_sfm) {
      pixels.push_back(ProjectIdeal(camera, pose * point.point_in_sfm) + Eigen::Vector2d(noise(rng), noise(rng)));
    }
    const Eigen::Vector3d e = TriangulateMultiView(camera_from_sfm, pixels, camera, loose).point - point.point_in_sfm;
    scatter += e * e.transpose() / trials;
  }
  const double depth_sigma = std::sqrt(predicted(2, 2));
  EXPECT_NEAR(depth_sigma, std::sqrt(2.0) * 4.0 * sigma_px / (camera.fx * 0.1), 0.1 * depth_sigma);
  for (int axis = 0; axis < 3; ++axis) {
    EXPECT_NEAR(std::sqrt(scatter(axis, axis)), std::sqrt(predicted(axis, axis)),
                0.1 * std::sqrt(predicted(axis, axis)))
        << axis;
  }
  point.frames = {0};  // one view: no position
  EXPECT_FALSE(SfmPointCovariance(sfm, point, camera, sigma_px).allFinite());
}

// seeded_all_frames: 25 frames of a mostly rotating camera, every third a key frame, each track seen
// in 7 consecutive frames (so in 2-3 key frames). The key frames' model is built first, then the
// other frames join it: the same kind of points get ~3 times the observations and lie closer to
// their depth points.
TEST(SfmRegistrationTest, AllFramesJoinTheKeyFrameModel) {
  std::vector<Rigid3d> world_from_camera;
  for (int i = 0; i < 25; ++i) {
    const double s = (i - 12) / 12.0;
    const Eigen::Vector3d centre(0.2 * s, 0.02 * std::sin(3.0 * s), 0.03 * std::cos(2.0 * s));
    const double yaw = 20.0 * s * M_PI / 180.0;
    world_from_camera.push_back(LookingAt(centre, centre + Eigen::Vector3d(std::sin(yaw), 0.05, std::cos(yaw))));
  }
  RgbFrontEndResult front_end;
  front_end.camera = PinholeCamera{};
  const std::vector<Eigen::Vector3d> points = RandomPoints(2000, {0, 0, 1.2}, {1.1, 0.7, 0.4}, 51);
  front_end.tracks = MakeTracks(points, world_from_camera, front_end.camera, 0.5, 0.005, 52);
  std::mt19937_64 rng(53);
  for (Track& track : front_end.tracks) {
    if (track.observations.size() <= 7) continue;
    const size_t begin = rng() % (track.observations.size() - 7 + 1);
    track.observations =
        std::vector<TrackObservation>(track.observations.begin() + begin, track.observations.begin() + begin + 7);
  }
  for (int i = 0; i < 25; i += 3) front_end.key_frames.push_back(i);
  std::vector<Rigid3d> initial = world_from_camera;
  std::normal_distribution<double> noise(0.0, 1.0);
  for (size_t i = 1; i < initial.size(); ++i) {
    initial[i].translation() += 0.001 * Eigen::Vector3d(noise(rng), noise(rng), noise(rng));
    const Eigen::Vector3d w = 0.1 * M_PI / 180.0 * Eigen::Vector3d(noise(rng), noise(rng), noise(rng));
    initial[i].linear() = initial[i].linear() * Eigen::AngleAxisd(w.norm(), w.normalized()).toRotationMatrix();
  }
  SfmRegistrationOptions options;
  options.path_choice = SfmPathChoice::kSeededOnly;
  options.cross_validation_folds = 0;  // as above
  const absl::StatusOr<SfmRegistrationResult> key_only = RunSfmAndRegister(front_end, initial, options);
  options.seeded_all_frames = true;
  const absl::StatusOr<SfmRegistrationResult> all = RunSfmAndRegister(front_end, initial, options);
  ASSERT_TRUE(key_only.ok() && all.ok());
  ASSERT_TRUE(key_only->success) << key_only->BriefReport();
  ASSERT_TRUE(all->success) << all->BriefReport();
  std::printf("key frames only: %s\nall frames: %s\n", key_only->BriefReport().c_str(), all->BriefReport().c_str());
  EXPECT_GT(all->sfm.num_registered_images, 20);
  const double views_key = static_cast<double>(key_only->sfm.num_observations) / key_only->sfm.num_points;
  const double views_all = static_cast<double>(all->sfm.num_observations) / all->sfm.num_points;
  EXPECT_GT(views_all, 2.0 * views_key);
  // Eq. 19 is reported for the key frames only.
  for (int frame : all->key_frames) {
    EXPECT_TRUE(std::count(front_end.key_frames.begin(), front_end.key_frames.end(), frame)) << frame;
  }
  EXPECT_LT(all->check_points.rmse_3d, 0.8 * key_only->check_points.rmse_3d);
}

TEST(SfmRegistrationTest, SeedPosesAreNormalised) {
  const std::vector<Rigid3d> world_from_camera = RotatingCameras();
  double mean_distance = 0.0;
  const absl::StatusOr<std::vector<Rigid3d>> seed = SeedPosesInSfmFrame(world_from_camera, {0, 3, 8}, &mean_distance);
  ASSERT_TRUE(seed.ok()) << seed.status();
  ASSERT_EQ(seed->size(), 3u);
  EXPECT_LT(RotationAngleDeg((*seed)[0]), 1e-9);
  EXPECT_LT((*seed)[0].translation().norm(), 1e-12);
  EXPECT_NEAR(((*seed)[1].translation().norm() + (*seed)[2].translation().norm()) / 3.0, 1.0, 1e-9);
  const Rigid3d relative = world_from_camera[0].inverse() * world_from_camera[8];
  EXPECT_NEAR((*seed)[2].translation().norm() * mean_distance, relative.translation().norm(), 1e-9);
  EXPECT_LT(RotationAngleDeg(relative.inverse() * (*seed)[2]), 1e-6);
  EXPECT_FALSE(SeedPosesInSfmFrame(world_from_camera, {0, 9}).ok());
  EXPECT_FALSE(SeedPosesInSfmFrame({Rigid3d::Identity(), Rigid3d::Identity()}, {0, 1}).ok());
}

TEST(SfmRegistrationTest, FailuresAreReportedNotThrown) {
  std::vector<Rigid3d> world_from_camera;
  for (int i = 0; i < 3; ++i) world_from_camera.push_back(LookingAt({0, 0, 0}, {0.2 * i, 0, 2.5}));
  const RgbFrontEndResult front_end = SyntheticFrontEnd(world_from_camera, 0.0);
  const absl::StatusOr<SfmRegistrationResult> result = RunSfmAndRegister(front_end, world_from_camera, {});
  ASSERT_TRUE(result.ok());
  EXPECT_FALSE(result->success);
  EXPECT_FALSE(result->message.empty());
  // Too few poses for the key frames: an error.
  EXPECT_FALSE(RunSfmAndRegister(front_end, {Rigid3d::Identity()}, {}).ok());
}

}  // namespace
}  // namespace rgbd
