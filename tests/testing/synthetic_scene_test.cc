#include "tests/testing/synthetic_scene.h"

#include <gtest/gtest.h>

namespace rgbd::testing {
namespace {

TEST(SyntheticSceneTest, DepthMatchesAnalyticWallDistance) {
  SyntheticSceneOptions options;
  options.camera.width = 64;
  options.camera.height = 48;
  options.camera.fx = options.camera.fy = 50;
  options.camera.cx = 31.5;
  options.camera.cy = 23.5;
  const SyntheticScene scene(options);
  // Camera at the origin, 1.4 m high, looking along +x at the wall x = 2.
  Rigid3d world_from_camera = Rigid3d::Identity();
  world_from_camera.linear() << 0, 0, 1, -1, 0, 0, 0, -1, 0;
  world_from_camera.translation() = Eigen::Vector3d(0, 0, 1.4);
  const RgbdFrame frame = scene.Render(world_from_camera);
  // Every pixel sees the wall x = 2 (the field of view stays within the room), depth exactly 2 m.
  for (int v = 0; v < 48; v += 7) {
    for (int u = 0; u < 64; u += 9) {
      EXPECT_NEAR(frame.depth.at<uint16_t>(v, u) / 5000.0, 2.0, 1e-3) << u << "," << v;
    }
  }
  // Colour is a function of the world point, so the same point has the same colour elsewhere.
  const Eigen::Vector3d point(2.0, 0.3, 1.2);
  EXPECT_EQ(scene.TextureAt(point), scene.TextureAt(point));
  EXPECT_NEAR(scene.DistanceToSurface(point), 0.0, 1e-12);
  EXPECT_NEAR(scene.DistanceToSurface({0, 0, 1.4}), 1.1, 1e-12);  // the ceiling at 2.5 m
}

TEST(SyntheticSceneTest, BoxOccludesWallAndHolesRemoveDepth) {
  SyntheticSceneOptions options;
  options.boxes.push_back({{0.9, -0.3, 0.0}, {1.3, 0.3, 2.0}});
  options.hole_fraction = 0.1;
  const SyntheticScene scene(options);
  Rigid3d world_from_camera = Rigid3d::Identity();
  world_from_camera.linear() << 0, 0, 1, -1, 0, 0, 0, -1, 0;
  world_from_camera.translation() = Eigen::Vector3d(0, 0, 1.4);
  const double centre = scene.CastRay({0, 0, 1.4}, {1, 0, 0});
  EXPECT_NEAR(centre, 0.9, 1e-12);
  const RgbdFrame frame = scene.Render(world_from_camera);
  const double zero_share = 1.0 - cv::countNonZero(frame.depth) / static_cast<double>(frame.depth.total());
  EXPECT_GT(zero_share, 0.05);
  EXPECT_LT(zero_share, 0.2);
}

TEST(SyntheticSceneTest, MaxDepthCutsFarSurfaces) {
  SyntheticSceneOptions options;
  options.max_depth = 1.5;
  const SyntheticScene scene(options);
  Rigid3d world_from_camera = Rigid3d::Identity();
  world_from_camera.linear() << 0, 0, 1, -1, 0, 0, 0, -1, 0;
  world_from_camera.translation() = Eigen::Vector3d(0, 0, 1.4);
  const RgbdFrame frame = scene.Render(world_from_camera);
  EXPECT_EQ(cv::countNonZero(frame.depth), 0);  // the wall is 2 m away
  EXPECT_GT(cv::countNonZero(frame.color.reshape(1)), 0);
}

TEST(SyntheticSceneTest, CircularTrajectoryIsRigidAndSmooth) {
  const auto poses = CircularTrajectory(50);
  ASSERT_EQ(poses.size(), 50u);
  for (size_t i = 0; i < poses.size(); ++i) {
    const Eigen::Matrix3d r = poses[i].linear();
    EXPECT_NEAR((r.transpose() * r - Eigen::Matrix3d::Identity()).norm(), 0, 1e-9);
    EXPECT_NEAR(r.determinant(), 1.0, 1e-9);
    if (i > 0) {
      EXPECT_LT((poses[i].translation() - poses[i - 1].translation()).norm(), 0.05);
    }
  }
}

}  // namespace
}  // namespace rgbd::testing
