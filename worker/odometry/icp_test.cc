#include "worker/odometry/icp.h"

#include <gtest/gtest.h>

#include <cmath>

#include "tests/testing/synthetic_scene.h"
#include "worker/depth/depth_preprocessing.h"

namespace rgbd {
namespace {

using testing::SyntheticBox;
using testing::SyntheticScene;
using testing::SyntheticSceneOptions;

SyntheticSceneOptions SceneOptions(bool distortion) {
  SyntheticSceneOptions options;
  options.camera.width = 320;
  options.camera.height = 240;
  options.camera.fx = options.camera.fy = 262.5;
  options.camera.cx = 159.5;
  options.camera.cy = 119.5;
  if (distortion) options.camera.distortion = {0.2624, -0.9531, -0.0054, 0.0026, 1.1633};
  options.depth_units_per_metre = 10000.0;  // 0.1 mm steps: "no noise"
  options.boxes.push_back({{0.6, 0.8, 0.0}, {1.1, 1.4, 0.9}});
  options.boxes.push_back({{1.2, -0.6, 0.0}, {1.6, -0.1, 1.3}});
  return options;
}

Rigid3d LookingAtTheBoxes() {
  // Camera at (-0.5, 0, 1.3) looking towards the room's (2, 2) corner over the boxes, slightly
  // down (camera: z forward, y down), so walls, floor and boxes constrain every motion.
  Rigid3d world_from_camera = Rigid3d::Identity();
  world_from_camera.linear() << 0, 0, 1, -1, 0, 0, 0, -1, 0;
  world_from_camera.linear() = Eigen::AngleAxisd(0.6, Eigen::Vector3d::UnitZ()).toRotationMatrix() *
                               world_from_camera.linear() *
                               Eigen::AngleAxisd(-0.35, Eigen::Vector3d::UnitX()).toRotationMatrix();
  world_from_camera.translation() = Eigen::Vector3d(-0.5, 0.0, 1.3);
  return world_from_camera;
}

Rigid3d SmallMotion() {  // 3 cm and 2.5 degrees
  return MakeRigid3d(
      Eigen::Quaterniond(Eigen::AngleAxisd(2.5 * M_PI / 180.0, Eigen::Vector3d(0.3, 1.0, -0.4).normalized())),
      Eigen::Vector3d(0.02, -0.015, 0.015));
}

DepthPyramid Preprocess(const SyntheticScene& scene, const RgbdFrame& frame) {
  auto preprocessor = DepthPreprocessor::Create(scene.calibration(), {});
  EXPECT_TRUE(preprocessor.ok()) << preprocessor.status();
  DepthPyramid pyramid;
  EXPECT_TRUE(preprocessor->Process(frame, &pyramid).ok());
  return pyramid;
}

// The pose error of an estimate: rotation in degrees, translation in metres.
void ExpectPoseNear(const Rigid3d& actual, const Rigid3d& expected, double degrees, double metres) {
  const Rigid3d error = expected.inverse() * actual;
  EXPECT_LT(RotationAngleDeg(error), degrees);
  EXPECT_LT(error.translation().norm(), metres);
}

class IcpMotionTest : public ::testing::TestWithParam<bool> {};

TEST_P(IcpMotionTest, RecoversAKnownMotionWithoutNoise) {
  const SyntheticScene scene(SceneOptions(GetParam()));
  const Rigid3d world_from_target = LookingAtTheBoxes();
  const Rigid3d target_from_source = SmallMotion();
  const DepthPyramid target = Preprocess(scene, scene.Render(world_from_target));
  const DepthPyramid source = Preprocess(scene, scene.Render(world_from_target * target_from_source));
  IcpOptions options;
  options.iterations_per_level = {15, 10, 10};
  options.stride_per_level = {1};
  auto result = AlignPointToPlane(source, target, Rigid3d::Identity(), options);
  ASSERT_TRUE(result.ok()) << result.status();
  ExpectPoseNear(result->target_from_source, target_from_source, 0.1, 0.001);
  EXPECT_GT(result->inlier_fraction, 0.8);
  EXPECT_LT(result->rmse, 0.001);
  EXPECT_GT(result->hessian_condition, 1e-4);
  EXPECT_FALSE(result->BriefReport().empty());
}

INSTANTIATE_TEST_SUITE_P(PinholeAndDistorted, IcpMotionTest, ::testing::Values(false, true));

TEST(IcpTest, PhotometricTermKeepsTheAlignmentExact) {
  const SyntheticScene scene(SceneOptions(false));
  const Rigid3d world_from_target = LookingAtTheBoxes();
  const Rigid3d target_from_source = SmallMotion();
  const DepthPyramid target = Preprocess(scene, scene.Render(world_from_target));
  const DepthPyramid source = Preprocess(scene, scene.Render(world_from_target * target_from_source));
  ASSERT_TRUE(source.levels[0].has_intensity());
  IcpOptions options;
  options.iterations_per_level = {15, 10, 10};
  options.stride_per_level = {1};
  options.photometric_weight = 0.01;
  auto result = AlignPointToPlane(source, target, Rigid3d::Identity(), options);
  ASSERT_TRUE(result.ok());
  ExpectPoseNear(result->target_from_source, target_from_source, 0.1, 0.001);
}

TEST(IcpTest, RobustLossesRecoverTheMotionToo) {
  const SyntheticScene scene(SceneOptions(false));
  const Rigid3d world_from_target = LookingAtTheBoxes();
  const Rigid3d target_from_source = SmallMotion();
  const DepthPyramid target = Preprocess(scene, scene.Render(world_from_target));
  const DepthPyramid source = Preprocess(scene, scene.Render(world_from_target * target_from_source));
  for (RobustLoss loss : {RobustLoss::kNone, RobustLoss::kTukey}) {
    IcpOptions options;
    options.iterations_per_level = {15, 10, 10};
    options.loss = loss;
    options.robust_scale = 0.05;
    auto result = AlignPointToPlane(source, target, Rigid3d::Identity(), options);
    ASSERT_TRUE(result.ok());
    ExpectPoseNear(result->target_from_source, target_from_source, 0.1, 0.001);
  }
}

TEST(IcpTest, OneThreadAndTwoThreadsAgree) {
  const SyntheticScene scene(SceneOptions(false));
  const Rigid3d world_from_target = LookingAtTheBoxes();
  const DepthPyramid target = Preprocess(scene, scene.Render(world_from_target));
  const DepthPyramid source = Preprocess(scene, scene.Render(world_from_target * SmallMotion()));
  IcpOptions options;
  options.threads = 1;
  auto one = AlignPointToPlane(source, target, Rigid3d::Identity(), options);
  options.threads = 2;
  auto two = AlignPointToPlane(source, target, Rigid3d::Identity(), options);
  ASSERT_TRUE(one.ok() && two.ok());
  ExpectPoseNear(one->target_from_source, two->target_from_source, 1e-3, 1e-6);
  EXPECT_EQ(one->inliers, two->inliers);
}

TEST(IcpTest, AFlatWallIsReportedAsDegenerate) {
  // Looking straight at one wall: in-plane translation and the rotation about the wall's normal
  // are unconstrained.
  SyntheticSceneOptions options = SceneOptions(false);
  options.boxes.clear();
  const SyntheticScene scene(options);
  Rigid3d world_from_camera = Rigid3d::Identity();
  world_from_camera.linear() << 0, 0, 1, -1, 0, 0, 0, -1, 0;
  world_from_camera.translation() = Eigen::Vector3d(1.0, 0.0, 1.25);  // 1 m from the x = 2 wall
  const DepthPyramid target = Preprocess(scene, scene.Render(world_from_camera));
  const Rigid3d shift = MakeRigid3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(0.0, 0.01, 0.0));
  const DepthPyramid source = Preprocess(scene, scene.Render(world_from_camera * shift));
  auto result = AlignPointToPlane(source, target, Rigid3d::Identity(), IcpOptions());
  ASSERT_TRUE(result.ok());
  EXPECT_LT(result->hessian_condition, 1e-5);
  EXPECT_TRUE(result->target_from_source.matrix().allFinite());
}

TEST(IcpTest, EmptyTargetGivesNoInliersAndNoCrash) {
  const SyntheticScene scene(SceneOptions(false));
  const DepthPyramid source = Preprocess(scene, scene.Render(LookingAtTheBoxes()));
  RgbdFrame empty;
  empty.depth = cv::Mat(240, 320, CV_16UC1, cv::Scalar(0));
  const DepthPyramid target = Preprocess(scene, empty);
  auto result = AlignPointToPlane(source, target, Rigid3d::Identity(), IcpOptions());
  ASSERT_TRUE(result.ok());
  EXPECT_EQ(result->inliers, 0);
  EXPECT_EQ(result->inlier_fraction, 0.0);
  EXPECT_TRUE(result->target_from_source.isApprox(Rigid3d::Identity()));
}

TEST(IcpTest, RejectsBadInput) {
  DepthPyramid empty;
  EXPECT_FALSE(AlignPointToPlane(empty, empty, Rigid3d::Identity(), IcpOptions()).ok());
  IcpOptions bad;
  bad.stride_per_level = {2, 0};
  std::string why;
  EXPECT_FALSE(bad.Check(&why));
  EXPECT_FALSE(why.empty());
  const SyntheticScene scene(SceneOptions(false));
  const DepthPyramid pyramid = Preprocess(scene, scene.Render(LookingAtTheBoxes()));
  EXPECT_FALSE(AlignPointToPlane(pyramid, pyramid, Rigid3d::Identity(), bad).ok());
}

// Depth noise that grows with z^2 (the Kinect model the weights assume): weighting the residuals
// by it recovers motions more accurately than equal weights, over several noisy frame pairs
// (measured: 1.14 vs 1.53 mm mean translation error). With a steeper synthetic noise (4 mm at
// 1 m) the default 3 mm floor is mismatched and the weights do not help (2.5 vs 2.3 mm).
TEST(IcpTest, DepthNoiseWeightsHelpUnderDistanceDependentNoise) {
  SyntheticSceneOptions scene_options = SceneOptions(false);
  scene_options.depth_noise_sigma_at_1m = 1.43e-3;  // the Kinect model: 1.4 mm at 1 m, 1.3 cm at 3 m
  const SyntheticScene scene(scene_options);
  const Rigid3d world_from_target = LookingAtTheBoxes();
  const Rigid3d target_from_source = SmallMotion();
  double error_weighted = 0.0, error_equal = 0.0;
  constexpr int kTrials = 6;
  for (int trial = 0; trial < kTrials; ++trial) {
    const DepthPyramid target = Preprocess(scene, scene.Render(world_from_target, 2 * trial));
    const DepthPyramid source = Preprocess(scene, scene.Render(world_from_target * target_from_source, 2 * trial + 1));
    for (bool weighted : {true, false}) {
      IcpOptions options;
      options.iterations_per_level = {15, 10, 10};
      options.depth_noise_weights = weighted;
      auto result = AlignPointToPlane(source, target, Rigid3d::Identity(), options);
      ASSERT_TRUE(result.ok());
      const double error = (target_from_source.inverse() * result->target_from_source).translation().norm();
      (weighted ? error_weighted : error_equal) += error / kTrials;
    }
  }
  EXPECT_LT(error_weighted, 0.9 * error_equal) << "weighted " << error_weighted << " m, equal " << error_equal << " m";
}

}  // namespace
}  // namespace rgbd
