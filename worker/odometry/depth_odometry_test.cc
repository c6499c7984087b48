#include "worker/odometry/depth_odometry.h"

#include <gtest/gtest.h>

#include <cmath>
#include <iostream>

#include "tests/testing/synthetic_scene.h"

namespace rgbd {
namespace {

using testing::SyntheticScene;
using testing::SyntheticSceneOptions;

SyntheticSceneOptions SceneOptions() {
  SyntheticSceneOptions options;
  options.camera.width = 320;
  options.camera.height = 240;
  options.camera.fx = options.camera.fy = 262.5;
  options.camera.cx = 159.5;
  options.camera.cy = 119.5;
  options.depth_units_per_metre = 10000.0;
  options.boxes.push_back({{0.6, 0.8, 0.0}, {1.1, 1.4, 0.9}});
  options.boxes.push_back({{-1.5, 0.9, 0.0}, {-0.9, 1.5, 1.1}});
  options.boxes.push_back({{1.2, -0.6, 0.0}, {1.6, -0.1, 1.3}});
  return options;
}

// A view into the room's (2, 2) corner over the boxes, so that walls, floor and boxes constrain
// every motion.
Rigid3d CornerStart() {
  Rigid3d start = Rigid3d::Identity();
  start.linear() << 0, 0, 1, -1, 0, 0, 0, -1, 0;
  start.linear() = Eigen::AngleAxisd(0.6, Eigen::Vector3d::UnitZ()).toRotationMatrix() * start.linear() *
                   Eigen::AngleAxisd(-0.35, Eigen::Vector3d::UnitX()).toRotationMatrix();
  start.translation() = Eigen::Vector3d(-0.5, 0.0, 1.3);
  return start;
}

// A hand-held-like path from CornerStart(): each step moves ~1.5 cm and turns ~2 degrees.
std::vector<Rigid3d> CornerPath(int frames) {
  const Rigid3d start = CornerStart();
  std::vector<Rigid3d> path;
  for (int i = 0; i < frames; ++i) {
    Eigen::Matrix<double, 6, 1> twist;
    twist << 0.035 * std::sin(0.7 * i), 0.03 * i, 0.01 * std::cos(0.5 * i), 0.012 * i,
        0.004 * std::sin(0.9 * i), 0.01 * i;
    path.push_back(start * ExpSe3(twist));
  }
  return path;
}

double PositionError(const Rigid3d& a, const Rigid3d& b) {
  return (a.translation() - b.translation()).norm();
}

// Tracks `frames` poses of the synthetic circular path; returns the worst position and rotation
// error relative to the first frame.
void TrackCircle(OdometryTargetMode mode, int frames, double* worst_metres, double* worst_degrees) {
  const SyntheticScene scene(SceneOptions());
  const std::vector<Rigid3d> path = CornerPath(frames);
  DepthOdometryOptions options;
  options.target_mode = mode;
  options.min_inliers = 200;
  DepthOdometry odometry(scene.calibration(), options);
  ASSERT_TRUE(odometry.status().ok()) << odometry.status();
  *worst_metres = 0.0;
  *worst_degrees = 0.0;
  for (int i = 0; i < frames; ++i) {
    auto result = odometry.Track(scene.Render(path[i], i, i / 30.0));
    ASSERT_TRUE(result.ok()) << result.status();
    EXPECT_FALSE(result->fell_back) << result->BriefReport();
    const Rigid3d expected = path[0].inverse() * path[i];
    *worst_metres = std::max(*worst_metres, PositionError(result->world_from_camera, expected));
    *worst_degrees = std::max(*worst_degrees, RotationAngleDeg(expected.inverse() * result->world_from_camera));
  }
}

TEST(DepthOdometryTest, FrameToFrameFollowsASyntheticPath) {
  double metres = 0, degrees = 0;
  TrackCircle(OdometryTargetMode::kPreviousFrame, 12, &metres, &degrees);
  EXPECT_LT(metres, 0.002);
  EXPECT_LT(degrees, 0.2);
}

TEST(DepthOdometryTest, FrameToKeyframeFollowsASyntheticPath) {
  double metres = 0, degrees = 0;
  TrackCircle(OdometryTargetMode::kKeyframe, 12, &metres, &degrees);
  EXPECT_LT(metres, 0.002);
  EXPECT_LT(degrees, 0.2);
}

TEST(DepthOdometryTest, FrameToModelUsesTheSuppliedPrediction) {
  // The "model" is the exact scene rendered at the previous pose; tracking against it is exact.
  const SyntheticScene scene(SceneOptions());
  const std::vector<Rigid3d> path = CornerPath(6);
  DepthOdometryOptions options;
  options.min_inliers = 200;
  DepthOdometry odometry(scene.calibration(), options);
  const PinholeCamera camera = odometry.undistorted_camera();
  for (int i = 0; i < 6; ++i) {
    if (i > 0) {
      // Vertex and normal maps of the scene seen from the last tracked pose (in world = path[0]).
      const Rigid3d world_from_prediction = odometry.world_from_camera();
      const Rigid3d scene_from_prediction = path[0] * world_from_prediction;
      cv::Mat vertices(camera.height, camera.width, CV_32FC3, cv::Scalar::all(NAN));
      cv::Mat normals(camera.height, camera.width, CV_32FC3, cv::Scalar::all(NAN));
      for (int v = 0; v < camera.height; ++v) {
        for (int u = 0; u < camera.width; ++u) {
          const Eigen::Vector3d ray = camera.Unproject(Eigen::Vector2d(u, v), 1.0);
          const Eigen::Vector3d direction = (scene_from_prediction.linear() * ray).normalized();
          const double distance = scene.CastRay(scene_from_prediction.translation(), direction);
          if (distance <= 0) continue;
          const Eigen::Vector3d point = ray * (distance / ray.norm());
          vertices.at<cv::Vec3f>(v, u) = cv::Vec3f(point.x(), point.y(), point.z());
        }
      }
      // Normals of the exact points by central differences (the maps a raycast would give).
      ComputeNormalMap(vertices, 0.05, &normals);
      ASSERT_TRUE(odometry.SetModelTarget(vertices, normals, camera, world_from_prediction).ok());
    }
    auto result = odometry.Track(scene.Render(path[i], i, i / 30.0));
    ASSERT_TRUE(result.ok());
    EXPECT_FALSE(result->fell_back) << result->BriefReport();
    if (i > 0) {
      EXPECT_EQ(result->target, OdometryTargetKind::kModel);
    }
    const Rigid3d expected = path[0].inverse() * path[i];
    EXPECT_LT(PositionError(result->world_from_camera, expected), 0.002) << "frame " << i;
    EXPECT_LT(RotationAngleDeg(expected.inverse() * result->world_from_camera), 0.2) << "frame " << i;
  }
  cv::Mat depth;
  odometry.UndistortedDepth(&depth);
  EXPECT_EQ(depth.type(), CV_32FC1);
  EXPECT_EQ(depth.cols, camera.width);
}

TEST(DepthOdometryTest, EmptyFrameFallsBackAndTrackingResumes) {
  const SyntheticScene scene(SceneOptions());
  const std::vector<Rigid3d> path = CornerPath(12);
  DepthOdometryOptions options;
  options.min_inliers = 200;
  options.motion_prior = MotionPrior::kIdentity;
  DepthOdometry odometry(scene.calibration(), options);
  ASSERT_TRUE(odometry.Track(scene.Render(path[0], 0, 0.0)).ok());
  ASSERT_TRUE(odometry.Track(scene.Render(path[1], 1, 1 / 30.0)).ok());
  const Rigid3d before = odometry.world_from_camera();

  RgbdFrame empty = scene.Render(path[2], 2, 2 / 30.0);
  empty.depth.setTo(0);
  auto failed = odometry.Track(empty);
  ASSERT_TRUE(failed.ok()) << failed.status();
  EXPECT_TRUE(failed->fell_back);
  EXPECT_FALSE(failed->failure_reason.empty());
  EXPECT_TRUE(failed->world_from_camera.isApprox(before));  // identity prior: the last pose

  // The empty frame did not replace the reference: the next real frame tracks again.
  auto resumed = odometry.Track(scene.Render(path[3], 3, 3 / 30.0));
  ASSERT_TRUE(resumed.ok());
  EXPECT_FALSE(resumed->fell_back) << resumed->BriefReport();
  const Rigid3d expected = path[0].inverse() * path[3];
  EXPECT_LT(PositionError(resumed->world_from_camera, expected), 0.002);
}

TEST(DepthOdometryTest, FlatWallFallsBackOnTheDegenerateHessian) {
  SyntheticSceneOptions scene_options = SceneOptions();
  scene_options.boxes.clear();
  const SyntheticScene scene(scene_options);
  Rigid3d wall = Rigid3d::Identity();
  wall.linear() << 0, 0, 1, -1, 0, 0, 0, -1, 0;  // looking along +x at the x = 2 wall
  wall.translation() = Eigen::Vector3d(1.2, 0.0, 1.25);
  const Rigid3d slide = MakeRigid3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(0.01, 0.0, 0.0));
  DepthOdometryOptions options;
  options.motion_prior = MotionPrior::kIdentity;
  DepthOdometry odometry(scene.calibration(), options);
  ASSERT_TRUE(odometry.Track(scene.Render(wall, 0, 0.0)).ok());
  auto result = odometry.Track(scene.Render(wall * slide, 1, 1 / 30.0));
  ASSERT_TRUE(result.ok());
  EXPECT_TRUE(result->fell_back);
  EXPECT_NE(result->failure_reason.find("degenerate"), std::string::npos) << result->failure_reason;
  EXPECT_TRUE(result->world_from_camera.matrix().allFinite());
}

TEST(DepthOdometryTest, ImplausibleMotionFallsBack) {
  // Frames ~1.6 cm apart, stamped 1/30 s apart: about 0.5 m/s, beyond a 0.05 m/s bound.
  const SyntheticScene scene(SceneOptions());
  const std::vector<Rigid3d> path = CornerPath(12);
  DepthOdometryOptions options;
  options.min_inliers = 200;
  options.max_speed = 0.05;
  DepthOdometry odometry(scene.calibration(), options);
  ASSERT_TRUE(odometry.Track(scene.Render(path[0], 0, 0.0)).ok());
  auto result = odometry.Track(scene.Render(path[1], 1, 1 / 30.0));
  ASSERT_TRUE(result.ok());
  EXPECT_TRUE(result->fell_back);
  EXPECT_NE(result->failure_reason.find("speed"), std::string::npos) << result->failure_reason;
}

// Issue 25, item 5: a camera that swings back and forth, seen at 7.5 Hz (fr1/rpy with --every 4:
// 6-14 degrees a frame, the direction changing): the constant-velocity prior then points the
// wrong way, up to twice the step off, and the alignment from it fails or is weak. The features'
// pose (ORB on the registered colour, backed by both depths, RANSAC) seeds a second alignment.
TEST(DepthOdometryTest, FeatureSeedTracksAnOscillatingCameraAtLowFrameRate) {
  const SyntheticScene scene(SceneOptions());
  const Rigid3d start = CornerStart();
  std::vector<Rigid3d> path;
  for (int i = 0; i < 10; ++i) {
    // Yaw and pitch swing by +-12 and +-6 degrees around the start, a quarter period a frame.
    const double yaw = 0.21 * std::sin(0.5 * M_PI * i), pitch = 0.1 * std::cos(0.5 * M_PI * i);
    Rigid3d swing = Rigid3d::Identity();
    swing.linear() =
        (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitY()) * Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitX()))
            .toRotationMatrix();
    swing.translation() = Eigen::Vector3d(0.02 * std::sin(0.5 * M_PI * i), 0.0, 0.01 * i);
    path.push_back(start * swing);
  }
  auto track = [&](bool feature_seed, int* fell_back, int* seeded, double* worst_metres, double* worst_degrees) {
    DepthOdometryOptions options;
    options.min_inliers = 200;
    options.feature_seed = feature_seed;
    DepthOdometry odometry(scene.calibration(), options);
    *fell_back = *seeded = 0;
    *worst_metres = *worst_degrees = 0.0;
    for (size_t i = 0; i < path.size(); ++i) {
      auto result = odometry.Track(scene.Render(path[i], static_cast<int>(i), i / 7.5));
      ASSERT_TRUE(result.ok()) << result.status();
      *fell_back += result->fell_back ? 1 : 0;
      *seeded += result->feature_seeded ? 1 : 0;
      if (i > 0) {
        EXPECT_EQ(result->feature_seed_available, feature_seed);
      }
      const Rigid3d expected = path[0].inverse() * path[i];
      *worst_metres = std::max(*worst_metres, PositionError(result->world_from_camera, expected));
      *worst_degrees = std::max(*worst_degrees, RotationAngleDeg(expected.inverse() * result->world_from_camera));
    }
  };
  int fell_back = 0, seeded = 0;
  double metres = 0.0, degrees = 0.0;
  track(false, &fell_back, &seeded, &metres, &degrees);
  std::cout << "without seeds: " << fell_back << " fall-backs, worst " << metres << " m, " << degrees << " deg\n";
  EXPECT_TRUE(fell_back > 0 || degrees > 2.0) << "the prior alone must struggle here, or the test shows nothing";
  track(true, &fell_back, &seeded, &metres, &degrees);
  std::cout << "with seeds: " << fell_back << " fall-backs, " << seeded << " seeded, worst " << metres << " m, "
            << degrees << " deg\n";
  EXPECT_EQ(fell_back, 0);
  EXPECT_GT(seeded, 0);
  EXPECT_LT(metres, 0.01);
  EXPECT_LT(degrees, 0.5);
}

// The model's raycast holds only what was fused: after a fast turn it overlaps the new frame a
// little (here: every other band of rows of a strip, 14 % of the image). The alignment from the prior keeps too small a
// share of the frame's points and is rejected; the one from the feature seed is accepted at the
// seed's own, lower gate (DepthOdometryOptions::feature_seed_min_inlier_fraction), and with the
// seed's gate as strict as the prior's the frame falls back.
TEST(DepthOdometryTest, SeededAlignmentPassesItsOwnGateOnAPartialModel) {
  const SyntheticScene scene(SceneOptions());
  const std::vector<Rigid3d> path = CornerPath(2);
  auto track_second = [&](double seed_gate) {
    DepthOdometryOptions options;
    options.min_inliers = 200;
    options.feature_seed_min_inlier_fraction = seed_gate;
    DepthOdometry odometry(scene.calibration(), options);
    EXPECT_TRUE(odometry.Track(scene.Render(path[0], 0, 0.0)).ok());
    const PinholeCamera camera = odometry.undistorted_camera();
    cv::Mat vertices(camera.height, camera.width, CV_32FC3, cv::Scalar::all(NAN));
    cv::Mat normals(camera.height, camera.width, CV_32FC3, cv::Scalar::all(NAN));
    for (int v = 0; v < camera.height; ++v) {
      if ((v / 16) % 2 == 1) continue;  // bands of 16 rows of the left 28 %: both walls
      for (int u = 0; u < camera.width * 9 / 32; ++u) {
        const Eigen::Vector3d ray = camera.Unproject(Eigen::Vector2d(u, v), 1.0);
        const Eigen::Vector3d direction = (path[0].linear() * ray).normalized();
        const double distance = scene.CastRay(path[0].translation(), direction);
        if (distance <= 0) continue;
        const Eigen::Vector3d point = ray * (distance / ray.norm());
        vertices.at<cv::Vec3f>(v, u) = cv::Vec3f(point.x(), point.y(), point.z());
      }
    }
    ComputeNormalMap(vertices, 0.05, &normals);
    EXPECT_TRUE(odometry.SetModelTarget(vertices, normals, camera, Rigid3d::Identity()).ok());
    auto result = odometry.Track(scene.Render(path[1], 1, 1 / 30.0));
    EXPECT_TRUE(result.ok()) << result.status();
    return result.ok() ? *result : OdometryResult();
  };
  const OdometryResult strict = track_second(0.15);
  EXPECT_TRUE(strict.fell_back) << strict.BriefReport();
  EXPECT_NE(strict.failure_reason.find("inlier fraction"), std::string::npos) << strict.failure_reason;
  const OdometryResult seeded = track_second(0.05);
  std::cout << "strict: " << strict.BriefReport() << "\nseed gate 0.05: " << seeded.BriefReport() << "\n";
  EXPECT_FALSE(seeded.fell_back) << seeded.BriefReport();
  EXPECT_TRUE(seeded.feature_seeded);
  EXPECT_EQ(seeded.target, OdometryTargetKind::kModel);
  EXPECT_GT(seeded.inlier_fraction, 0.05);
  EXPECT_LT(seeded.inlier_fraction, 0.15);
  const Rigid3d expected = path[0].inverse() * path[1];
  EXPECT_LT(PositionError(seeded.world_from_camera, expected), 0.003);
  EXPECT_LT(RotationAngleDeg(expected.inverse() * seeded.world_from_camera), 0.3);
}

// A turn larger than feature_seed_above_rotation_deg is where ICP can settle in a wrong minimum
// that passes every gate (fr1/rpy at 7.5 Hz: a 19-degree step came out 3.7 degrees off with 54 %
// inliers), so the features are asked even when the alignment looks strong; a small turn that
// aligns well is not seeded (the ORB and RANSAC cost 40-60 ms a frame).
TEST(DepthOdometryTest, ALargeTurnIsCheckedAgainstTheFeatures) {
  const SyntheticScene scene(SceneOptions());
  const Rigid3d start = CornerStart();
  auto second_frame = [&](double yaw_deg) {
    Rigid3d turn = Rigid3d::Identity();
    turn.linear() = Eigen::AngleAxisd(yaw_deg * M_PI / 180.0, Eigen::Vector3d::UnitY()).toRotationMatrix();
    DepthOdometryOptions options;
    options.min_inliers = 200;
    DepthOdometry odometry(scene.calibration(), options);
    EXPECT_TRUE(odometry.Track(scene.Render(start, 0, 0.0)).ok());
    auto result = odometry.Track(scene.Render(start * turn, 1, 1 / 7.5));
    EXPECT_TRUE(result.ok()) << result.status();
    if (!result.ok()) return OdometryResult();
    EXPECT_FALSE(result->fell_back) << result->BriefReport();
    EXPECT_LT(RotationAngleDeg(turn.inverse() * result->world_from_camera), 0.3) << result->BriefReport();
    return *result;
  };
  const OdometryResult small = second_frame(3.0);
  EXPECT_EQ(small.seed_inliers, 0) << small.BriefReport();
  const OdometryResult large = second_frame(10.0);
  EXPECT_GT(large.seed_inliers, 0) << large.BriefReport();
}

TEST(DepthOdometryTest, BadOptionsAndBadFramesAreErrors) {
  const SyntheticScene scene(SceneOptions());
  DepthOdometryOptions bad;
  bad.icp.iterations_per_level.clear();
  DepthOdometry broken(scene.calibration(), bad);
  EXPECT_FALSE(broken.status().ok());
  EXPECT_FALSE(broken.Track(scene.Render(Rigid3d::Identity())).ok());

  DepthOdometry odometry(scene.calibration(), DepthOdometryOptions());
  ASSERT_TRUE(odometry.status().ok());
  RgbdFrame wrong;
  wrong.depth = cv::Mat(240, 320, CV_32FC1, cv::Scalar(1.0));
  EXPECT_FALSE(odometry.Track(wrong).ok());
  EXPECT_EQ(odometry.frames_tracked(), 0);
}

}  // namespace
}  // namespace rgbd
