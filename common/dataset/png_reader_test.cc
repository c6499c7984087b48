#include "common/dataset/png_reader.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <random>
#include <string>
#include <vector>

namespace rgbd {
namespace {

namespace fs = std::filesystem;

std::string Encode(const cv::Mat& image, int compression = 3) {
  std::vector<unsigned char> bytes;
  EXPECT_TRUE(cv::imencode(".png", image, bytes, {cv::IMWRITE_PNG_COMPRESSION, compression}));
  return std::string(bytes.begin(), bytes.end());
}

bool Identical(const cv::Mat& a, const cv::Mat& b) {
  return a.type() == b.type() && a.size() == b.size() && cv::norm(a, b, cv::NORM_INF) == 0.0;
}

// Smooth content with noise makes libpng choose every filter type (it picks one
// per row).
cv::Mat Pattern(int type, uint32_t seed) {
  cv::Mat image(97, 131, type);
  std::mt19937 random(seed);
  std::uniform_int_distribution<int> noise(0, 7);
  const int channels = image.channels();
  for (int v = 0; v < image.rows; ++v) {
    for (int u = 0; u < image.cols; ++u) {
      for (int c = 0; c < channels; ++c) {
        const int value = (u * (c + 1) * 3 + v * 5 + (u * v) / 17) * (image.depth() == CV_16U ? 97 : 1) + noise(random);
        if (image.depth() == CV_16U) {
          image.ptr<uint16_t>(v)[u * channels + c] = static_cast<uint16_t>(value & 0xffff);
        } else {
          image.ptr<uint8_t>(v)[u * channels + c] = static_cast<uint8_t>(value & 0xff);
        }
      }
    }
  }
  return image;
}

TEST(PngReaderTest, DecodesWhatOpenCvEncodesBitExactly) {
  for (const int type : {CV_8UC3, CV_8UC1, CV_16UC1}) {
    for (const int compression : {0, 1, 6, 9}) {
      const cv::Mat image = Pattern(type, 7u + compression);
      const std::optional<cv::Mat> decoded = DecodePngFast(Encode(image, compression));
      ASSERT_TRUE(decoded.has_value()) << type << " " << compression;
      EXPECT_TRUE(Identical(*decoded, image)) << type << " " << compression;
    }
  }
}

TEST(PngReaderTest, DeclinesLayoutsItDoesNotHandleAndCorruptFiles) {
  const cv::Mat rgba = Pattern(CV_8UC4, 3);
  EXPECT_FALSE(DecodePngFast(Encode(rgba)).has_value());                  // alpha
  EXPECT_FALSE(DecodePngFast(Encode(Pattern(CV_16UC3, 4))).has_value());  // 16-bit colour
  EXPECT_FALSE(DecodePngFast("").has_value());
  EXPECT_FALSE(DecodePngFast("not a png at all, but long enough to pass the size check").has_value());
  std::string bytes = Encode(Pattern(CV_8UC3, 5));
  EXPECT_FALSE(DecodePngFast(bytes.substr(0, bytes.size() / 2)).has_value());  // truncated
  // A flipped byte inside the compressed stream fails zlib's checks, not the
  // process.
  bytes[bytes.size() / 2] = static_cast<char>(bytes[bytes.size() / 2] ^ 0x5a);
  const std::optional<cv::Mat> corrupt = DecodePngFast(bytes);
  if (corrupt.has_value()) {
    EXPECT_EQ(corrupt->size(), cv::Size(131, 97));
  }
}

TEST(PngReaderTest, ReadPngMatchesImreadOnTheRealFrames) {
  const fs::path root = "../shared/data/tum/rgbd_dataset_freiburg1_rpy";
  ASSERT_TRUE(fs::exists(root)) << "the shared TUM sample is missing: " << root;
  int checked = 0;
  for (const char* folder : {"rgb", "depth"}) {
    std::vector<fs::path> files;
    for (const auto& entry : fs::directory_iterator(root / folder)) files.push_back(entry.path());
    std::sort(files.begin(), files.end());
    ASSERT_GT(files.size(), 100u);
    const int flags = std::string(folder) == "rgb" ? cv::IMREAD_COLOR : cv::IMREAD_ANYDEPTH;
    for (size_t i = 0; i < files.size(); i += files.size() / 10) {
      const cv::Mat fast = ReadPng(files[i].string(), flags);
      const cv::Mat reference = cv::imread(files[i].string(), flags);
      ASSERT_FALSE(reference.empty());
      EXPECT_TRUE(Identical(fast, reference)) << files[i];
      ++checked;
    }
  }
  EXPECT_GE(checked, 20);
  // A grey image asked for as colour falls back to OpenCV's conversion.
  const fs::path depth = *fs::directory_iterator(root / "depth");
  EXPECT_EQ(ReadPng(depth.string(), cv::IMREAD_COLOR).type(), CV_8UC3);
  EXPECT_TRUE(ReadPng("/nonexistent/frame.png", cv::IMREAD_COLOR).empty());
}

}  // namespace
}  // namespace rgbd
