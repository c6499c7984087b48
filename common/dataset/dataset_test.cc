#include "common/dataset/dataset.h"

#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "common/dataset/associate.h"

namespace rgbd {
namespace {
namespace fs = std::filesystem;

const char* kSample = "../shared/data/tum/rgbd_dataset_freiburg1_rpy";

class TempDir {
 public:
  TempDir() {
    path_ = fs::temp_directory_path() / ("rgbd_dataset_test_" + std::to_string(::getpid()) + "_" + std::to_string(counter_++));
    fs::remove_all(path_);
    fs::create_directories(path_);
  }
  ~TempDir() { fs::remove_all(path_); }
  const fs::path& path() const { return path_; }

 private:
  static inline int counter_ = 0;
  fs::path path_;
};

void WriteImages(const fs::path& color, const fs::path& depth, int width = 640, int height = 480, int depth_type = CV_16UC1) {
  fs::create_directories(color.parent_path());
  fs::create_directories(depth.parent_path());
  cv::imwrite(color.string(), cv::Mat(height, width, CV_8UC3, cv::Scalar(10, 20, 30)));
  cv::imwrite(depth.string(), cv::Mat(height, width, depth_type, cv::Scalar(1000)));
}

TEST(AssociateTest, GreedyUniqueWithinWindow) {
  const auto matches = AssociateTimestamps({0.0, 0.033, 0.066, 1.0}, {0.01, 0.03, 0.2, 1.05}, 0.02);
  ASSERT_EQ(matches.size(), 2u);
  EXPECT_EQ(matches[0].first, 0u);
  EXPECT_EQ(matches[0].second, 0u);
  EXPECT_EQ(matches[1].first, 1u);
  EXPECT_EQ(matches[1].second, 1u);
}

TEST(DatasetTest, OpensTheTumSampleWithFreiburg1Defaults) {
  const auto dataset = Dataset::Open(kSample);
  ASSERT_TRUE(dataset.ok()) << dataset.status();
  EXPECT_EQ(dataset->format(), DatasetFormat::kTum);
  EXPECT_GE(dataset->size(), 195u);
  EXPECT_LE(dataset->size(), 200u);
  EXPECT_EQ(dataset->calibration_source(), "published");
  EXPECT_EQ(dataset->calibration().source, "published");
  EXPECT_NE(dataset->calibration().source_detail.find("Freiburg 1"), std::string::npos);
  EXPECT_DOUBLE_EQ(dataset->calibration().color.fx, 517.3);
  EXPECT_DOUBLE_EQ(dataset->calibration().color.distortion[0], 0.2624);
  EXPECT_DOUBLE_EQ(dataset->calibration().depth_units_per_metre, 5000.0);
  EXPECT_FALSE(dataset->ground_truth().empty());
  for (const FrameRecord& record : dataset->records()) {
    EXPECT_LE(std::abs(record.color_timestamp - record.depth_timestamp), 0.02);
  }
  const auto frame = dataset->LoadFrame(0);
  ASSERT_TRUE(frame.ok()) << frame.status();
  EXPECT_EQ(frame->color.type(), CV_8UC3);
  EXPECT_EQ(frame->depth.type(), CV_16UC1);
  EXPECT_EQ(frame->depth.cols, 640);
  EXPECT_GT(cv::countNonZero(frame->depth), 100000);
}

TEST(DatasetTest, EveryAndMaxFrames) {
  const auto all = Dataset::Open(kSample);
  ASSERT_TRUE(all.ok());
  DatasetOptions options;
  options.every = 3;
  options.max_frames = 10;
  const auto some = Dataset::Open(kSample, options);
  ASSERT_TRUE(some.ok());
  ASSERT_EQ(some->size(), 10u);
  EXPECT_EQ(some->records()[1].color_path, all->records()[3].color_path);
  EXPECT_EQ(some->records()[9].color_path, all->records()[27].color_path);
}

TEST(DatasetTest, BadOptionsAndMissingFolder) {
  DatasetOptions options;
  options.every = 0;
  EXPECT_EQ(Dataset::Open(kSample, options).status().code(), absl::StatusCode::kInvalidArgument);
  const auto missing = Dataset::Open("/nonexistent/folder");
  EXPECT_EQ(missing.status().code(), absl::StatusCode::kNotFound);
  EXPECT_NE(missing.status().message().find("/nonexistent/folder"), std::string::npos);
}

TEST(DatasetTest, UnknownLayoutAndEmptySequence) {
  TempDir dir;
  EXPECT_EQ(Dataset::Open(dir.path().string()).status().code(), absl::StatusCode::kInvalidArgument);
  std::ofstream(dir.path() / "rgb.txt") << "# nothing\n";
  std::ofstream(dir.path() / "depth.txt") << "# nothing\n";
  const auto empty = Dataset::Open(dir.path().string());
  EXPECT_FALSE(empty.ok());
  EXPECT_NE(empty.status().message().find("no frames"), std::string::npos);
}

TEST(DatasetTest, TumErrorsNameTheFile) {
  TempDir dir;
  std::ofstream(dir.path() / "rgb.txt") << "1.00 rgb/1.png\n2.00 rgb/2.png\n3.00 rgb/3.png\n";
  std::ofstream(dir.path() / "depth.txt") << "1.01 depth/1.png\n2.01 depth/2.png\n3.01 depth/3.png\n";
  WriteImages(dir.path() / "rgb/1.png", dir.path() / "depth/1.png");
  WriteImages(dir.path() / "rgb/2.png", dir.path() / "depth/2.png", 320, 240);
  WriteImages(dir.path() / "rgb/3.png", dir.path() / "depth/3.png", 640, 480, CV_8UC1);
  const auto dataset = Dataset::Open(dir.path().string());
  ASSERT_TRUE(dataset.ok()) << dataset.status();
  ASSERT_EQ(dataset->size(), 3u);
  EXPECT_TRUE(dataset->LoadFrame(0).ok());
  const auto wrong_size = dataset->LoadFrame(1);
  EXPECT_EQ(wrong_size.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(wrong_size.status().message().find("rgb/2.png"), std::string::npos);
  const auto not_16_bit = dataset->LoadFrame(2);
  EXPECT_NE(not_16_bit.status().message().find("16-bit"), std::string::npos);
  EXPECT_NE(not_16_bit.status().message().find("depth/3.png"), std::string::npos);
  fs::remove(dir.path() / "rgb/1.png");
  const auto missing = dataset->LoadFrame(0);
  EXPECT_EQ(missing.status().code(), absl::StatusCode::kNotFound);
  EXPECT_NE(missing.status().message().find("rgb/1.png"), std::string::npos);
  EXPECT_EQ(dataset->LoadFrame(3).status().code(), absl::StatusCode::kOutOfRange);
}

// A file name past NAME_MAX makes the filesystem report ENAMETOOLONG; the reader treats it as a
// missing image instead of throwing (server/fuzz/dataset_lists_fuzzer aborted on it).
TEST(DatasetTest, OverlongFileNameIsAMissingImage) {
  TempDir dir;
  const std::string name(300, 'a');
  std::ofstream(dir.path() / "rgb.txt") << "1.00 " << name << "\n";
  std::ofstream(dir.path() / "depth.txt") << "1.00 " << name << "/depth.png\n";
  const auto dataset = Dataset::Open(dir.path().string());
  ASSERT_TRUE(dataset.ok()) << dataset.status();
  const auto frame = dataset->LoadFrame(0);
  EXPECT_EQ(frame.status().code(), absl::StatusCode::kNotFound);
  EXPECT_NE(frame.status().message().find(name), std::string::npos);
}

TEST(DatasetTest, MalformedIndexLine) {
  TempDir dir;
  std::ofstream(dir.path() / "rgb.txt") << "1.00 rgb/1.png\nbroken\n";
  std::ofstream(dir.path() / "depth.txt") << "1.00 depth/1.png\n";
  const auto dataset = Dataset::Open(dir.path().string());
  EXPECT_FALSE(dataset.ok());
  EXPECT_NE(dataset.status().message().find("rgb.txt:2"), std::string::npos);
}

TEST(DatasetTest, RedwoodLayoutWithFpsTimestampsAndMillimetres) {
  TempDir dir;
  for (int i = 0; i < 4; ++i) {
    char name[32];
    std::snprintf(name, sizeof(name), "%05d", i);
    WriteImages(dir.path() / "color" / (std::string(name) + ".jpg"), dir.path() / "depth" / (std::string(name) + ".png"));
  }
  DatasetOptions options;
  options.fps = 10;
  const auto dataset = Dataset::Open(dir.path().string(), options);
  ASSERT_TRUE(dataset.ok()) << dataset.status();
  EXPECT_EQ(dataset->format(), DatasetFormat::kRedwood);
  ASSERT_EQ(dataset->size(), 4u);
  EXPECT_DOUBLE_EQ(dataset->records()[3].color_timestamp, 0.3);
  EXPECT_DOUBLE_EQ(dataset->calibration().depth_units_per_metre, 1000.0);
  // No intrinsics anywhere: generic defaults, said so, with the frame rate assumed.
  EXPECT_EQ(dataset->calibration_source(), "fallback");
  EXPECT_NE(dataset->calibration().source_detail.find("--calibration"), std::string::npos);
  EXPECT_NE(dataset->calibration().source_detail.find("i / 10 s"), std::string::npos);
  EXPECT_TRUE(dataset->LoadFrame(3).ok());
}

TEST(DatasetTest, SevenScenesLayoutWithPosesAndIntrinsics) {
  TempDir dir;
  for (int i = 0; i < 3; ++i) {
    char stem[32];
    std::snprintf(stem, sizeof(stem), "frame-%06d", i);
    WriteImages(dir.path() / (std::string(stem) + ".color.png"), dir.path() / (std::string(stem) + ".depth.png"));
    std::ofstream(dir.path() / (std::string(stem) + ".pose.txt"))
        << "1 0 0 " << i << "\n0 1 0 0\n0 0 1 0\n0 0 0 1\n";
  }
  std::ofstream(dir.path() / "camera-intrinsics.txt") << "580 0 321\n0 581 241\n0 0 1\n";
  const auto dataset = Dataset::Open(dir.path().string());
  ASSERT_TRUE(dataset.ok()) << dataset.status();
  EXPECT_EQ(dataset->format(), DatasetFormat::kSevenScenes);
  EXPECT_EQ(dataset->calibration_source(), "dataset");
  EXPECT_DOUBLE_EQ(dataset->calibration().color.fy, 581.0);
  ASSERT_EQ(dataset->ground_truth().size(), 3u);
  EXPECT_DOUBLE_EQ(dataset->ground_truth()[2].world_from_camera.translation().x(), 2.0);
  // 65535 marks invalid depth in 7-Scenes.
  cv::imwrite((dir.path() / "frame-000000.depth.png").string(), cv::Mat(480, 640, CV_16UC1, cv::Scalar(65535)));
  const auto frame = dataset->LoadFrame(0);
  ASSERT_TRUE(frame.ok());
  EXPECT_EQ(cv::countNonZero(frame->depth), 0);
}

// A two-camera rig beside a TUM index (ScanNet's and Azure Kinect exports' files): both cameras
// with their own size and rational distortion, the extrinsic, millimetre depth, not registered.
TEST(DatasetTest, TumLayoutWithRigIntrinsicsFiles) {
  TempDir dir;
  WriteImages(dir.path() / "color/0.png", dir.path() / "depth/0.png", 640, 576);
  cv::imwrite((dir.path() / "color/0.png").string(), cv::Mat(720, 1280, CV_8UC3, cv::Scalar(1, 2, 3)));
  std::ofstream(dir.path() / "rgb.txt") << "# colour\n0.1 color/0.png\n";
  std::ofstream(dir.path() / "depth.txt") << "# depth\n0.1 depth/0.png\n";
  std::ofstream(dir.path() / "intrinsic_color.txt")
      << "# K\n611.8 0 639.3\n0 611.9 365.9\n0 0 1\n# distortion\n0.33 -2.49 -1.6e-4 -1.3e-4 1.45 0.21 -2.30 1.38\n";
  std::ofstream(dir.path() / "intrinsic_depth.txt") << "504.6 0 332.8\n0 504.7 348.8\n0 0 1\n";
  std::ofstream(dir.path() / "extrinsic_depth_to_color.txt")
      << "# x_color = R x_depth + t\n1 0 0 -0.032\n0 1 0 -0.002\n0 0 1 0.004\n0 0 0 1\n";
  const auto dataset = Dataset::Open(dir.path().string());
  ASSERT_TRUE(dataset.ok()) << dataset.status();
  const RgbdCalibration& rig = dataset->calibration();
  EXPECT_EQ(dataset->calibration_source(), "dataset");
  EXPECT_FALSE(rig.depth_registered_to_color);
  EXPECT_DOUBLE_EQ(rig.depth_units_per_metre, 1000.0);
  EXPECT_EQ(rig.color.width, 1280);
  EXPECT_EQ(rig.color.height, 720);
  EXPECT_EQ(rig.depth.width, 640);
  EXPECT_EQ(rig.depth.height, 576);
  EXPECT_DOUBLE_EQ(rig.color.cy, 365.9);
  EXPECT_DOUBLE_EQ(rig.color.distortion[7], 1.38);
  EXPECT_FALSE(rig.depth.HasDistortion());
  EXPECT_DOUBLE_EQ(rig.color_from_depth.translation().x(), -0.032);
  ASSERT_TRUE(dataset->LoadFrame(0).ok());

  // A malformed extrinsic is not half-read: the layout's defaults apply and say so.
  std::ofstream(dir.path() / "extrinsic_depth_to_color.txt") << "1 0 0 -0.032\n0 1 x 0\n";
  const auto fallback = Dataset::Open(dir.path().string());
  ASSERT_TRUE(fallback.ok()) << fallback.status();
  EXPECT_NE(fallback->calibration_source(), "dataset");
}

// Stray Scanner's export (a phone: 16-bit millimetre depth at a fraction of the colour's size,
// ARKit confidence 0/1/2, the colour camera's K, odometry.csv's timestamps); the colour extracted
// from rgb.mp4 into rgb/.
TEST(DatasetTest, StrayScannerLayout) {
  TempDir dir;
  const fs::path root = dir.path();
  fs::create_directories(root / "depth");
  fs::create_directories(root / "confidence");
  std::ofstream(root / "camera_matrix.csv") << "250.0,0.0,159.5\n0.0,250.0,119.5\n0.0,0.0,1.0\n";
  std::ofstream(root / "odometry.csv") << "timestamp, frame, x, y, z, qx, qy, qz, qw\n"
                                       << "10.50, 0, 0, 0, 0, 0, 0, 0, 1\n"
                                       << "10.55, 1, 0.01, 0, 0, 0, 0, 0, 1\n";
  for (const char* stem : {"000000", "000001"}) {
    cv::imwrite((root / "depth" / (std::string(stem) + ".png")).string(), cv::Mat(48, 64, CV_16UC1, cv::Scalar(1500)));
    cv::Mat confidence(48, 64, CV_8UC1, cv::Scalar(2));
    confidence(cv::Rect(0, 0, 16, 48)).setTo(0);  // low confidence: the left quarter
    confidence(cv::Rect(16, 0, 16, 48)).setTo(1);
    cv::imwrite((root / "confidence" / (std::string(stem) + ".png")).string(), confidence);
  }
  std::ofstream(root / "rgb.mp4") << "not decoded";
  const auto without_frames = Dataset::Open(root.string());
  ASSERT_FALSE(without_frames.ok());
  EXPECT_NE(without_frames.status().message().find("ffmpeg"), std::string::npos) << without_frames.status();

  for (const char* stem : {"000000", "000001"}) {
    fs::create_directories(root / "rgb");
    cv::imwrite((root / "rgb" / (std::string(stem) + ".jpg")).string(),
                cv::Mat(240, 320, CV_8UC3, cv::Scalar(40, 80, 120)));
  }
  const auto dataset = Dataset::Open(root.string());
  ASSERT_TRUE(dataset.ok()) << dataset.status();
  EXPECT_EQ(dataset->format(), DatasetFormat::kStray);
  ASSERT_EQ(dataset->size(), 2u);
  EXPECT_DOUBLE_EQ(dataset->records()[1].color_timestamp, 10.55);
  const RgbdCalibration& calibration = dataset->calibration();
  EXPECT_EQ(calibration.source, "dataset");
  EXPECT_FALSE(calibration.depth_registered_to_color);
  EXPECT_EQ(calibration.color.width, 320);
  EXPECT_DOUBLE_EQ(calibration.color.fx, 250.0);
  EXPECT_EQ(calibration.depth.width, 64);
  EXPECT_EQ(calibration.depth.height, 48);
  EXPECT_DOUBLE_EQ(calibration.depth.fx, 50.0);
  EXPECT_DOUBLE_EQ(calibration.depth.cx, 31.5);  // (159.5 + 0.5) * 0.2 - 0.5: the same pixel centres
  EXPECT_DOUBLE_EQ(calibration.depth_units_per_metre, 1000.0);
  EXPECT_TRUE(calibration.color_from_depth.isApprox(Rigid3d::Identity()));

  const auto frame = dataset->LoadFrame(1);
  ASSERT_TRUE(frame.ok()) << frame.status();
  EXPECT_EQ(frame->color.size(), cv::Size(320, 240));
  EXPECT_EQ(frame->depth.at<uint16_t>(10, 5), 0);      // confidence 0: dropped
  EXPECT_EQ(frame->depth.at<uint16_t>(10, 20), 1500);  // confidence 1 (the default keeps medium)
  EXPECT_EQ(frame->depth.at<uint16_t>(10, 40), 1500);
  DatasetOptions high_only;
  high_only.min_confidence = 2;
  const auto strict = Dataset::Open(root.string(), high_only);
  ASSERT_TRUE(strict.ok()) << strict.status();
  const auto strict_frame = strict->LoadFrame(0);
  ASSERT_TRUE(strict_frame.ok()) << strict_frame.status();
  EXPECT_EQ(strict_frame->depth.at<uint16_t>(10, 20), 0);
  EXPECT_EQ(strict_frame->depth.at<uint16_t>(10, 40), 1500);

  // A depth frame that odometry.csv does not stamp fails loudly.
  cv::imwrite((root / "depth" / "000002.png").string(), cv::Mat(48, 64, CV_16UC1, cv::Scalar(1500)));
  const auto unstamped = Dataset::Open(root.string());
  ASSERT_FALSE(unstamped.ok());
  EXPECT_NE(unstamped.status().message().find("000002"), std::string::npos) << unstamped.status();
}

TEST(DatasetTest, FormatNames) {
  EXPECT_EQ(*ParseDatasetFormat("7scenes"), DatasetFormat::kSevenScenes);
  EXPECT_EQ(*ParseDatasetFormat("stray"), DatasetFormat::kStray);
  EXPECT_EQ(DatasetFormatName(DatasetFormat::kStray), "stray");
  EXPECT_EQ(DatasetFormatName(DatasetFormat::kRedwood), "redwood");
  EXPECT_FALSE(ParseDatasetFormat("colmap").ok());
  EXPECT_TRUE(TumDefaultCalibration("rgbd_dataset_freiburg3_long_office").has_value());
  // Freiburg 2's depth is read with ORB-SLAM2's published factor, the others with the benchmark's.
  EXPECT_DOUBLE_EQ(TumDefaultCalibration("rgbd_dataset_freiburg2_desk")->depth_units_per_metre, 5208.0);
  EXPECT_DOUBLE_EQ(TumDefaultCalibration("rgbd_dataset_freiburg1_rpy")->depth_units_per_metre, 5000.0);
  EXPECT_EQ(TumDefaultCalibration("rgbd_dataset_freiburg2_desk")->source, "published");
  EXPECT_FALSE(TumDefaultCalibration("my_scan").has_value());
}

}  // namespace
}  // namespace rgbd
