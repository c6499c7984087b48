// The calibration file `rgbd calibrate` writes is what ReadCalibration (common/dataset) reads.
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "common/dataset/calibration_io.h"
#include "worker/calibration/affine_correction.h"
#include "worker/calibration/camera_calibration.h"
#include "worker/calibration/checkerboard.h"

namespace rgbd::calibration {
namespace {

std::string DataDir() {
  const char* source = std::getenv("RGBD_SOURCE_DIR");
  return std::string(source ? source : ".") + "/../shared/data/calibration/opencv_stereo_chessboard_9x6/";
}

std::vector<std::string> Paths(const std::string& side) {
  std::vector<std::string> paths;
  for (int i = 1; i <= 14; ++i) {
    if (i == 10) continue;
    char name[32];
    std::snprintf(name, sizeof(name), "%s%02d.jpg", side.c_str(), i);
    paths.push_back(DataDir() + name);
  }
  return paths;
}

TEST(CalibrationFile, StereoResultRoundTripsThroughReadCalibration) {
  BoardGeometry board;
  board.square_size = 0.025;
  const auto left = DetectCornersInImages(Paths("left"), board);
  const auto right = DetectCornersInImages(Paths("right"), board);
  ASSERT_TRUE(left.ok()) << left.status();
  ASSERT_TRUE(right.ok()) << right.status();
  EXPECT_EQ(left->width, 640);
  EXPECT_EQ(left->height, 480);
  const auto result =
      CalibrateStereo(board, left->views, left->width, left->height, right->views, right->width, right->height);
  ASSERT_TRUE(result.ok()) << result.status();

  RgbdCalibration written;
  written.color = result->first.camera;
  written.depth = result->second.camera;
  written.color_from_depth = result->first_from_second;
  written.depth_registered_to_color = false;
  const std::vector<CalibrationExtraKey> extra = {
      {"color_rms_px", {result->first.rms_px}},
      {"color_std", {result->first.std_dev.begin(), result->first.std_dev.end()}},
      {"color_from_depth_std", {result->relative_pose_std_dev.begin(), result->relative_pose_std_dev.end()}}};
  const std::filesystem::path folder = std::filesystem::temp_directory_path() / "rgbd_calibration_file_test";
  std::filesystem::create_directories(folder);
  for (const std::string name : {"calibration.yaml", "calibration.json"}) {
    const std::string path = (folder / name).string();
    ASSERT_TRUE(WriteCalibration(path, written, extra).ok()) << path;
    const auto read = ReadCalibration(path);
    ASSERT_TRUE(read.ok()) << read.status();
    EXPECT_NEAR(read->color.fx, written.color.fx, 1e-9);
    EXPECT_NEAR(read->depth.cy, written.depth.cy, 1e-9);
    EXPECT_NEAR(read->depth.distortion[4], written.depth.distortion[4], 1e-12);
    EXPECT_EQ(read->color.width, 640);
    EXPECT_FALSE(read->depth_registered_to_color);
    EXPECT_LT((read->color_from_depth.matrix() - written.color_from_depth.matrix()).norm(), 1e-9);
    // The extra keys are there for whoever wants them.
    cv::FileStorage fs(path, cv::FileStorage::READ);
    std::vector<double> std_dev;
    fs["color_std"] >> std_dev;
    ASSERT_EQ(std_dev.size(), 9u);
    EXPECT_NEAR(std_dev[0], result->first.std_dev[0], 1e-12);
  }
  EXPECT_FALSE(WriteCalibration((folder / "bad.yaml").string(), written, {{"color", {1.0}}}).ok());
  EXPECT_FALSE(WriteCalibration((folder / "bad.yaml").string(), written, {{"not a name", {1.0}}}).ok());
  std::filesystem::remove_all(folder);
}

}  // namespace
}  // namespace rgbd::calibration
