#include "worker/features/sift.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <opencv2/core.hpp>
#include <vector>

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

// Key points at known positions: bright Gaussian blobs centred off the pixel grid, whose DoG
// extremum is the blob's centre. Pixel centres are at integer coordinates (common/geometry/camera.h).
// Reports each ExtractSiftFeatures key point's median distance to its blob's centre.
double MedianBlobError(const SiftOptions& options, int* found) {
  cv::Mat image(480, 640, CV_8UC1, cv::Scalar(20));
  std::vector<cv::Point2d> centres;
  for (int y = 40; y < 440; y += 50)
    for (int x = 40; x < 600; x += 50) centres.emplace_back(x + 0.3 + 0.1 * (x % 3), y + 0.7 - 0.2 * (y % 2));
  for (int y = 0; y < image.rows; ++y)
    for (int x = 0; x < image.cols; ++x) {
      double v = 20;
      for (const cv::Point2d& c : centres) {
        const double d2 = (x - c.x) * (x - c.x) + (y - c.y) * (y - c.y);
        if (d2 < 400) v += 200 * std::exp(-d2 / (2 * 4.0 * 4.0));
      }
      image.at<uint8_t>(y, x) = cv::saturate_cast<uint8_t>(v);
    }
  PinholeCamera camera;
  camera.width = image.cols;
  camera.height = image.rows;
  absl::StatusOr<FrameFeatures> features = ExtractSiftFeatures(image, camera, options);
  EXPECT_TRUE(features.ok());
  std::vector<double> errors;
  for (const Eigen::Vector2d& p : features->raw_pixels) {
    double best = 1e9;
    for (const cv::Point2d& c : centres) best = std::min(best, std::hypot(p.x() - c.x, p.y() - c.y));
    if (best < 3.0) errors.push_back(best);  // the blob's own extremum, not a ring around it
  }
  *found = static_cast<int>(errors.size());
  if (errors.empty()) return 1e9;
  std::nth_element(errors.begin(), errors.begin() + errors.size() / 2, errors.end());
  return errors[errors.size() / 2];
}

TEST(SiftTest, KeyPointsLieWhereTheBlobsAre) {
  SiftOptions doubled, native;
  native.first_octave = 0;
  int found_doubled = 0, found_native = 0;
  const double doubled_error = MedianBlobError(doubled, &found_doubled);
  const double native_error = MedianBlobError(native, &found_native);
  std::printf("median error: first octave -1 %.3f px (%d), 0 %.3f px (%d)\n", doubled_error, found_doubled,
              native_error, found_native);
  EXPECT_GE(found_native, 80);
  EXPECT_LT(native_error, 0.15);
  EXPECT_LT(doubled_error, 0.15);
}

TEST(SiftTest, RejectsBadImagesAndOptions) {
  const PinholeCamera camera;
  EXPECT_FALSE(ExtractSiftFeatures(cv::Mat(), camera).ok());
  EXPECT_FALSE(ExtractSiftFeatures(cv::Mat(100, 100, CV_8UC1, cv::Scalar(0)), camera).ok());
  SiftOptions options;
  options.contrast_threshold = -1;
  EXPECT_FALSE(ExtractSiftFeatures(cv::Mat(480, 640, CV_8UC1, cv::Scalar(0)), camera, options).ok());
  options = SiftOptions{};
  options.first_octave = 1;
  EXPECT_FALSE(ExtractSiftFeatures(cv::Mat(480, 640, CV_8UC1, cv::Scalar(0)), camera, options).ok());
  // A blank image is valid and has no features.
  absl::StatusOr<FrameFeatures> blank = ExtractSiftFeatures(cv::Mat(480, 640, CV_8UC1, cv::Scalar(90)), camera);
  ASSERT_TRUE(blank.ok());
  EXPECT_EQ(blank->size(), 0);
}

}  // namespace
}  // namespace rgbd
