#include "common/geometry/calibration_check.h"

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <limits>

namespace rgbd {
namespace {

constexpr double kNan = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

RgbdCalibration Freiburg1() {
  RgbdCalibration calibration;
  calibration.color.fx = 517.3;
  calibration.color.fy = 516.5;
  calibration.color.cx = 318.6;
  calibration.color.cy = 255.3;
  calibration.color.distortion = {0.2624, -0.9531, -0.0054, 0.0026, 1.1633};
  calibration.depth = calibration.color;
  return calibration;
}

// The status of Freiburg1() changed by `change`, with the expectation that it is INVALID_ARGUMENT
// and its message names `field`.
void ExpectRefused(const std::function<void(RgbdCalibration&)>& change, const std::string& field) {
  RgbdCalibration calibration = Freiburg1();
  change(calibration);
  const absl::Status status = CheckCalibration(calibration, "calibration.");
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << field << ": " << status;
  EXPECT_NE(status.message().find("calibration." + field), std::string::npos) << status;
}

TEST(CalibrationCheckTest, AcceptsRealSensors) {
  EXPECT_TRUE(CheckCalibration(Freiburg1()).ok());
  RgbdCalibration kinect_azure = Freiburg1();  // 4096x3072 colour, 640x576 depth, not registered
  kinect_azure.color.width = 4096;
  kinect_azure.color.height = 3072;
  kinect_azure.color.fx = kinect_azure.color.fy = 1950.0;
  kinect_azure.color.cx = 2048.0;
  kinect_azure.color.cy = 1536.0;
  kinect_azure.depth.width = 640;
  kinect_azure.depth.height = 576;
  kinect_azure.depth.cx = 320.0;
  kinect_azure.depth.cy = 288.0;
  kinect_azure.depth_registered_to_color = false;
  kinect_azure.depth_units_per_metre = 1000.0;
  kinect_azure.color_from_depth.translation() = Eigen::Vector3d(-0.032, -0.002, 0.004);
  kinect_azure.color_from_depth.linear() = Eigen::AngleAxisd(0.1, Eigen::Vector3d::UnitX()).toRotationMatrix();
  EXPECT_TRUE(CheckCalibration(kinect_azure).ok()) << CheckCalibration(kinect_azure);
  // The largest sizes: a side of 8192 within 16 MP, and 4096x4096.
  RgbdCalibration wide = Freiburg1();
  wide.depth_registered_to_color = false;
  wide.color.width = 8192;
  wide.color.height = 2048;
  EXPECT_TRUE(CheckCalibration(wide).ok()) << CheckCalibration(wide);
  wide.color.width = wide.color.height = 4096;
  EXPECT_TRUE(CheckCalibration(wide).ok()) << CheckCalibration(wide);
  // The principal point on the image's border is still inside.
  RgbdCalibration border = Freiburg1();
  border.color.cx = 0.0;
  border.color.cy = 480.0;
  EXPECT_TRUE(CheckCalibration(border).ok());
}

TEST(CalibrationCheckTest, RefusesImageSizesNoFrameCanHave) {
  ExpectRefused([](RgbdCalibration& c) { c.color.width = 0; }, "color.width");
  ExpectRefused([](RgbdCalibration& c) { c.color.height = -480; }, "color.height");
  ExpectRefused([](RgbdCalibration& c) { c.depth.width = 8193; }, "depth.width");
  // 16384x16384 was accepted before; 8192x8192 is 64 MP, past the 16 MP area.
  ExpectRefused(
      [](RgbdCalibration& c) {
        c.color.width = c.color.height = 16384;
        c.depth = c.color;
      },
      "color.width");
  ExpectRefused(
      [](RgbdCalibration& c) {
        c.color.width = c.color.height = 8192;
        c.depth = c.color;
      },
      "color.width x height");
}

TEST(CalibrationCheckTest, RefusesNonFiniteOrNonPositiveIntrinsics) {
  ExpectRefused([](RgbdCalibration& c) { c.color.fx = kNan; }, "color.fx");
  ExpectRefused([](RgbdCalibration& c) { c.color.fy = -516.5; }, "color.fy");
  ExpectRefused([](RgbdCalibration& c) { c.color.fx = 0.0; }, "color.fx");
  ExpectRefused([](RgbdCalibration& c) { c.depth.fy = kInf; }, "depth.fy");
  ExpectRefused([](RgbdCalibration& c) { c.color.fx = 2e6; }, "color.fx");
  ExpectRefused([](RgbdCalibration& c) { c.color.cx = kNan; }, "color.cx");
  ExpectRefused([](RgbdCalibration& c) { c.color.cx = -1.0; }, "color.cx");
  ExpectRefused([](RgbdCalibration& c) { c.depth.cy = 481.0; }, "depth.cy");
  ExpectRefused([](RgbdCalibration& c) { c.color.distortion[2] = kNan; }, "color.distortion[2]");
  ExpectRefused([](RgbdCalibration& c) { c.depth.distortion[4] = -1e300; }, "depth.distortion[4]");
}

TEST(CalibrationCheckTest, RefusesBadExtrinsicsDepthUnitsAndAffine) {
  ExpectRefused([](RgbdCalibration& c) { c.depth_units_per_metre = 0.0; }, "depth_units_per_metre");
  ExpectRefused([](RgbdCalibration& c) { c.depth_units_per_metre = -5000.0; }, "depth_units_per_metre");
  ExpectRefused([](RgbdCalibration& c) { c.depth_units_per_metre = kNan; }, "depth_units_per_metre");
  ExpectRefused([](RgbdCalibration& c) { c.color_from_depth.translation().x() = kNan; }, "color_from_depth");
  ExpectRefused([](RgbdCalibration& c) { c.color_from_depth.translation().z() = 11.0; }, "color_from_depth");
  // A quaternion of norm 2 gives a scaled matrix, a zero one the zero matrix: not rotations.
  ExpectRefused([](RgbdCalibration& c) { c.color_from_depth.linear() *= 2.0; }, "color_from_depth");
  ExpectRefused([](RgbdCalibration& c) { c.color_from_depth.linear().setZero(); }, "color_from_depth");
  ExpectRefused([](RgbdCalibration& c) { c.color_from_depth.linear() = -Eigen::Matrix3d::Identity(); },
                "color_from_depth");
  ExpectRefused([](RgbdCalibration& c) { c.depth_to_color_affine[5] = kInf; }, "depth_to_color_affine[5]");
  ExpectRefused([](RgbdCalibration& c) { c.depth_to_color_affine = {1, 2, 0, 2, 4, 0}; }, "depth_to_color_affine");
  ExpectRefused(
      [](RgbdCalibration& c) {
        c.depth.width = 320;
        c.depth.height = 240;
        c.depth.cx = 160;
        c.depth.cy = 120;
      },
      "depth_registered_to_color");
}

}  // namespace
}  // namespace rgbd
