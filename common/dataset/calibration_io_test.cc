#include "common/dataset/calibration_io.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "common/dataset/dataset.h"

namespace rgbd {
namespace {
namespace fs = std::filesystem;

RgbdCalibration Example() {
  RgbdCalibration calibration;
  calibration.color.fx = 517.3;
  calibration.color.distortion = {0.26, -0.95, -0.005, 0.002, 1.16};
  calibration.depth.fx = 580.0;
  // OpenCV's rational model, as the Azure Kinect's factory calibration gives it.
  calibration.depth.distortion = {0.55, -0.02, 2e-5, -7e-5, -0.0027, 0.89, 0.086, -0.014};
  calibration.depth.width = 320;
  calibration.depth.height = 240;
  calibration.color_from_depth =
      MakeRigid3d(Eigen::Quaterniond(Eigen::AngleAxisd(0.01, Eigen::Vector3d::UnitY())), {0.025, 0.001, -0.002});
  calibration.depth_units_per_metre = 1000.0;
  calibration.depth_registered_to_color = false;
  calibration.depth_to_color_affine = {1.01, 0.0, 2.0, 0.0, 0.99, -3.0};
  return calibration;
}

TEST(CalibrationIoTest, RoundTripsYamlAndJson) {
  for (const char* extension : {".yaml", ".json"}) {
    const fs::path path = fs::temp_directory_path() / (std::string("rgbd_calibration_test") + extension);
    // With extra keys, as `rgbd calibrate` writes them (wrapped flow sequences in OpenCV's YAML).
    const std::vector<CalibrationExtraKey> extra = {
        {"color_std", {0.7, 0.71, 0.95, 0.94, 0.012, 0.094, 2e-4, 2.6e-4, 0.2}}, {"stereo_rms_px", {0.44}}};
    ASSERT_TRUE(WriteCalibration(path.string(), Example(), extra).ok());
    const auto read = ReadCalibration(path.string());
    ASSERT_TRUE(read.ok()) << read.status();
    EXPECT_DOUBLE_EQ(read->color.fx, 517.3);
    EXPECT_DOUBLE_EQ(read->color.distortion[4], 1.16);
    EXPECT_EQ(read->depth.width, 320);
    EXPECT_EQ(read->depth.distortion, Example().depth.distortion);
    EXPECT_TRUE(read->color_from_depth.isApprox(Example().color_from_depth, 1e-12));
    EXPECT_DOUBLE_EQ(read->depth_units_per_metre, 1000.0);
    EXPECT_FALSE(read->depth_registered_to_color);
    EXPECT_DOUBLE_EQ(read->depth_to_color_affine[5], -3.0);
    fs::remove(path);
  }
}

TEST(CalibrationIoTest, ErrorsNameTheProblem) {
  EXPECT_EQ(ReadCalibration("/nonexistent.yaml").status().code(), absl::StatusCode::kNotFound);
  const fs::path path = fs::temp_directory_path() / "rgbd_calibration_bad.yaml";
  std::ofstream(path) << "%YAML:1.0\n---\ndepth_units_per_metre: 5000\n";
  const auto read = ReadCalibration(path.string());
  EXPECT_EQ(read.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(read.status().message().find("color"), std::string::npos);
  fs::remove(path);
}

// The inputs the calibration fuzzer (server/fuzz) found crashing or hanging the reader when it was
// cv::FileStorage (malformed nodes on which OpenCV's accessors throw, two inputs on which its YAML
// parser never returns). They must come back as an error status, at once.
TEST(CalibrationIoTest, FuzzerFindingsAreErrorsNotCrashes) {
  const std::filesystem::path findings = "server/fuzz/findings/calibration";
  ASSERT_TRUE(std::filesystem::exists(findings)) << "run from the repository root";
  int files = 0;
  for (const auto& entry : std::filesystem::directory_iterator(findings)) {
    const absl::StatusOr<RgbdCalibration> calibration = ReadCalibration(entry.path().string());
    EXPECT_FALSE(calibration.ok()) << entry.path();
    EXPECT_EQ(calibration.status().code(), absl::StatusCode::kInvalidArgument) << entry.path();
    ++files;
  }
  EXPECT_GE(files, 6);
}

TEST(CalibrationIoTest, CalibrationFileOverridesDatasetDefaults) {
  const fs::path path = fs::temp_directory_path() / "rgbd_calibration_override.yaml";
  RgbdCalibration calibration = Example();
  calibration.depth = calibration.color;
  calibration.depth_units_per_metre = 5000.0;
  ASSERT_TRUE(WriteCalibration(path.string(), calibration).ok());
  DatasetOptions options;
  options.calibration_file = path.string();
  const auto dataset = Dataset::Open("../shared/data/tum/rgbd_dataset_freiburg1_rpy", options);
  ASSERT_TRUE(dataset.ok()) << dataset.status();
  EXPECT_EQ(dataset->calibration_source(), "file");
  EXPECT_DOUBLE_EQ(dataset->calibration().color.distortion[0], 0.26);
  fs::remove(path);
}

}  // namespace
}  // namespace rgbd
