#include "worker/features/sift.h"

#include <gtest/gtest.h>

#include "tests/testing/synthetic_scene.h"

namespace rgbd {
namespace {

TEST(SiftTest, DetectsManyFeaturesOnATexturedRoomAndUndistortsThem) {
  testing::SyntheticSceneOptions scene_options;
  const testing::SyntheticScene scene(scene_options);
  const RgbdFrame frame = scene.Render(testing::CircularTrajectory(1)[0]);
  PinholeCamera camera = scene.calibration().color;
  absl::StatusOr<FrameFeatures> features = ExtractSiftFeatures(frame.color, camera);
  ASSERT_TRUE(features.ok()) << features.status();
  EXPECT_GT(features->size(), 300);
  EXPECT_EQ(features->descriptors.rows, features->size());
  EXPECT_EQ(features->descriptors.cols, 128);
  EXPECT_EQ(features->descriptors.type(), CV_32F);
  // No distortion: the undistorted position is the raw one.
  for (int k = 0; k < features->size(); ++k) {
    EXPECT_LT((features->raw_pixels[k] - features->undistorted_pixels[k]).norm(), 1e-6);
  }
  // With distortion the undistorted position re-distorts to the raw one.
  camera.distortion = {0.2624, -0.9531, -0.0054, 0.0026, 1.1633};  // TUM fr1 colour camera
  absl::StatusOr<FrameFeatures> distorted = ExtractSiftFeatures(frame.color, camera);
  ASSERT_TRUE(distorted.ok());
  const PinholeCamera ideal = camera.WithoutDistortion();
  double max_error = 0, max_shift = 0;
  for (int k = 0; k < distorted->size(); ++k) {
    const Eigen::Vector3d ray = ideal.Unproject(distorted->undistorted_pixels[k], 1.0);
    max_error = std::max(max_error, (camera.Project(ray) - distorted->raw_pixels[k]).norm());
    max_shift = std::max(max_shift, (distorted->raw_pixels[k] - distorted->undistorted_pixels[k]).norm());
  }
  EXPECT_LT(max_error, 1e-3);
  EXPECT_GT(max_shift, 1.0);  // the correction did something
}

TEST(SiftTest, RejectsBadImagesAndOptions) {
  const PinholeCamera camera;
  EXPECT_FALSE(ExtractSiftFeatures(cv::Mat(), camera).ok());
  EXPECT_FALSE(ExtractSiftFeatures(cv::Mat(100, 100, CV_8UC1, cv::Scalar(0)), camera).ok());
  SiftOptions options;
  options.contrast_threshold = -1;
  EXPECT_FALSE(ExtractSiftFeatures(cv::Mat(480, 640, CV_8UC1, cv::Scalar(0)), camera, options).ok());
  // A blank image is valid and has no features.
  absl::StatusOr<FrameFeatures> blank = ExtractSiftFeatures(cv::Mat(480, 640, CV_8UC1, cv::Scalar(90)), camera);
  ASSERT_TRUE(blank.ok());
  EXPECT_EQ(blank->size(), 0);
}

}  // namespace
}  // namespace rgbd
