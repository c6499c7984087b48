#include "common/dataset/image_file.h"

#include <gtest/gtest.h>

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

namespace rgbd {
namespace {
namespace fs = std::filesystem;

class TempDir {
 public:
  TempDir() {
    path_ = fs::temp_directory_path() /
            ("rgbd_image_file_test_" + std::to_string(::getpid()) + "_" + std::to_string(counter_++));
    fs::remove_all(path_);
    fs::create_directories(path_);
  }
  ~TempDir() { fs::remove_all(path_); }
  const fs::path& path() const { return path_; }

 private:
  static inline int counter_ = 0;
  fs::path path_;
};

void PutBigEndian32(std::string* out, uint32_t v) {
  for (int shift = 24; shift >= 0; shift -= 8) out->push_back(static_cast<char>((v >> shift) & 0xFF));
}

uint32_t Crc32(const std::string& bytes) {
  uint32_t crc = 0xFFFFFFFFu;
  for (unsigned char b : bytes) {
    crc ^= b;
    for (int k = 0; k < 8; ++k) crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
  }
  return crc ^ 0xFFFFFFFFu;
}

void AppendChunk(std::string* png, const std::string& type, const std::string& body) {
  PutBigEndian32(png, static_cast<uint32_t>(body.size()));
  const std::string typed = type + body;
  png->append(typed);
  PutBigEndian32(png, Crc32(typed));
}

// A PNG whose (valid, CRC-correct) header claims width x height 8-bit RGB pixels, with a few
// bytes of image data: what libpng and OpenCV read the header of before they decode anything.
std::string PngClaiming(uint32_t width, uint32_t height) {
  std::string png("\x89PNG\r\n\x1a\n", 8);
  std::string header;
  PutBigEndian32(&header, width);
  PutBigEndian32(&header, height);
  header += std::string("\x08\x02\x00\x00\x00", 5);
  AppendChunk(&png, "IHDR", header);
  AppendChunk(&png, "IDAT", std::string("\x78\x9c\x63\x00\x00\x00\x01\x00\x01", 9));
  AppendChunk(&png, "IEND", "");
  return png;
}

std::string Encode(const std::string& ext, const cv::Mat& image, const std::vector<int>& params = {}) {
  std::vector<uchar> bytes;
  EXPECT_TRUE(cv::imencode(ext, image, bytes, params));
  return std::string(bytes.begin(), bytes.end());
}

void WriteFile(const fs::path& path, const std::string& bytes) {
  fs::create_directories(path.parent_path());
  std::ofstream(path, std::ios::binary) << bytes;
}

TEST(ImageFileTest, HeaderSizeOfPngAndJpegWithoutDecoding) {
  const cv::Mat color(48, 64, CV_8UC3, cv::Scalar(10, 20, 30));
  EXPECT_EQ(ImageHeaderSize(Encode(".png", color)), cv::Size(64, 48));
  EXPECT_EQ(ImageHeaderSize(Encode(".png", cv::Mat(480, 640, CV_16UC1, cv::Scalar(1000)))), cv::Size(640, 480));
  EXPECT_EQ(ImageHeaderSize(Encode(".jpg", color)), cv::Size(64, 48));
  EXPECT_EQ(ImageHeaderSize(Encode(".jpg", color, {cv::IMWRITE_JPEG_PROGRESSIVE, 1})), cv::Size(64, 48));
  EXPECT_EQ(ImageHeaderSize(PngClaiming(100000, 100000)), cv::Size(100000, 100000));
  // Only the start is needed.
  EXPECT_EQ(ImageHeaderSize(PngClaiming(7, 9).substr(0, 24)), cv::Size(7, 9));
  EXPECT_FALSE(ImageHeaderSize(""));
  EXPECT_FALSE(ImageHeaderSize("GIF89a...."));
  EXPECT_FALSE(ImageHeaderSize(PngClaiming(0, 10)));
  EXPECT_FALSE(ImageHeaderSize(Encode(".png", color).substr(0, 20)));
  EXPECT_FALSE(ImageHeaderSize(Encode(".jpg", color).substr(0, 30)));         // before its frame header
  EXPECT_FALSE(ImageHeaderSize(std::string("\xff\xd8\xff\xda\x00\x02", 6)));  // scan before any frame
  EXPECT_FALSE(ImageHeaderSize(std::string("\xff\xd8\xff\xe0\x00\x01", 6)));  // length below 2
}

TEST(ImageFileTest, RefusesAHugeHeaderBeforeDecoding) {
  TempDir dir;
  const fs::path huge = dir.path() / "huge.png";
  WriteFile(huge, PngClaiming(100000, 100000));
  // OpenCV itself throws on this file (past its pixel limit): the reason `rgbd upload` aborted.
  EXPECT_THROW(cv::imread(huge.string(), cv::IMREAD_COLOR), cv::Exception);
  for (int flags : {cv::IMREAD_COLOR, cv::IMREAD_ANYDEPTH}) {
    const auto image = ReadImageFile(huge.string(), flags, cv::Size(640, 480), "colour image");
    EXPECT_EQ(image.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_NE(image.status().message().find("colour image is 100000x100000, calibration expects 640x480"),
              std::string::npos)
        << image.status();
    EXPECT_NE(image.status().message().find("huge.png"), std::string::npos);
  }
  // Even where the calibration expected that size, OpenCV's exception comes back as a status.
  const auto claimed = ReadImageFile(huge.string(), cv::IMREAD_COLOR, cv::Size(100000, 100000), "colour image");
  EXPECT_EQ(claimed.status().code(), absl::StatusCode::kInvalidArgument) << claimed.status();
}

TEST(ImageFileTest, ReadsGoodImagesAndRefusesBadOnes) {
  TempDir dir;
  const cv::Mat color(480, 640, CV_8UC3, cv::Scalar(10, 20, 30));
  const cv::Mat depth(480, 640, CV_16UC1, cv::Scalar(1234));
  WriteFile(dir.path() / "c.png", Encode(".png", color));
  WriteFile(dir.path() / "c.jpg", Encode(".jpg", color));
  WriteFile(dir.path() / "d.png", Encode(".png", depth));
  const cv::Size size(640, 480);
  auto png = ReadImageFile((dir.path() / "c.png").string(), cv::IMREAD_COLOR, size, "colour image");
  ASSERT_TRUE(png.ok()) << png.status();
  EXPECT_EQ(cv::norm(*png, color, cv::NORM_INF), 0.0);
  auto jpg = ReadImageFile((dir.path() / "c.jpg").string(), cv::IMREAD_COLOR, size, "colour image");
  ASSERT_TRUE(jpg.ok()) << jpg.status();
  EXPECT_EQ(jpg->type(), CV_8UC3);
  auto d = ReadImageFile((dir.path() / "d.png").string(), cv::IMREAD_ANYDEPTH, size, "depth image");
  ASSERT_TRUE(d.ok()) << d.status();
  EXPECT_EQ(d->type(), CV_16UC1);
  EXPECT_EQ(cv::norm(*d, depth, cv::NORM_INF), 0.0);

  auto wrong = ReadImageFile((dir.path() / "c.png").string(), cv::IMREAD_COLOR, cv::Size(320, 240), "colour image");
  EXPECT_NE(wrong.status().message().find("colour image is 640x480, calibration expects 320x240"), std::string::npos)
      << wrong.status();
  EXPECT_EQ(ReadImageFile((dir.path() / "none.png").string(), cv::IMREAD_COLOR, size, "colour image").status().code(),
            absl::StatusCode::kNotFound);
  EXPECT_EQ(ReadImageFile(dir.path().string(), cv::IMREAD_COLOR, size, "colour image").status().code(),
            absl::StatusCode::kInvalidArgument);
  // A right header over damaged data: decoded by nobody, refused with a status.
  WriteFile(dir.path() / "damaged.png", PngClaiming(640, 480));
  auto damaged = ReadImageFile((dir.path() / "damaged.png").string(), cv::IMREAD_COLOR, size, "colour image");
  EXPECT_EQ(damaged.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(damaged.status().message().find("cannot decode image"), std::string::npos) << damaged.status();
  WriteFile(dir.path() / "text.png", "not an image at all");
  EXPECT_EQ(ReadImageFile((dir.path() / "text.png").string(), cv::IMREAD_COLOR, size, "colour image").status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(ImageFileTest, CheckImageHeadersFindsTheBadFrameOfADataset) {
  TempDir dir;
  std::ofstream(dir.path() / "rgb.txt") << "1.00 rgb/1.png\n2.00 rgb/2.png\n3.00 rgb/3.png\n";
  std::ofstream(dir.path() / "depth.txt") << "1.00 depth/1.png\n2.00 depth/2.png\n3.00 depth/3.png\n";
  const std::string color = Encode(".png", cv::Mat(480, 640, CV_8UC3, cv::Scalar(10, 20, 30)));
  const std::string depth = Encode(".png", cv::Mat(480, 640, CV_16UC1, cv::Scalar(1000)));
  for (int i = 1; i <= 3; ++i) {
    WriteFile(dir.path() / "rgb" / (std::to_string(i) + ".png"), color);
    WriteFile(dir.path() / "depth" / (std::to_string(i) + ".png"), depth);
  }
  auto dataset = Dataset::Open(dir.path().string());
  ASSERT_TRUE(dataset.ok()) << dataset.status();
  EXPECT_TRUE(CheckImageHeaders(*dataset).ok());
  WriteFile(dir.path() / "rgb" / "2.png", PngClaiming(100000, 100000));
  const absl::Status bad = CheckImageHeaders(*dataset);
  EXPECT_EQ(bad.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(bad.message().find("rgb/2.png"), std::string::npos) << bad;
  // LoadFrame reads it the same way.
  EXPECT_TRUE(dataset->LoadFrame(0).ok());
  const auto frame = dataset->LoadFrame(1);
  EXPECT_EQ(frame.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(frame.status().message().find("100000x100000"), std::string::npos) << frame.status();
  fs::remove(dir.path() / "depth" / "3.png");
  WriteFile(dir.path() / "rgb" / "2.png", color);
  EXPECT_EQ(CheckImageHeaders(*dataset).code(), absl::StatusCode::kNotFound);
}

}  // namespace
}  // namespace rgbd
