#include "worker/depth/depth_registration.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "common/dataset/dataset.h"
#include "tests/testing/synthetic_scene.h"

namespace rgbd {
namespace {

// A rig like the held-out two-camera scans: a 320x240 depth camera 2.5 cm beside the 640x480
// colour camera and turned by 2 degrees, both seeing the synthetic room.
struct Rig {
  RgbdCalibration calibration;
  testing::SyntheticSceneOptions scene;
};

Rig MakeRig() {
  Rig rig;
  rig.scene.boxes.push_back({{0.8, -0.6, 0.0}, {1.3, 0.1, 0.9}});
  rig.scene.boxes.push_back({{1.5, 0.3, 0.0}, {1.9, 0.7, 1.7}});
  rig.calibration.color = PinholeCamera{};  // 640x480, f = 525
  rig.calibration.depth = PinholeCamera{};
  rig.calibration.depth.width = 320;
  rig.calibration.depth.height = 240;
  rig.calibration.depth.fx = rig.calibration.depth.fy = 290.0;
  rig.calibration.depth.cx = 159.5;
  rig.calibration.depth.cy = 119.5;
  rig.calibration.depth.distortion = {0.05, -0.02, 0.0, 0.0, 0.0};
  rig.calibration.color_from_depth.linear() =
      Eigen::AngleAxisd(2.0 * M_PI / 180.0, Eigen::Vector3d::UnitY()).toRotationMatrix();
  rig.calibration.color_from_depth.translation() = Eigen::Vector3d(-0.025, 0.0, 0.0);
  rig.calibration.depth_units_per_metre = 5000.0;
  rig.calibration.depth_registered_to_color = false;
  return rig;
}

// The colour camera in the room: looking along +x, z up.
Rigid3d RigPose() {
  Rigid3d world_from_color = Rigid3d::Identity();
  world_from_color.linear() =
      (Eigen::AngleAxisd(-M_PI / 2, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(-M_PI / 2, Eigen::Vector3d::UnitX()))
          .toRotationMatrix();
  world_from_color.translation() = Eigen::Vector3d(-0.5, 0.0, 1.2);
  return world_from_color;
}

// |mapped - truth| over the colour pixels where both have depth, and the share of the truth's
// pixels the map covers.
struct Agreement {
  double median_m = 1.0;
  double coverage = 0.0;
};

Agreement Compare(const cv::Mat& mapped, const cv::Mat& truth_raw, double units) {
  std::vector<double> errors;
  int truth_pixels = 0;
  for (int v = 0; v < truth_raw.rows; ++v) {
    for (int u = 0; u < truth_raw.cols; ++u) {
      const double truth = truth_raw.at<uint16_t>(v, u) / units;
      if (!(truth > 0.0)) continue;
      ++truth_pixels;
      const float z = mapped.at<float>(v, u);
      if (z > 0.0f) errors.push_back(std::abs(z - truth));
    }
  }
  Agreement out;
  if (errors.empty()) return out;
  std::nth_element(errors.begin(), errors.begin() + errors.size() / 2, errors.end());
  out.median_m = errors[errors.size() / 2];
  out.coverage = static_cast<double>(errors.size()) / std::max(truth_pixels, 1);
  return out;
}

TEST(DepthRegistrationTest, DepthCameraPixelsLandWhereTheColourCameraSeesThem) {
  const Rig rig = MakeRig();
  const Rigid3d world_from_color = RigPose();
  const Rigid3d world_from_depth = world_from_color * rig.calibration.color_from_depth;

  testing::SyntheticSceneOptions depth_view = rig.scene;
  depth_view.camera = rig.calibration.depth;
  testing::SyntheticSceneOptions color_view = rig.scene;
  color_view.camera = rig.calibration.color;
  const cv::Mat raw = testing::SyntheticScene(depth_view).Render(world_from_depth).depth;
  const cv::Mat truth = testing::SyntheticScene(color_view).Render(world_from_color).depth;

  const DepthToColorMapper mapper(rig.calibration);
  EXPECT_EQ(mapper.splat_size(), 2);  // 525 / 290 colour pixels per depth pixel
  cv::Mat mapped;
  mapper.Map(raw, 0.1, 10.0, &mapped);
  ASSERT_EQ(mapped.cols, 640);
  ASSERT_EQ(mapped.rows, 480);
  const Agreement agreement = Compare(mapped, truth, rig.calibration.depth_units_per_metre);
  EXPECT_LT(agreement.median_m, 0.005);
  // The depth camera's field of view is narrower (28.9 against 31.4 degrees to the side: ~85 % of the
  // colour image) and turned by 2 degrees; the rest of the colour image has no depth to map.
  EXPECT_GT(agreement.coverage, 0.75);

  // The same depth read as if the cameras were one (what the front end did before): metres off
  // at the boxes' edges, and whole rows and columns misplaced.
  RgbdCalibration wrong = rig.calibration;
  wrong.color_from_depth = Rigid3d::Identity();
  wrong.depth.distortion = {0, 0, 0, 0, 0};
  cv::Mat misplaced;
  DepthToColorMapper(wrong).Map(raw, 0.1, 10.0, &misplaced);
  EXPECT_GT(Compare(misplaced, truth, rig.calibration.depth_units_per_metre).median_m, 3.0 * agreement.median_m);
}

// The reverse direction (colour fused into the depth model of a two-camera rig): each depth pixel
// takes the colour that the depth camera itself would have seen there.
TEST(DepthRegistrationTest, ColourReachesTheDepthPixelsThatSeeIt) {
  const Rig rig = MakeRig();
  const Rigid3d world_from_color = RigPose();
  const Rigid3d world_from_depth = world_from_color * rig.calibration.color_from_depth;
  testing::SyntheticSceneOptions depth_view = rig.scene;
  depth_view.camera = rig.calibration.depth;
  testing::SyntheticSceneOptions color_view = rig.scene;
  color_view.camera = rig.calibration.color;
  const RgbdFrame seen_by_depth = testing::SyntheticScene(depth_view).Render(world_from_depth);
  const cv::Mat color = testing::SyntheticScene(color_view).Render(world_from_color).color;

  auto mean_difference = [&](const RgbdCalibration& calibration) {
    cv::Mat on_depth;
    DepthToColorMapper(calibration).ColorOnDepthGrid(seen_by_depth.depth, color, 0.1, 10.0, &on_depth);
    EXPECT_EQ(on_depth.size(), seen_by_depth.depth.size());
    double sum = 0.0;
    long count = 0;
    for (int v = 0; v < on_depth.rows; ++v) {
      for (int u = 0; u < on_depth.cols; ++u) {
        if (seen_by_depth.depth.at<uint16_t>(v, u) == 0) continue;
        const cv::Vec3b a = on_depth.at<cv::Vec3b>(v, u), b = seen_by_depth.color.at<cv::Vec3b>(v, u);
        sum += std::abs(a[0] - b[0]) + std::abs(a[1] - b[1]) + std::abs(a[2] - b[2]);
        ++count;
      }
    }
    return count > 0 ? sum / (3.0 * count) : 255.0;
  };
  const double right = mean_difference(rig.calibration);
  RgbdCalibration wrong = rig.calibration;
  wrong.color_from_depth = Rigid3d::Identity();
  const double identity = mean_difference(wrong);
  EXPECT_LT(right, 8.0);  // grey levels; the texture's aliasing between two samplings
  EXPECT_GT(identity, 1.5 * right);
}

TEST(DepthRegistrationTest, RangeAndSizeAreChecked) {
  const Rig rig = MakeRig();
  const DepthToColorMapper mapper(rig.calibration);
  cv::Mat mapped;
  mapper.Map(cv::Mat(240, 320, CV_16UC1, cv::Scalar(10000)), 0.1, 1.5, &mapped);  // 2 m, beyond 1.5 m
  EXPECT_EQ(cv::countNonZero(mapped), 0);
  mapper.Map(cv::Mat(240, 320, CV_16UC1, cv::Scalar(10000)), 0.1, 4.0, &mapped);
  EXPECT_GT(cv::countNonZero(mapped), 640 * 480 / 2);
  mapper.Map(cv::Mat(480, 640, CV_16UC1, cv::Scalar(10000)), 0.1, 4.0, &mapped);  // not the depth camera's size
  EXPECT_EQ(mapped.size(), cv::Size(640, 480));
  EXPECT_EQ(cv::countNonZero(mapped), 0);
}

// The real Azure Kinect frame (640x576 depth with the rational distortion beside 1280x720
// colour, 3.2 cm and 5 degrees apart): the depth pixels the colour camera sees get its colour.
TEST(DepthRegistrationTest, TheAzureKinectFrameIsColouredThroughItsFactoryCalibration) {
  const auto dataset = Dataset::Open("../shared/data/devices/azure_kinect_single_frame");
  ASSERT_TRUE(dataset.ok()) << dataset.status();
  const auto frame = dataset->LoadFrame(0);
  ASSERT_TRUE(frame.ok()) << frame.status();
  const DepthToColorMapper mapper(dataset->calibration());
  cv::Mat color_on_depth;
  mapper.ColorOnDepthGrid(frame->depth, frame->color, 0.2, 4.0, &color_on_depth);
  cv::Mat grey;
  cv::cvtColor(color_on_depth, grey, cv::COLOR_BGR2GRAY);
  const int valid = cv::countNonZero(frame->depth);
  const int coloured = cv::countNonZero(grey);
  EXPECT_GT(valid, 100000);
  // The colour camera's 90x59 degree view holds nearly all of the NFOV depth camera's 75x65.
  EXPECT_GT(coloured, 0.85 * valid) << coloured << " of " << valid;

  cv::Mat depth_in_color;
  mapper.Map(frame->depth, 0.2, 4.0, &depth_in_color);
  EXPECT_GT(cv::countNonZero(depth_in_color), 0.6 * valid);  // measured 0.91
}

}  // namespace
}  // namespace rgbd
