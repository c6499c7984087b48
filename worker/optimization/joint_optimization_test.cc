#include "worker/optimization/joint_optimization.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "worker/estimators/similarity_transform.h"

namespace rgbd {
namespace {

// A room (4 x 4 x 2.5 m, landmarks on its walls, floor and ceiling) walked around twice on a circle,
// camera looking outward. Exact ground truth; depth-like noise on the observed points; the
// odometry drifts by a per-step random error plus a yaw bias.
struct LoopScene {
  std::vector<Rigid3d> ground_truth;   // world_from_camera
  std::vector<Rigid3d> initial;        // drifted odometry poses
  std::vector<OdometryEdge> odometry;  // consecutive edges of the drifted odometry
  std::vector<Track> tracks;           // within-lap tracks (no track spans the two laps)
  std::vector<LoopEdge> loops;         // true loops: lap-2 frame with the lap-1 frame at its spot
  int frames_per_lap = 0;
};

constexpr double kStepSigmaTranslation = 0.004;  // metres per frame: the injected odometry noise
constexpr double kStepSigmaRotation = 0.003;     // radians per frame
constexpr double kYawBias = 0.004;               // radians per frame of systematic drift

Eigen::Vector3d NoisyPoint(const Eigen::Vector3d& point, std::mt19937_64& rng) {
  std::normal_distribution<double> unit(0.0, 1.0);
  const double z = point.z();
  const double sigma_z = 1.43e-3 * z * z, sigma_lateral = z / 525.0;
  return point + Eigen::Vector3d(sigma_lateral * unit(rng), sigma_lateral * unit(rng), sigma_z * unit(rng));
}

LoopScene MakeLoopScene(int frames_per_lap, uint64_t seed) {
  LoopScene scene;
  scene.frames_per_lap = frames_per_lap;
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> unit(0.0, 1.0);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  // Landmarks on the six faces of the room [-2, 2] x [-2, 2] x [0, 2.5].
  std::vector<Eigen::Vector3d> landmarks;
  for (int k = 0; k < 3000; ++k) {
    Eigen::Vector3d p(-2 + 4 * uniform(rng), -2 + 4 * uniform(rng), 2.5 * uniform(rng));
    const int face = k % 6;
    if (face == 0) p.x() = -2;
    if (face == 1) p.x() = 2;
    if (face == 2) p.y() = -2;
    if (face == 3) p.y() = 2;
    if (face == 4) p.z() = 0;
    if (face == 5) p.z() = 2.5;
    landmarks.push_back(p);
  }
  const int num_frames = 2 * frames_per_lap;
  for (int i = 0; i < num_frames; ++i) {
    const double angle = 2.0 * M_PI * i / frames_per_lap;
    const Eigen::Vector3d position(0.8 * std::cos(angle), 0.8 * std::sin(angle), 1.2);
    // Camera z (forward) outward and slightly down, x along the motion, y completing (down-ish).
    const Eigen::Vector3d forward = Eigen::Vector3d(std::cos(angle), std::sin(angle), -0.2).normalized();
    const Eigen::Vector3d right = forward.cross(Eigen::Vector3d::UnitZ()).normalized();
    const Eigen::Vector3d down = forward.cross(right);
    Eigen::Matrix3d rotation;
    rotation.col(0) = right;
    rotation.col(1) = down;
    rotation.col(2) = forward;
    Rigid3d pose = Rigid3d::Identity();
    pose.linear() = rotation;
    pose.translation() = position;
    scene.ground_truth.push_back(pose);
  }
  scene.initial.push_back(scene.ground_truth[0]);
  for (int i = 1; i < num_frames; ++i) {
    const Rigid3d motion = scene.ground_truth[i - 1].inverse() * scene.ground_truth[i];
    Eigen::Matrix<double, 6, 1> noise;
    noise << kStepSigmaRotation * unit(rng), kStepSigmaRotation * unit(rng) + kYawBias, kStepSigmaRotation * unit(rng),
        kStepSigmaTranslation * unit(rng), kStepSigmaTranslation * unit(rng), kStepSigmaTranslation * unit(rng);
    scene.initial.push_back(Orthonormalized(scene.initial.back() * motion * ExpSe3(noise)));
  }
  scene.odometry = ConsecutiveOdometryEdges(scene.initial, kStepSigmaTranslation, kStepSigmaRotation + kYawBias);

  // Observations: landmarks in front within the 640 x 480, f = 525 image, up to 4 m.
  auto observe = [&](int frame, const Eigen::Vector3d& landmark, Eigen::Vector3d* point_in_camera) {
    const Eigen::Vector3d p = scene.ground_truth[frame].inverse() * landmark;
    if (p.z() < 0.3 || p.z() > 4.0) return false;
    const double u = 525.0 * p.x() / p.z() + 319.5, v = 525.0 * p.y() / p.z() + 239.5;
    if (u < 0 || v < 0 || u >= 640 || v >= 480) return false;
    *point_in_camera = p;
    return true;
  };
  constexpr int kMaxTrackLength = 8;
  // Landmarks alternate in blocks of six (one per face) between the tracks and the loops.
  auto for_loops = [](size_t l) { return (l / 6) % 2 == 1; };
  for (size_t l = 0; l < landmarks.size(); ++l) {
    if (for_loops(l)) continue;
    Track track;
    auto flush = [&]() {
      if (track.observations.size() >= 2) scene.tracks.push_back(track);
      track = Track();
    };
    int last_frame = -10;
    for (int frame = 0; frame < num_frames; ++frame) {
      Eigen::Vector3d p;
      if (!observe(frame, landmarks[l], &p)) continue;
      if (frame != last_frame + 1 || static_cast<int>(track.observations.size()) >= kMaxTrackLength ||
          frame == frames_per_lap) {
        flush();
      }
      TrackObservation observation;
      observation.frame = frame;
      observation.has_point = true;
      observation.point_in_world = scene.initial[frame] * NoisyPoint(p, rng);  // through the initial pose
      track.observations.push_back(observation);
      last_frame = frame;
    }
    flush();
  }
  // True loops: every 6th frame of lap 2 with the frame one lap earlier.
  for (int b = frames_per_lap; b < num_frames; b += 6) {
    const int a = b - frames_per_lap;
    LoopEdge loop;
    loop.frame_a = a;
    loop.frame_b = b;
    loop.a_from_b = scene.ground_truth[a].inverse() * scene.ground_truth[b];
    for (size_t l = 0; l < landmarks.size(); ++l) {
      if (!for_loops(l)) continue;
      Eigen::Vector3d pa, pb;
      if (!observe(a, landmarks[l], &pa) || !observe(b, landmarks[l], &pb)) continue;
      loop.points_in_a.push_back(NoisyPoint(pa, rng));
      loop.points_in_b.push_back(NoisyPoint(pb, rng));
    }
    scene.loops.push_back(loop);
  }
  return scene;
}

// ATE RMSE after the rigid alignment of the estimated positions onto the ground truth, metres.
double AteRmse(const std::vector<Rigid3d>& ground_truth, const std::vector<Rigid3d>& estimate) {
  std::vector<Eigen::Vector3d> source, target;
  for (size_t i = 0; i < ground_truth.size(); ++i) {
    source.push_back(estimate[i].translation());
    target.push_back(ground_truth[i].translation());
  }
  Rigid3d gt_from_estimate;
  EXPECT_TRUE(EstimateRigid3d(source, target, &gt_from_estimate));
  double sum = 0;
  for (size_t i = 0; i < source.size(); ++i) sum += (gt_from_estimate * source[i] - target[i]).squaredNorm();
  return std::sqrt(sum / source.size());
}

JointOptimizationOptions TestOptions() {
  JointOptimizationOptions options;
  options.num_threads = 2;
  return options;
}

TEST(JointOptimizationTest, ClosesALoopWalkedTwice) {
  const LoopScene scene = MakeLoopScene(60, 1);
  const double ate_before = AteRmse(scene.ground_truth, scene.initial);
  absl::StatusOr<JointOptimizationResult> result =
      OptimizeTrajectory(scene.initial, scene.tracks, scene.odometry, scene.loops, TestOptions());
  ASSERT_TRUE(result.ok()) << result.status();
  const double ate_after = AteRmse(scene.ground_truth, result->world_from_camera);
  EXPECT_GT(ate_before, 10 * kStepSigmaTranslation) << "the injected drift should be large";
  EXPECT_LT(ate_after, 2 * kStepSigmaTranslation) << "before " << ate_before;
  EXPECT_EQ(result->summary.loops_accepted, static_cast<int>(scene.loops.size()));
  EXPECT_EQ(result->summary.loops_rejected, 0);
  EXPECT_LT(result->summary.final_cost, result->summary.initial_cost);
  EXPECT_GT(result->summary.num_point_residuals, 0);
  EXPECT_EQ(result->summary.num_odometry_residuals, 2 * scene.frames_per_lap - 1);
  EXPECT_GT(result->summary.num_loop_residuals, 0);
  EXPECT_EQ(result->summary.num_residual_blocks, result->summary.num_point_residuals +
                                                     result->summary.num_odometry_residuals +
                                                     result->summary.num_loop_residuals);
  // Gauge: the first frame stays where it was.
  EXPECT_LT((result->world_from_camera[0].matrix() - scene.initial[0].matrix()).norm(), 1e-9);
}

TEST(JointOptimizationTest, WithoutLoopsTheDriftAroundTheLoopRemains) {
  const LoopScene scene = MakeLoopScene(60, 1);
  absl::StatusOr<JointOptimizationResult> with_loops =
      OptimizeTrajectory(scene.initial, scene.tracks, scene.odometry, scene.loops, TestOptions());
  absl::StatusOr<JointOptimizationResult> without_loops =
      OptimizeTrajectory(scene.initial, scene.tracks, scene.odometry, {}, TestOptions());
  ASSERT_TRUE(with_loops.ok() && without_loops.ok());
  EXPECT_GT(AteRmse(scene.ground_truth, without_loops->world_from_camera),
            2 * AteRmse(scene.ground_truth, with_loops->world_from_camera));
}

// A false loop: frames a quarter lap apart (different walls) claimed to be 0.3 m from each other,
// with a self-consistent set of points (as repeated texture could give).
LoopEdge FalseLoop(const LoopScene& scene) {
  LoopEdge loop;
  loop.frame_a = 5;
  loop.frame_b = 5 + scene.frames_per_lap + scene.frames_per_lap / 4;
  loop.a_from_b = Rigid3d::Identity();
  loop.a_from_b.translation() = Eigen::Vector3d(0.3, 0.0, 0.0);
  std::mt19937_64 rng(99);
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  for (int k = 0; k < 150; ++k) {
    const Eigen::Vector3d point_in_b(uniform(rng), 0.7 * uniform(rng), 2.5 + uniform(rng));
    loop.points_in_b.push_back(point_in_b);
    loop.points_in_a.push_back(loop.a_from_b * point_in_b);
  }
  return loop;
}

TEST(JointOptimizationTest, AFalseLoopIsRejectedAndTheMapSurvives) {
  const LoopScene scene = MakeLoopScene(60, 1);
  std::vector<LoopEdge> loops = scene.loops;
  loops.push_back(FalseLoop(scene));
  absl::StatusOr<JointOptimizationResult> result =
      OptimizeTrajectory(scene.initial, scene.tracks, scene.odometry, loops, TestOptions());
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_FALSE(result->loop_accepted.back());
  EXPECT_EQ(result->summary.loops_rejected, 1);
  EXPECT_EQ(result->summary.loops_accepted, static_cast<int>(scene.loops.size()));
  EXPECT_LT(AteRmse(scene.ground_truth, result->world_from_camera), 2 * kStepSigmaTranslation);
}

TEST(JointOptimizationTest, AFalseLoopWithoutRobustnessWrecksTheMap) {
  // The same false loop with a plain least-squares loss and no rejection: the map breaks, which
  // shows the test above measures the safeguards.
  const LoopScene scene = MakeLoopScene(60, 1);
  std::vector<LoopEdge> loops = scene.loops;
  loops.push_back(FalseLoop(scene));
  JointOptimizationOptions options = TestOptions();
  options.loss = PointPairLoss::kNone;
  options.max_loop_rejection_rounds = 0;
  options.max_iterations = 20;
  absl::StatusOr<JointOptimizationResult> result =
      OptimizeTrajectory(scene.initial, scene.tracks, scene.odometry, loops, options);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_GT(AteRmse(scene.ground_truth, result->world_from_camera), 5 * kStepSigmaTranslation);
}

TEST(JointOptimizationTest, KeyFramesOnlyComposesTheOtherFrames) {
  const LoopScene scene = MakeLoopScene(60, 2);
  JointOptimizationOptions options = TestOptions();
  for (int k = 0; k < static_cast<int>(scene.initial.size()); k += 3) options.problem_frames.push_back(k);
  absl::StatusOr<JointOptimizationResult> result =
      OptimizeTrajectory(scene.initial, scene.tracks, scene.odometry, scene.loops, options);
  ASSERT_TRUE(result.ok()) << result.status();
  ASSERT_EQ(result->world_from_camera.size(), scene.initial.size());
  EXPECT_EQ(result->summary.num_problem_frames, static_cast<int>(options.problem_frames.size()));
  // A composed frame keeps its initial motion relative to the key frame before it.
  const Rigid3d initial_motion = scene.initial[3].inverse() * scene.initial[4];
  const Rigid3d result_motion = result->world_from_camera[3].inverse() * result->world_from_camera[4];
  EXPECT_LT((initial_motion.matrix() - result_motion.matrix()).norm(), 1e-9);
  EXPECT_LT(AteRmse(scene.ground_truth, result->world_from_camera), 3 * kStepSigmaTranslation);
}

TEST(JointOptimizationTest, ExactDataIsAFixedPoint) {
  LoopScene scene = MakeLoopScene(30, 3);
  // Odometry and tracks from the ground truth itself (no drift, exact points).
  scene.initial = scene.ground_truth;
  scene.odometry = ConsecutiveOdometryEdges(scene.ground_truth, 0.01, 0.01);
  absl::StatusOr<JointOptimizationResult> result =
      OptimizeTrajectory(scene.initial, {}, scene.odometry, {}, TestOptions());
  ASSERT_TRUE(result.ok());
  for (size_t i = 0; i < scene.initial.size(); ++i) {
    EXPECT_LT((result->world_from_camera[i].matrix() - scene.initial[i].matrix()).norm(), 1e-6) << i;
  }
  EXPECT_LT(result->summary.final_cost, 1e-12);
}

TEST(JointOptimizationTest, SqrtInformationFollowsTheDepthNoise) {
  const JointOptimizationOptions options;
  const Eigen::Matrix3d identity = Eigen::Matrix3d::Identity();
  const Eigen::Matrix3d near = PointPairSqrtInformation({0, 0, 1}, identity, {0, 0, 1}, identity, options);
  const Eigen::Matrix3d far = PointPairSqrtInformation({0, 0, 3}, identity, {0, 0, 3}, identity, options);
  // sigma_z = 1.43e-3 z^2 per point, two points: information along z = 1 / (2 sigma_z^2).
  EXPECT_NEAR((near.transpose() * near)(2, 2), 1.0 / (2 * std::pow(1.43e-3, 2)), 1.0);
  EXPECT_NEAR((far.transpose() * far)(2, 2), 1.0 / (2 * std::pow(1.43e-3 * 9, 2)), 1e-3);
  EXPECT_GT(near(2, 2), 8 * far(2, 2));  // 9x the sigma at 3x the distance
}

TEST(JointOptimizationTest, RejectsBadInput) {
  const std::vector<Rigid3d> poses(3, Rigid3d::Identity());
  JointOptimizationOptions options;
  options.loss_scale = 0;
  EXPECT_FALSE(OptimizeTrajectory(poses, {}, {}, {}, options).ok());
  EXPECT_FALSE(OptimizeTrajectory({}, {}, {}, {}, JointOptimizationOptions()).ok());
  std::vector<OdometryEdge> edges(1);
  edges[0].frame_b = 7;
  EXPECT_FALSE(OptimizeTrajectory(poses, {}, edges, {}, JointOptimizationOptions()).ok());
  Track track;
  track.observations.resize(2);
  track.observations[1].frame = -1;
  EXPECT_FALSE(OptimizeTrajectory(poses, {track}, {}, {}, JointOptimizationOptions()).ok());
  options = JointOptimizationOptions();
  options.problem_frames = {2, 1};
  EXPECT_FALSE(OptimizeTrajectory(poses, {}, {}, {}, options).ok());
}

}  // namespace
}  // namespace rgbd
