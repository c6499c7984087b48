#include "common/geometry/camera.h"

#include <gtest/gtest.h>

#include <opencv2/calib3d.hpp>
#include <vector>

namespace rgbd {
namespace {

PinholeCamera Freiburg1() {
  PinholeCamera camera;
  camera.fx = 517.3;
  camera.fy = 516.5;
  camera.cx = 318.6;
  camera.cy = 255.3;
  camera.distortion = {0.2624, -0.9531, -0.0054, 0.0026, 1.1633};
  return camera;
}

TEST(PinholeCameraTest, ProjectUnprojectRoundTripWithDistortion) {
  const PinholeCamera camera = Freiburg1();
  for (double u : {5.0, 100.0, 318.6, 500.0, 635.0}) {
    for (double v : {5.0, 240.0, 470.0}) {
      const Eigen::Vector3d point = camera.Unproject({u, v}, 2.5);
      EXPECT_DOUBLE_EQ(point.z(), 2.5);
      const Eigen::Vector2d pixel = camera.Project(point);
      EXPECT_NEAR(pixel.x(), u, 1e-6);
      EXPECT_NEAR(pixel.y(), v, 1e-6);
    }
  }
}

TEST(PinholeCameraTest, PrincipalPointIsOnAxis) {
  const PinholeCamera camera = Freiburg1();
  const Eigen::Vector3d point = camera.Unproject({camera.cx, camera.cy}, 1.0);
  EXPECT_NEAR(point.x(), 0.0, 1e-12);
  EXPECT_NEAR(point.y(), 0.0, 1e-12);
}

TEST(PinholeCameraTest, DistortionMatchesEquationTwo) {
  PinholeCamera camera;
  camera.distortion = {0.1, 0.01, 0.001, 0.002, 0.0001};
  const double x = 0.3, y = -0.2, r2 = x * x + y * y;
  const double radial = 1 + 0.1 * r2 + 0.01 * r2 * r2 + 0.0001 * r2 * r2 * r2;
  const Eigen::Vector2d d = camera.Distort({x, y});
  EXPECT_NEAR(d.x(), x * radial + 2 * 0.001 * x * y + 0.002 * (r2 + 2 * x * x), 1e-15);
  EXPECT_NEAR(d.y(), y * radial + 0.001 * (r2 + 2 * y * y) + 2 * 0.002 * x * y, 1e-15);
}

// The Azure Kinect's NFOV depth camera from its factory calibration (OpenCV's rational model):
// the strongest distortion a supported sensor has, 1.5x the Kinect v1's at the corners.
PinholeCamera AzureKinectDepth() {
  PinholeCamera camera;
  camera.width = 640;
  camera.height = 576;
  camera.fx = 504.608;
  camera.fy = 504.733;
  camera.cx = 332.781;
  camera.cy = 348.830;
  camera.distortion = {0.54794, -0.020971, 2.0558e-05, -7.2104e-05, -0.0026522, 0.88968, 0.086130, -0.013910};
  return camera;
}

TEST(PinholeCameraTest, RationalDistortionMatchesOpenCv) {
  const PinholeCamera camera = AzureKinectDepth();
  const cv::Matx33d k(camera.fx, 0, camera.cx, 0, camera.fy, camera.cy, 0, 0, 1);
  const std::vector<double> coefficients(camera.distortion.begin(), camera.distortion.end());
  std::vector<cv::Point3d> points;
  for (double x : {-0.6, -0.2, 0.0, 0.35, 0.7}) {
    for (double y : {-0.55, 0.0, 0.25, 0.6}) points.emplace_back(x * 1.7, y * 1.7, 1.7);
  }
  std::vector<cv::Point2d> expected;
  cv::projectPoints(points, cv::Vec3d::zeros(), cv::Vec3d::zeros(), k, coefficients, expected);
  for (size_t i = 0; i < points.size(); ++i) {
    const Eigen::Vector2d pixel = camera.Project({points[i].x, points[i].y, points[i].z});
    EXPECT_NEAR(pixel.x(), expected[i].x, 1e-9) << i;
    EXPECT_NEAR(pixel.y(), expected[i].y, 1e-9) << i;
  }
}

TEST(PinholeCameraTest, RationalUndistortionRoundTripsToTheImageCorners) {
  const PinholeCamera camera = AzureKinectDepth();
  for (double u : {0.0, 80.0, 332.781, 560.0, 639.0}) {
    for (double v : {0.0, 100.0, 348.83, 575.0}) {
      const Eigen::Vector3d point = camera.Unproject({u, v}, 1.5);
      const Eigen::Vector2d pixel = camera.Project(point);
      EXPECT_NEAR(pixel.x(), u, 1e-6) << u << " " << v;
      EXPECT_NEAR(pixel.y(), v, 1e-6) << u << " " << v;
    }
  }
}

TEST(PinholeCameraTest, ScaledPyramidLevelKeepsRays) {
  const PinholeCamera camera = Freiburg1().WithoutDistortion();
  const PinholeCamera half = camera.Scaled(1);
  EXPECT_EQ(half.width, 320);
  EXPECT_EQ(half.height, 240);
  const Eigen::Vector3d point(0.4, -0.3, 2.0);
  const Eigen::Vector2d full_pixel = camera.Project(point);
  const Eigen::Vector2d half_pixel = half.Project(point);
  EXPECT_NEAR(half_pixel.x(), (full_pixel.x() + 0.5) / 2 - 0.5, 1e-9);
  EXPECT_NEAR(half_pixel.y(), (full_pixel.y() + 0.5) / 2 - 0.5, 1e-9);
}

}  // namespace
}  // namespace rgbd
