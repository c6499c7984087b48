#include "worker/calibration/zhang_initialization.h"

#include <Eigen/Geometry>
#include <gtest/gtest.h>

namespace rgbd::calibration {
namespace {

// H = K [r1 r2 t] for a board pose camera_from_board (eq. 4 with Z = 0).
Eigen::Matrix3d HomographyOf(const PinholeIntrinsics& k, const Rigid3d& camera_from_board) {
  Eigen::Matrix3d rt;
  rt.col(0) = camera_from_board.linear().col(0);
  rt.col(1) = camera_from_board.linear().col(1);
  rt.col(2) = camera_from_board.translation();
  return k.Matrix() * rt;
}

Rigid3d Pose(double ax, double ay, double az, const Eigen::Vector3d& t) {
  Rigid3d pose = Rigid3d::Identity();
  pose.linear() = (Eigen::AngleAxisd(ax, Eigen::Vector3d::UnitX()) * Eigen::AngleAxisd(ay, Eigen::Vector3d::UnitY()) *
                   Eigen::AngleAxisd(az, Eigen::Vector3d::UnitZ()))
                      .toRotationMatrix();
  pose.translation() = t;
  return pose;
}

TEST(ZhangInitialization, RecoversIntrinsicsAndPosesFromExactHomographies) {
  PinholeIntrinsics truth;
  truth.fx = 535.0;
  truth.fy = 531.0;
  truth.cx = 330.0;
  truth.cy = 236.0;
  const std::vector<Rigid3d> poses = {Pose(0.3, -0.2, 0.1, {-0.1, -0.05, 0.5}), Pose(-0.4, 0.1, -0.2, {-0.08, 0.0, 0.45}),
                                      Pose(0.1, 0.5, 0.3, {-0.12, -0.07, 0.6}), Pose(-0.2, -0.4, 0.0, {0.0, -0.1, 0.55})};
  std::vector<Eigen::Matrix3d> homographies;
  for (const Rigid3d& pose : poses) homographies.push_back(-3.0 * HomographyOf(truth, pose));  // any scale and sign
  const auto k = IntrinsicsFromHomographies(homographies, 640, 480);
  ASSERT_TRUE(k.ok()) << k.status();
  EXPECT_NEAR(k->fx, truth.fx, 1e-6);
  EXPECT_NEAR(k->fy, truth.fy, 1e-6);
  EXPECT_NEAR(k->cx, truth.cx, 1e-6);
  EXPECT_NEAR(k->cy, truth.cy, 1e-6);
  for (size_t i = 0; i < poses.size(); ++i) {
    const Rigid3d estimate = CameraFromBoardFromHomography(homographies[i], *k);
    EXPECT_LT((estimate.linear() - poses[i].linear()).norm(), 1e-8);
    EXPECT_LT((estimate.translation() - poses[i].translation()).norm(), 1e-8);
  }
}

TEST(ZhangInitialization, TwoViewsSufficeWithZeroSkew) {
  PinholeIntrinsics truth;
  truth.fx = 600.0;
  truth.fy = 600.0;
  truth.cx = 320.0;
  truth.cy = 240.0;
  const std::vector<Eigen::Matrix3d> homographies = {
      HomographyOf(truth, Pose(0.4, 0.1, 0.0, {0, 0, 0.5})), HomographyOf(truth, Pose(-0.1, 0.45, 0.2, {0, 0, 0.5}))};
  const auto k = IntrinsicsFromHomographies(homographies, 640, 480);
  ASSERT_TRUE(k.ok()) << k.status();
  EXPECT_NEAR(k->fx, truth.fx, 1e-6);
  EXPECT_NEAR(k->cy, truth.cy, 1e-6);
}

TEST(ZhangInitialization, RejectsDegenerateViews) {
  PinholeIntrinsics truth;
  truth.fx = truth.fy = 500.0;
  truth.cx = 320.0;
  truth.cy = 240.0;
  // Fronto-parallel boards (pure translation / rotation about the optical axis) do not constrain f.
  const std::vector<Eigen::Matrix3d> homographies = {HomographyOf(truth, Pose(0, 0, 0.0, {0, 0, 0.5})),
                                                     HomographyOf(truth, Pose(0, 0, 0.5, {0.1, 0, 0.6})),
                                                     HomographyOf(truth, Pose(0, 0, 1.0, {0, 0.1, 0.7}))};
  EXPECT_FALSE(IntrinsicsFromHomographies(homographies, 640, 480).ok());
  EXPECT_FALSE(IntrinsicsFromHomographies({homographies[0]}, 640, 480).ok());
  EXPECT_FALSE(IntrinsicsFromHomographies(homographies, 0, 480).ok());
}

}  // namespace
}  // namespace rgbd::calibration
