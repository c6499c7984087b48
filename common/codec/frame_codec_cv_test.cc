// Tests of frame_codec_cv.h: cv::Mat round trips of colour and depth, and argument checks.
#include "common/codec/frame_codec_cv.h"

#include <gtest/gtest.h>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "common/codec/codec_test_data.h"

namespace rgbd::codec {
namespace {

cv::Mat RealColor() {
  const auto paths = testdata::TumColorPaths();
  return paths.empty() ? cv::Mat() : cv::imread(paths.front(), cv::IMREAD_COLOR);
}

cv::Mat RealDepth() {
  const auto frames = testdata::LoadTumDepth(1);
  if (frames.empty()) return cv::Mat();
  return cv::Mat(frames[0].height, frames[0].width, CV_16UC1, const_cast<uint16_t*>(frames[0].pixels.data())).clone();
}

TEST(FrameCodecCvTest, ColorPngRoundTripIsExact) {
  const cv::Mat bgr = RealColor();
  ASSERT_FALSE(bgr.empty()) << "no TUM colour frames under ../shared/data";
  auto bytes = EncodeColor(ColorCodec::kPng, bgr, 0);
  ASSERT_TRUE(bytes.ok()) << bytes.status();
  auto decoded = DecodeColor(*bytes, bgr.cols, bgr.rows);
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  ASSERT_EQ(decoded->type(), CV_8UC3);
  EXPECT_EQ(cv::norm(*decoded, bgr, cv::NORM_INF), 0.0);
  auto explicit_codec = DecodeColor(ColorCodec::kPng, *bytes, bgr.cols, bgr.rows);
  ASSERT_TRUE(explicit_codec.ok());
  EXPECT_FALSE(DecodeColor(ColorCodec::kJpeg, *bytes, bgr.cols, bgr.rows).ok());
}

TEST(FrameCodecCvTest, ColorJpegRoundTripIsCloseAndQualityMatters) {
  const cv::Mat bgr = RealColor();
  ASSERT_FALSE(bgr.empty());
  auto high = EncodeColor(ColorCodec::kJpeg, bgr, 95);
  auto low = EncodeColor(ColorCodec::kJpeg, bgr, 20);
  ASSERT_TRUE(high.ok() && low.ok());
  EXPECT_LT(low->size(), high->size());
  auto decoded_high = DecodeColor(*high, bgr.cols, bgr.rows);
  auto decoded_low = DecodeColor(*low, bgr.cols, bgr.rows);
  ASSERT_TRUE(decoded_high.ok() && decoded_low.ok());
  const double psnr_high = cv::PSNR(*decoded_high, bgr);
  const double psnr_low = cv::PSNR(*decoded_low, bgr);
  EXPECT_GT(psnr_high, 35.0);
  EXPECT_GT(psnr_high, psnr_low + 3.0);
}

TEST(FrameCodecCvTest, ColorRejectsBadInput) {
  const cv::Mat bgr = RealColor();
  ASSERT_FALSE(bgr.empty());
  EXPECT_FALSE(EncodeColor(ColorCodec::kJpeg, bgr, 0).ok());
  EXPECT_FALSE(EncodeColor(ColorCodec::kJpeg, bgr, 101).ok());
  EXPECT_FALSE(EncodeColor(ColorCodec::kJpeg, cv::Mat(), 90).ok());
  EXPECT_FALSE(EncodeColor(ColorCodec::kPng, cv::Mat(4, 4, CV_8UC1), 90).ok());
  auto bytes = EncodeColor(ColorCodec::kJpeg, bgr, 90);
  ASSERT_TRUE(bytes.ok());
  EXPECT_EQ(DecodeColor(*bytes, 320, 240).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(DecodeColor(std::string_view(*bytes).substr(0, bytes->size() / 2), bgr.cols, bgr.rows).status().code(),
            absl::StatusCode::kDataLoss);
  EXPECT_FALSE(DecodeColor("not an image", bgr.cols, bgr.rows).ok());
  EXPECT_FALSE(DecodeColor(*bytes, 0, 480).ok());
}

TEST(FrameCodecCvTest, DepthRoundTripsForEveryCodecIncludingNonContinuousMats) {
  const cv::Mat depth = RealDepth();
  ASSERT_FALSE(depth.empty()) << "no TUM depth frames under ../shared/data";
  const cv::Mat roi = depth(cv::Rect(13, 7, 301, 199));  // not continuous
  ASSERT_FALSE(roi.isContinuous());
  for (DepthCodec codec : {DepthCodec::kRvl, DepthCodec::kZstdDelta, DepthCodec::kPng16}) {
    for (const cv::Mat& image : {depth, roi}) {
      auto bytes = EncodeDepthImage(codec, image);
      ASSERT_TRUE(bytes.ok()) << bytes.status();
      auto decoded = DecodeDepthImage(codec, *bytes, image.cols, image.rows);
      ASSERT_TRUE(decoded.ok()) << DepthCodecName(codec) << ": " << decoded.status();
      ASSERT_EQ(decoded->type(), CV_16UC1);
      EXPECT_EQ(cv::norm(*decoded, image, cv::NORM_INF), 0.0) << DepthCodecName(codec);
      EXPECT_EQ(DecodeDepthImage(codec, *bytes, image.cols + 1, image.rows).status().code(),
                absl::StatusCode::kInvalidArgument);
    }
  }
  // The default codec is one of them and round-trips too.
  auto bytes = EncodeDepthImage(kDefaultDepthCodec, depth);
  ASSERT_TRUE(bytes.ok());
  EXPECT_TRUE(DecodeDepthImage(kDefaultDepthCodec, *bytes, depth.cols, depth.rows).ok());
}

TEST(FrameCodecCvTest, DepthRejectsBadInput) {
  EXPECT_FALSE(EncodeDepthImage(DepthCodec::kRvl, cv::Mat()).ok());
  EXPECT_FALSE(EncodeDepthImage(DepthCodec::kRvl, cv::Mat(4, 4, CV_32FC1)).ok());
  EXPECT_FALSE(EncodeDepthImage(DepthCodec::kRvl, cv::Mat(4, 4, CV_16UC3)).ok());
  EXPECT_FALSE(DecodeDepthImage(DepthCodec::kRvl, "RGBD", 4, 4).ok());
  EXPECT_FALSE(DecodeDepthImage(DepthCodec::kRvl, "", -4, 4).ok());
}

}  // namespace
}  // namespace rgbd::codec
