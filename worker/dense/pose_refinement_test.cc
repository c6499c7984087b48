#include "worker/dense/pose_refinement.h"

#include <gtest/gtest.h>

#include "tests/testing/synthetic_scene.h"
#include "worker/dense/dense_enhancement.h"

namespace rgbd {
namespace {

Rigid3d LookingAlongX(const Eigen::Vector3d& position) {
  Eigen::Matrix3d axes;
  axes.col(0) = Eigen::Vector3d(0, -1, 0);
  axes.col(1) = Eigen::Vector3d(0, 0, -1);
  axes.col(2) = Eigen::Vector3d(1, 0, 0);
  Rigid3d pose = Rigid3d::Identity();
  pose.linear() = axes;
  pose.translation() = position;
  return pose;
}

class PoseRefinementTest : public ::testing::Test {
 protected:
  void SetUp() override {
    testing::SyntheticSceneOptions options;
    options.room_min = Eigen::Vector3d(-1.0, -2.0, 0.0);
    options.room_max = Eigen::Vector3d(2.5, 2.0, 2.5);
    options.boxes.push_back({Eigen::Vector3d(1.2, -0.5, 0.6), Eigen::Vector3d(1.6, 0.1, 1.5)});
    options.texture_scale = 0.3;
    options.texture_octaves = 4;
    scene_ = std::make_unique<testing::SyntheticScene>(options);
    world_from_reference_ = LookingAlongX({0.0, 0.0, 1.25});
    world_from_neighbour_ = LookingAlongX({0.0, 0.06, 1.3});
    world_from_neighbour_.linear() =
        Eigen::AngleAxisd(0.1, Eigen::Vector3d::UnitZ()).toRotationMatrix() * world_from_neighbour_.linear();
    reference_ = View(world_from_reference_, 0);
    neighbour_ = View(world_from_neighbour_, 1);
  }

  DenseView View(const Rigid3d& pose, int index) const {
    const RgbdFrame frame = scene_->Render(pose, index);
    absl::StatusOr<DenseView> view =
        PrepareDenseView({0.0, frame.color, frame.depth, pose}, scene_->calibration(), 1, 10.0);
    EXPECT_TRUE(view.ok());
    return *view;
  }

  std::unique_ptr<testing::SyntheticScene> scene_;
  Rigid3d world_from_reference_, world_from_neighbour_;
  DenseView reference_, neighbour_;
};

// From 0.9 degrees and 2 cm off to within 0.1 degrees and 5 mm. (The optimum itself sits ~0.07 degrees
// from the truth: the sensor depth carried onto the half-resolution grid keeps each sample's depth
// on the nearest pixel's ray, wrong by up to half a pixel on slanted surfaces.)
TEST_F(PoseRefinementTest, SixDofRecoversAPerturbedRelativePose) {
  const Rigid3d truth = world_from_neighbour_.inverse() * world_from_reference_;
  Eigen::Matrix<double, 6, 1> twist;
  twist << 0.012, -0.008, 0.01, 0.015, -0.01, 0.01;  // ~0.9 degrees, ~2 cm
  const Rigid3d perturbed = ExpSe3(twist) * truth;
  PoseRefinementOptions options;
  options.refine_translation = true;
  PoseRefinementReport report;
  const Rigid3d refined = RefineRelativePose(reference_, neighbour_, perturbed, options, &report);
  EXPECT_TRUE(report.refined);
  EXPECT_LT(report.final_rms, report.initial_rms);
  EXPECT_LT(RotationAngleDeg(refined * truth.inverse()), 0.1) << report.final_rms;
  EXPECT_LT((refined.translation() - truth.translation()).norm(), 0.005);
}

// The default refines the rotation only: a 0.9 degree turn of the neighbour about its centre is
// undone, and the translation is only turned with it (the baseline keeps its length).
TEST_F(PoseRefinementTest, RotationOnlyRecoversAPerturbedRotationAndKeepsTheBaseline) {
  const Rigid3d truth = world_from_neighbour_.inverse() * world_from_reference_;
  Eigen::Matrix<double, 6, 1> twist;
  twist << 0.012, -0.008, 0.01, 0.0, 0.0, 0.0;
  const Rigid3d perturbed = ExpSe3(twist) * truth;
  ASSERT_GT(RotationAngleDeg(perturbed * truth.inverse()), 0.8);
  PoseRefinementReport report;
  const Rigid3d refined = RefineRelativePose(reference_, neighbour_, perturbed, PoseRefinementOptions(), &report);
  EXPECT_TRUE(report.refined);
  EXPECT_LT(report.final_rms, report.initial_rms);
  EXPECT_LT(RotationAngleDeg(refined * truth.inverse()), 0.1) << report.final_rms;
  EXPECT_NEAR(refined.translation().norm(), perturbed.translation().norm(), 1e-9);
  EXPECT_LT((refined.translation() - truth.translation()).norm(), 0.002);
}

// With a translation error the rotation-only refinement cannot reach the truth, and it does not
// move the baseline's length; the 6-DOF one does (SixDofRecoversAPerturbedRelativePose).
TEST_F(PoseRefinementTest, RotationOnlyLeavesATranslationErrorAlone) {
  const Rigid3d truth = world_from_neighbour_.inverse() * world_from_reference_;
  Eigen::Matrix<double, 6, 1> twist;
  twist << 0.0, 0.0, 0.0, 0.02, 0.0, 0.0;  // 2 cm along the neighbour's x
  const Rigid3d perturbed = ExpSe3(twist) * truth;
  const Rigid3d refined = RefineRelativePose(reference_, neighbour_, perturbed, PoseRefinementOptions());
  EXPECT_NEAR(refined.translation().norm(), perturbed.translation().norm(), 1e-9);
  EXPECT_GT((refined.translation() - truth.translation()).norm(), 0.01);
}

TEST_F(PoseRefinementTest, KeepsAnExactPose) {
  const Rigid3d truth = world_from_neighbour_.inverse() * world_from_reference_;
  PoseRefinementReport report;
  const Rigid3d refined = RefineRelativePose(reference_, neighbour_, truth, PoseRefinementOptions(), &report);
  EXPECT_LT(RotationAngleDeg(refined * truth.inverse()), 0.1);
  EXPECT_LT((refined.translation() - truth.translation()).norm(), 0.005);
}

TEST_F(PoseRefinementTest, WithoutDepthReturnsThePoseUnchanged) {
  DenseView no_depth = reference_;
  no_depth.sensor_depth = cv::Mat();
  const Rigid3d initial = world_from_neighbour_.inverse() * world_from_reference_;
  PoseRefinementReport report;
  const Rigid3d refined = RefineRelativePose(no_depth, neighbour_, initial, PoseRefinementOptions(), &report);
  EXPECT_FALSE(report.refined);
  EXPECT_TRUE(refined.isApprox(initial));
}

}  // namespace
}  // namespace rgbd
