#include "worker/optimization/depth_refinement.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

namespace rgbd {
namespace {

// A camera turning in place (yaw +-40 deg, pitch +-10 deg, a 5 cm circle of its centre) in a room
// whose walls are 2-3 m away, as fr1/rpy. The depth camera is 2.5 cm beside the colour camera. The
// odometry drifts by a per-frame random error plus a yaw bias; the tracks carry pixel noise, depth
// noise as the Kinect's (sigma_z = 1.43e-3 z^2) and 3 % gross pixel outliers, their depth points
// placed through the drifted poses as the front end places them.
struct Scene {
  RgbdCalibration calibration;
  std::vector<Rigid3d> truth;         // world_from_depth
  std::vector<StampedPose> odometry;  // drifted world_from_depth
  RgbFrontEndResult front_end;
  std::vector<Eigen::Vector3d> landmarks;  // true positions
};

Rigid3d Pose(double yaw, double pitch, const Eigen::Vector3d& centre) {
  Rigid3d pose = Rigid3d::Identity();
  pose.linear() =
      (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitY()) * Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitX()))
          .toRotationMatrix();
  pose.translation() = centre;
  return pose;
}

double Rms(const std::vector<Rigid3d>& truth, const std::vector<StampedPose>& estimate, int first = 0) {
  double sum = 0.0;
  for (size_t i = first; i < truth.size(); ++i) {
    sum += (truth[i].translation() - estimate[i].world_from_camera.translation()).squaredNorm();
  }
  return std::sqrt(sum / static_cast<double>(truth.size() - first));
}

constexpr double kFramePeriod = 0.033;  // seconds

// The true depth camera at (fractional) frame index f.
Rigid3d TruePose(double f) {
  const double phase = 2.0 * M_PI * f / 60.0;
  return Pose(0.7 * std::sin(phase), 0.17 * std::sin(2.0 * M_PI * f / 40.0),
              0.05 * Eigen::Vector3d(std::cos(phase) - 1.0, 0.0, std::sin(phase)));
}

// wrong_match_fraction of the observations are moved by (30, -20) px (wrong matches).
// readout_s > 0: the colour camera has a rolling shutter (row v read (v - cy) / height * readout_s
// after the frame's timestamp).
Scene MakeScene(int num_frames, uint64_t seed, double readout_s = 0.0, double wrong_match_fraction = 0.03) {
  Scene scene;
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> unit(0.0, 1.0);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  scene.calibration.color_from_depth.translation() = Eigen::Vector3d(0.025, 0.0, 0.0);
  const Rigid3d depth_from_color = scene.calibration.color_from_depth.inverse();
  const PinholeCamera camera;  // 640 x 480, f = 525, no distortion
  scene.front_end.camera = camera;

  // Landmarks on the walls x = +-2, z = 2.5 and on floor and ceiling y = +-1.2 (camera y is down).
  std::vector<Eigen::Vector3d> landmarks;
  for (int k = 0; k < 400; ++k) {
    Eigen::Vector3d p(-2 + 4 * uniform(rng), -1.2 + 2.4 * uniform(rng), 0.3 + 2.2 * uniform(rng));
    const int face = k % 5;
    if (face == 0) p.z() = 2.5;
    if (face == 1) p.x() = -2;
    if (face == 2) p.x() = 2;
    if (face == 3) p.y() = -1.2;
    if (face == 4) p.y() = 1.2;
    landmarks.push_back(p);
  }
  scene.landmarks = landmarks;
  for (int i = 0; i < num_frames; ++i) scene.truth.push_back(TruePose(i));
  // Drifted odometry: true motion times a random error, plus a yaw bias.
  Rigid3d pose = scene.truth[0];
  for (int i = 0; i < num_frames; ++i) {
    if (i > 0) {
      Eigen::Matrix<double, 6, 1> twist;
      // (rotation, translation): 0.11 deg and 2 mm random per frame, 0.11 deg yaw and 0.5 mm bias.
      twist << 0.002 * unit(rng), 0.002 * unit(rng) + 0.002, 0.002 * unit(rng), 0.002 * unit(rng) + 0.0005,
          0.002 * unit(rng), 0.002 * unit(rng);
      pose = pose * scene.truth[i - 1].inverse() * scene.truth[i] * ExpSe3(twist);
    }
    scene.odometry.push_back({kFramePeriod * i, pose});
    scene.front_end.world_from_camera.push_back(pose * depth_from_color);  // no re-timing
  }
  // One track per landmark over the frames that see it.
  for (const Eigen::Vector3d& landmark : landmarks) {
    Track track;
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    for (int i = 0; i < num_frames; ++i) {
      const Eigen::Vector3d p = (scene.truth[i] * depth_from_color).inverse() * landmark;
      if (p.z() < 0.3) continue;
      Eigen::Vector2d pixel(camera.fx * p.x() / p.z() + camera.cx, camera.fy * p.y() / p.z() + camera.cy);
      for (int k = 0; k < 3 && readout_s > 0; ++k) {  // the row's instant depends on the row
        const double f = i + (pixel.y() - camera.cy) / camera.height * readout_s / kFramePeriod;
        const Eigen::Vector3d q = (TruePose(f) * depth_from_color).inverse() * landmark;
        pixel = Eigen::Vector2d(camera.fx * q.x() / q.z() + camera.cx, camera.fy * q.y() / q.z() + camera.cy);
      }
      if (pixel.x() < 0 || pixel.y() < 0 || pixel.x() > camera.width - 1 || pixel.y() > camera.height - 1) continue;
      pixel += 0.7 * Eigen::Vector2d(unit(rng), unit(rng));
      if (uniform(rng) < wrong_match_fraction) pixel += Eigen::Vector2d(30.0, -20.0);  // a wrong match
      const double z = p.z() + 1.43e-3 * p.z() * p.z() * unit(rng);
      TrackObservation o;
      o.frame = i;
      o.pixel = pixel;
      o.has_point = true;
      o.point_in_world = scene.front_end.world_from_camera[i] * camera.Unproject(pixel, z);
      sum += o.point_in_world;
      track.observations.push_back(o);
    }
    if (track.observations.size() < 3) continue;
    track.has_point = track.point_from_depth = true;
    track.point_in_world = sum / static_cast<double>(track.observations.size());
    scene.front_end.tracks.push_back(track);
  }
  for (int i = 0; i < num_frames; i += 10) scene.front_end.key_frames.push_back(i);
  return scene;
}

TEST(DepthRefinementTest, JointRefinementRemovesOdometryDrift) {
  const Scene scene = MakeScene(120, 1);
  const double before = Rms(scene.truth, scene.odometry);
  ASSERT_GT(before, 0.02);  // the scene has drift worth removing
  absl::StatusOr<TrajectoryRefinement> refined =
      RefineDepthTrajectory(scene.front_end, scene.odometry, scene.calibration);
  ASSERT_TRUE(refined.ok()) << refined.status();
  ASSERT_EQ(refined->world_from_depth.size(), scene.odometry.size());
  const double after = Rms(scene.truth, refined->world_from_depth);
  EXPECT_LT(after, 0.2 * before) << refined->summary.BriefReport();
  EXPECT_LT(after, 0.01);
  EXPECT_GT(refined->summary.observations_rejected, 0);  // the injected wrong matches
  EXPECT_LT(refined->summary.median_reprojection_px_after, refined->summary.median_reprojection_px_before);
  EXPECT_GT(refined->summary.num_reprojection_residuals, 0);
  EXPECT_GT(refined->summary.num_depth_residuals, 0);
  EXPECT_EQ(refined->summary.num_odometry_residuals, 119);
  EXPECT_EQ(refined->summary.ToJson()["frames"], 120);
  EXPECT_LT(refined->summary.readout_s, 0.003);  // a global shutter: no readout to find
  // The rotations too: the colour poses follow the depth poses by the fixed offset.
  for (size_t i = 0; i < scene.truth.size(); ++i) {
    EXPECT_LT(RotationAngleDeg(scene.truth[i].inverse() * refined->world_from_depth[i].world_from_camera), 0.2) << i;
  }
}

// The job's sub-progress: every iteration is reported, counting on over the solves; a false answer
// (the job was canceled) stops the refinement.
TEST(DepthRefinementTest, ReportsEveryIterationAndStopsWhenAskedTo) {
  const Scene scene = MakeScene(40, 1);
  RefinementOptions options;
  std::vector<int> seen;
  options.on_iteration = [&seen](int iterations) {
    seen.push_back(iterations);
    return true;
  };
  absl::StatusOr<TrajectoryRefinement> refined =
      RefineDepthTrajectory(scene.front_end, scene.odometry, scene.calibration, options);
  ASSERT_TRUE(refined.ok()) << refined.status();
  ASSERT_FALSE(seen.empty());
  EXPECT_TRUE(std::is_sorted(seen.begin(), seen.end()));
  EXPECT_LE(seen.back(), options.max_iterations * (options.outlier_rounds + 1));
  EXPECT_GE(seen.back() + refined->summary.num_solves, refined->summary.num_iterations);

  int calls = 0;
  options.on_iteration = [&calls](int) { return ++calls < 3; };
  EXPECT_EQ(RefineDepthTrajectory(scene.front_end, scene.odometry, scene.calibration, options).status().code(),
            absl::StatusCode::kCancelled);
  EXPECT_EQ(calls, 3);
}

TEST(DepthRefinementTest, EachHalfAloneIsWorseThanTheJointProblem) {
  const Scene scene = MakeScene(120, 2);
  RefinementOptions joint;
  const double joint_error = Rms(
      scene.truth, RefineDepthTrajectory(scene.front_end, scene.odometry, scene.calibration, joint)->world_from_depth);
  RefinementOptions depth_only = joint;
  depth_only.use_reprojection = false;
  const double depth_error =
      Rms(scene.truth,
          RefineDepthTrajectory(scene.front_end, scene.odometry, scene.calibration, depth_only)->world_from_depth);
  EXPECT_LT(joint_error, depth_error);
}

TEST(DepthRefinementTest, CauchyLossResistsWrongMatchesBetterThanHuber) {
  // 15 % wrong matches, all displaced the same way (as a repeated texture would): Huber's constant
  // influence lets them pull the poses; Cauchy's falls off.
  // The loss alone: no outlier rounds.
  const Scene scene = MakeScene(120, 8, 0.0, 0.15);
  RefinementOptions cauchy;
  cauchy.outlier_rounds = 0;
  RefinementOptions huber = cauchy;
  huber.loss = FeatureLoss::kHuber;
  const absl::StatusOr<TrajectoryRefinement> with_cauchy =
      RefineDepthTrajectory(scene.front_end, scene.odometry, scene.calibration, cauchy);
  const absl::StatusOr<TrajectoryRefinement> with_huber =
      RefineDepthTrajectory(scene.front_end, scene.odometry, scene.calibration, huber);
  ASSERT_TRUE(with_cauchy.ok() && with_huber.ok());
  const double error_cauchy = Rms(scene.truth, with_cauchy->world_from_depth);
  const double error_huber = Rms(scene.truth, with_huber->world_from_depth);
  std::printf("odometry %.4f m, Huber %.4f m, Cauchy %.4f m\n", Rms(scene.truth, scene.odometry), error_huber,
              error_cauchy);
  EXPECT_LT(error_cauchy, 0.9 * error_huber);
}

TEST(DepthRefinementTest, EstimatesTheRollingShutterReadout) {
  const Scene scene = MakeScene(120, 5, /*readout_s=*/0.03);
  RefinementOptions global_shutter;
  global_shutter.estimate_readout = false;
  absl::StatusOr<TrajectoryRefinement> ignored =
      RefineDepthTrajectory(scene.front_end, scene.odometry, scene.calibration, global_shutter);
  absl::StatusOr<TrajectoryRefinement> estimated =
      RefineDepthTrajectory(scene.front_end, scene.odometry, scene.calibration);
  ASSERT_TRUE(ignored.ok() && estimated.ok());
  EXPECT_NEAR(estimated->summary.readout_s, 0.03, 0.005) << estimated->summary.BriefReport();
  EXPECT_LT(Rms(scene.truth, estimated->world_from_depth), 0.5 * Rms(scene.truth, ignored->world_from_depth));
  EXPECT_LT(Rms(scene.truth, estimated->world_from_depth), 0.01);
}

TEST(DepthRefinementTest, SlidingWindowHoldsEarlierFramesAndRefinesTheWindow) {
  const Scene scene = MakeScene(120, 3);
  // 12 key frames (every 10th frame): the last 4 start at frame 80.
  absl::StatusOr<TrajectoryRefinement> refined =
      RefineSlidingWindow(scene.front_end, scene.odometry, scene.calibration, 4);
  ASSERT_TRUE(refined.ok()) << refined.status();
  EXPECT_EQ(refined->summary.num_free_frames, 40);
  for (int i = 0; i < 80; ++i) {
    EXPECT_TRUE(refined->world_from_depth[i].world_from_camera.isApprox(scene.odometry[i].world_from_camera, 1e-12))
        << i;
  }
  // The window's frames no longer drift away from the held frames: their error stays near frame
  // 79's (they are tied to the same landmarks), far below the odometry's, which keeps growing.
  const double held_error = (scene.truth[79].translation() - scene.odometry[79].world_from_camera.translation()).norm();
  const double before = Rms(scene.truth, scene.odometry, 80);
  const double after = Rms(scene.truth, refined->world_from_depth, 80);
  EXPECT_LT(after, before);
  EXPECT_LT(after, held_error + 0.5 * (before - held_error));
}

// The scene as it stood when frame n-1 had just arrived: frames, key frames and track observations
// before n.
Scene Truncated(const Scene& scene, int n) {
  Scene out = scene;
  out.truth.resize(n);
  out.odometry.resize(n);
  RgbFrontEndResult& front_end = out.front_end;
  front_end.world_from_camera.resize(n);
  std::erase_if(front_end.key_frames, [n](int k) { return k >= n; });
  for (Track& track : front_end.tracks) {
    std::erase_if(track.observations, [n](const TrackObservation& o) { return o.frame >= n; });
  }
  std::erase_if(front_end.tracks, [](const Track& track) { return track.observations.size() < 2; });
  return out;
}

// Local then global, as the pipeline runs it while frames arrive (worker/pipeline/streaming_rgb.h):
// each window starts from the previous windows' result and holds the frames before it there (not at
// the odometry); frames not yet refined follow the last refined frame's correction. A final solve
// started from the windows then reaches the trajectory a solve from the odometry reaches, from a
// lower cost.
TEST(DepthRefinementTest, SuccessiveWindowsThenAWarmStartedGlobalSolve) {
  const Scene scene = MakeScene(120, 5);
  const int n_all = static_cast<int>(scene.odometry.size());
  std::vector<Rigid3d> estimate;
  for (const StampedPose& p : scene.odometry) estimate.push_back(p.world_from_camera);
  for (int n = 40; n <= n_all; n += 20) {  // after every second key frame (key frames every 10th)
    const Scene partial = Truncated(scene, n);
    RefinementOptions options;
    options.max_iterations = 10;
    options.outlier_rounds = 0;
    options.initial_world_from_depth.assign(estimate.begin(), estimate.begin() + n);
    absl::StatusOr<TrajectoryRefinement> window =
        RefineSlidingWindow(partial.front_end, partial.odometry, scene.calibration, 4, options);
    ASSERT_TRUE(window.ok()) << window.status();
    const int first_free = n - window->summary.num_free_frames;
    EXPECT_EQ(first_free, n == 40 ? 1 : n - 40);
    for (int i = 0; i < first_free; ++i) {
      EXPECT_TRUE(window->world_from_depth[i].world_from_camera.isApprox(estimate[i], 1e-12)) << n << " " << i;
    }
    for (int i = first_free; i < n; ++i) estimate[i] = window->world_from_depth[i].world_from_camera;
    const Rigid3d correction = estimate[n - 1] * scene.odometry[n - 1].world_from_camera.inverse();
    for (int i = n; i < n_all; ++i) estimate[i] = correction * scene.odometry[i].world_from_camera;
  }
  std::vector<StampedPose> windowed = scene.odometry;
  for (int i = 0; i < n_all; ++i) windowed[i].world_from_camera = estimate[i];
  const double odometry_error = Rms(scene.truth, scene.odometry);
  const double windowed_error = Rms(scene.truth, windowed);
  EXPECT_LT(windowed_error, 0.5 * odometry_error) << odometry_error;

  absl::StatusOr<TrajectoryRefinement> cold = RefineDepthTrajectory(scene.front_end, scene.odometry, scene.calibration);
  RefinementOptions warm_options;
  warm_options.initial_world_from_depth = estimate;
  absl::StatusOr<TrajectoryRefinement> warm =
      RefineDepthTrajectory(scene.front_end, scene.odometry, scene.calibration, warm_options);
  ASSERT_TRUE(cold.ok()) << cold.status();
  ASSERT_TRUE(warm.ok()) << warm.status();
  EXPECT_LT(warm->summary.initial_cost, 0.5 * cold->summary.initial_cost);
  for (int i = 0; i < n_all; ++i) {
    EXPECT_LT((warm->world_from_depth[i].world_from_camera.translation() -
               cold->world_from_depth[i].world_from_camera.translation())
                  .norm(),
              1e-3)
        << i;
  }
  EXPECT_LT(Rms(scene.truth, warm->world_from_depth), windowed_error);
  // The gauge is a named option: frame 0 is held by default (above: its pose is the odometry's) and
  // free with GaugeFixing::kNone.
  EXPECT_TRUE(cold->world_from_depth[0].world_from_camera.isApprox(scene.odometry[0].world_from_camera, 1e-12));
  EXPECT_EQ(cold->summary.num_free_frames, n_all - 1);
  RefinementOptions free_gauge;
  free_gauge.gauge = GaugeFixing::kNone;
  free_gauge.max_iterations = 5;
  absl::StatusOr<TrajectoryRefinement> unfixed =
      RefineDepthTrajectory(scene.front_end, scene.odometry, scene.calibration, free_gauge);
  ASSERT_TRUE(unfixed.ok()) << unfixed.status();
  EXPECT_EQ(unfixed->summary.num_free_frames, n_all);
  // One ICP edge per consecutive pair, free gauge or not (the free gauge once read an edge into
  // frame -1: found by AddressSanitizer).
  EXPECT_EQ(unfixed->summary.num_odometry_residuals, n_all - 1);
  EXPECT_EQ(cold->summary.num_odometry_residuals, n_all - 1);
  // Initial poses of the wrong count are refused.
  warm_options.initial_world_from_depth.pop_back();
  EXPECT_EQ(RefineDepthTrajectory(scene.front_end, scene.odometry, scene.calibration, warm_options).status().code(),
            absl::StatusCode::kInvalidArgument);
}

// Splits every track into pieces of at most `length` consecutive frames: only the loop edges then
// tie frames far apart.
void ShortenTracks(Scene* scene, int length) {
  std::vector<Track> pieces;
  for (const Track& track : scene->front_end.tracks) {
    Track piece;
    auto flush = [&]() {
      if (piece.observations.size() >= 2) {
        Eigen::Vector3d sum = Eigen::Vector3d::Zero();
        for (const TrackObservation& o : piece.observations) sum += o.point_in_world;
        piece.has_point = piece.point_from_depth = true;
        piece.point_in_world = sum / static_cast<double>(piece.observations.size());
        pieces.push_back(piece);
      }
      piece = Track();
    };
    for (const TrackObservation& o : track.observations) {
      if (!piece.observations.empty() && o.frame / length != piece.observations.front().frame / length) flush();
      piece.observations.push_back(o);
    }
    flush();
  }
  scene->front_end.tracks = std::move(pieces);
}

// A loop edge between frames a and b: the landmarks both colour cameras see (true poses), as depth
// points in each (at the depth instant, which is the colour instant here) with the Kinect's noise.
LoopEdge TrueLoop(const Scene& scene, int a, int b, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> unit(0.0, 1.0);
  const Rigid3d depth_from_color = scene.calibration.color_from_depth.inverse();
  const Rigid3d color_a = scene.truth[a] * depth_from_color, color_b = scene.truth[b] * depth_from_color;
  auto noisy = [&](const Eigen::Vector3d& p) { return p * (1.0 + 1.43e-3 * p.z() * unit(rng)); };
  LoopEdge loop;
  loop.frame_a = a;
  loop.frame_b = b;
  for (const Eigen::Vector3d& landmark : scene.landmarks) {
    const Eigen::Vector3d in_a = color_a.inverse() * landmark, in_b = color_b.inverse() * landmark;
    if (in_a.z() < 0.3 || in_b.z() < 0.3 || std::abs(in_a.x() / in_a.z()) > 0.6 || std::abs(in_b.x() / in_b.z()) > 0.6)
      continue;
    loop.points_in_a.push_back(noisy(in_a));
    loop.points_in_b.push_back(noisy(in_b));
  }
  loop.a_from_b = color_a.inverse() * color_b;
  return loop;
}

TEST(DepthRefinementTest, LoopEdgesCloseTheLoopAndAFalseLoopIsRejected) {
  // 240 frames: the camera's motion repeats after 120, so frame k + 120 sees what frame k saw.
  Scene scene = MakeScene(240, 6);
  ShortenTracks(&scene, 8);
  std::vector<LoopEdge> loops;
  for (int k = 0; k < 120; k += 10) loops.push_back(TrueLoop(scene, k, k + 120, 100 + k));
  for (const LoopEdge& loop : loops) ASSERT_GE(loop.points_in_a.size(), 20u);

  RefinementOptions options;
  const absl::StatusOr<TrajectoryRefinement> without =
      RefineDepthTrajectory(scene.front_end, scene.odometry, scene.calibration, options);
  const absl::StatusOr<TrajectoryRefinement> with =
      RefineDepthTrajectory(scene.front_end, scene.odometry, scene.calibration, options, loops);
  ASSERT_TRUE(without.ok() && with.ok());
  std::printf("odometry %.4f m, refined without loops %.4f m, with loops %.4f m\n", Rms(scene.truth, scene.odometry),
              Rms(scene.truth, without->world_from_depth), Rms(scene.truth, with->world_from_depth));
  const double error_without = Rms(scene.truth, without->world_from_depth);
  const double error_with = Rms(scene.truth, with->world_from_depth);
  EXPECT_LT(error_with, 0.5 * error_without) << with->summary.BriefReport();
  EXPECT_EQ(with->summary.loops_accepted, static_cast<int>(loops.size()));
  EXPECT_EQ(with->summary.loops_rejected, 0);
  EXPECT_GT(with->summary.num_loop_residuals, 0);
  EXPECT_EQ(with->summary.ToJson()["loops_accepted"], static_cast<int>(loops.size()));

  // A false loop: the pairs of the loop 30 -> 150 put between frames 60 and 170, which saw other
  // parts of the room (its rigid fit would pass RANSAC: the pairs are self-consistent).
  std::vector<LoopEdge> with_false = loops;
  LoopEdge wrong = loops[3];
  wrong.frame_a = 60;
  wrong.frame_b = 170;
  with_false.push_back(wrong);
  const absl::StatusOr<TrajectoryRefinement> guarded =
      RefineDepthTrajectory(scene.front_end, scene.odometry, scene.calibration, options, with_false);
  ASSERT_TRUE(guarded.ok());
  EXPECT_FALSE(guarded->loop_accepted.back()) << guarded->summary.BriefReport();
  EXPECT_LT(guarded->loop_switches.back(), 0.2);
  for (size_t l = 0; l < loops.size(); ++l) EXPECT_GT(guarded->loop_switches[l], 0.8) << l;
  EXPECT_EQ(guarded->summary.loops_rejected, 1);
  EXPECT_LT(Rms(scene.truth, guarded->world_from_depth), 1.2 * error_with + 0.001);

  // A loop naming a frame that does not exist is refused.
  std::vector<LoopEdge> bad = loops;
  bad.front().frame_b = 240;
  EXPECT_FALSE(RefineDepthTrajectory(scene.front_end, scene.odometry, scene.calibration, options, bad).ok());
}

TEST(DepthRefinementTest, IcpPriorInformationCarriesTheHessianToTheRelativePose) {
  using Matrix6d = Eigen::Matrix<double, 6, 6>;
  // Three frames; frame 1 aligned to frame 0 (its target) with a Hessian that fixes the rotation
  // well and leaves the translation along x free; frame 2 fell back (zero Hessian).
  std::vector<StampedPose> odometry(3);
  odometry[0].world_from_camera = Pose(0.1, 0.0, Eigen::Vector3d(0.2, 0.0, 0.0));
  odometry[1].world_from_camera = odometry[0].world_from_camera * Pose(0.02, 0.01, Eigen::Vector3d(0.01, 0.0, 0.0));
  odometry[2].world_from_camera = odometry[1].world_from_camera;
  Matrix6d hessian = Matrix6d::Zero();
  hessian.diagonal() << 400.0, 400.0, 400.0, 1e-6, 100.0, 100.0;  // (omega, v)
  std::vector<Matrix6d> hessians = {Matrix6d::Zero(), hessian, Matrix6d::Zero()};
  std::vector<Rigid3d> target_from_source = {Rigid3d::Identity(),
                                             odometry[0].world_from_camera.inverse() * odometry[1].world_from_camera,
                                             Rigid3d::Identity()};
  RefinementOptions options;
  const std::vector<Matrix6d> information = IcpPriorInformation(odometry, hessians, target_from_source, options);
  ASSERT_EQ(information.size(), 3u);
  EXPECT_TRUE(information[0].isZero(0.0));
  EXPECT_TRUE(information[2].isZero(0.0));
  // The only aligned frame is the median: its mean whitened information is 1.
  Matrix6d fixed_sqrt_inverse = Matrix6d::Zero();
  fixed_sqrt_inverse.diagonal() << 0.003, 0.003, 0.003, 0.3 * M_PI / 180, 0.3 * M_PI / 180, 0.3 * M_PI / 180;
  EXPECT_NEAR((fixed_sqrt_inverse * information[1] * fixed_sqrt_inverse).trace() / 6.0, 1.0, 1e-9);
  // Shape: with the target being frame 0 itself, e = A delta; the free direction (translation
  // along x) stays free, the constrained ones keep their ratio.
  const Eigen::Vector3d free_x = Eigen::Vector3d::UnitX();
  Eigen::Matrix<double, 6, 1> translation_x = Eigen::Matrix<double, 6, 1>::Zero();
  translation_x.head<3>() = free_x;
  Eigen::Matrix<double, 6, 1> translation_y = Eigen::Matrix<double, 6, 1>::Zero();
  translation_y(1) = 1.0;
  EXPECT_LT(translation_x.dot(information[1] * translation_x),
            1e-6 * translation_y.dot(information[1] * translation_y));
  // A refinement given these uses them for frame 1 and the fixed sigmas for frame 2; sizes must agree.
  Scene scene = MakeScene(20, 7);
  RefinementOptions with_information;
  with_information.odometry_information.assign(20, Matrix6d::Zero());
  with_information.odometry_information[5] = information[1];
  absl::StatusOr<TrajectoryRefinement> refined =
      RefineDepthTrajectory(scene.front_end, scene.odometry, scene.calibration, with_information);
  ASSERT_TRUE(refined.ok()) << refined.status();
  EXPECT_EQ(refined->summary.num_information_priors, 1);
  with_information.odometry_information.pop_back();
  EXPECT_FALSE(RefineDepthTrajectory(scene.front_end, scene.odometry, scene.calibration, with_information).ok());
}

TEST(DepthRefinementTest, RejectsBadInput) {
  Scene scene = MakeScene(20, 4);
  RefinementOptions options;
  options.pixel_sigma_px = 0.0;
  EXPECT_FALSE(RefineDepthTrajectory(scene.front_end, scene.odometry, scene.calibration, options).ok());
  EXPECT_FALSE(RefineDepthTrajectory(scene.front_end, {}, scene.calibration).ok());
  scene.odometry.pop_back();  // one pose fewer than the front end has
  EXPECT_FALSE(RefineDepthTrajectory(scene.front_end, scene.odometry, scene.calibration).ok());
}

}  // namespace
}  // namespace rgbd
