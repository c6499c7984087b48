#include "common/geometry/rigid3.h"

#include <gtest/gtest.h>

namespace rgbd {
namespace {

TEST(Rigid3Test, RotationAngle) {
  const Rigid3d transform =
      MakeRigid3d(Eigen::Quaterniond(Eigen::AngleAxisd(0.5, Eigen::Vector3d::UnitY())), {1, 2, 3});
  EXPECT_NEAR(RotationAngleDeg(transform), 0.5 * 180 / M_PI, 1e-9);
  EXPECT_NEAR(RotationAngleDeg(Rigid3d::Identity()), 0.0, 1e-9);
}

TEST(Rigid3Test, ExpSe3MatchesAngleAxisAndSmallTwist) {
  Eigen::Matrix<double, 6, 1> twist;
  twist << 0.1, -0.2, 0.3, 0.0, 0.0, 0.0;
  const Rigid3d transform = ExpSe3(twist);
  const Eigen::AngleAxisd expected(twist.head<3>().norm(), twist.head<3>().normalized());
  EXPECT_TRUE(transform.linear().isApprox(expected.toRotationMatrix(), 1e-12));
  twist << 0, 0, 0, 0.5, -0.25, 1.0;
  EXPECT_TRUE(ExpSe3(twist).translation().isApprox(Eigen::Vector3d(0.5, -0.25, 1.0), 1e-12));
}

TEST(Rigid3Test, OrthonormalizedKeepsRotationOrthonormal) {
  Rigid3d transform = Rigid3d::Identity();
  transform.linear() = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 1, 0).normalized()).toRotationMatrix();
  transform.linear()(0, 0) += 1e-6;
  const Rigid3d fixed = Orthonormalized(transform);
  EXPECT_NEAR((fixed.linear() * fixed.linear().transpose() - Eigen::Matrix3d::Identity()).norm(), 0,
              1e-12);
}

}  // namespace
}  // namespace rgbd
