#include "common/codec/frame_codec_cv.h"

#include <opencv2/imgcodecs.hpp>
#include <vector>

#include "absl/strings/str_cat.h"

namespace rgbd::codec {

absl::StatusOr<std::string> EncodeColor(ColorCodec codec, const cv::Mat& bgr, int jpeg_quality) {
  if (bgr.empty() || bgr.type() != CV_8UC3) {
    return absl::InvalidArgumentError("colour image must be a non-empty CV_8UC3 BGR image");
  }
  std::vector<uchar> buffer;
  bool ok = false;
  switch (codec) {
    case ColorCodec::kJpeg:
      if (jpeg_quality < 1 || jpeg_quality > 100) {
        return absl::InvalidArgumentError(absl::StrCat("JPEG quality ", jpeg_quality, " is out of range 1..100"));
      }
      ok = cv::imencode(".jpg", bgr, buffer, {cv::IMWRITE_JPEG_QUALITY, jpeg_quality});
      break;
    case ColorCodec::kPng:
      ok = cv::imencode(".png", bgr, buffer, {cv::IMWRITE_PNG_COMPRESSION, 1});
      break;
    default:
      return absl::InvalidArgumentError(absl::StrCat("unknown colour codec ", static_cast<int>(codec)));
  }
  if (!ok) return absl::InternalError(absl::StrCat(ColorCodecName(codec), " encoder failed"));
  return std::string(buffer.begin(), buffer.end());
}

absl::StatusOr<cv::Mat> DecodeColor(ColorCodec codec, std::string_view bytes, int width, int height) {
  if (width < 1 || height < 1 || width > kMaxImageSide || height > kMaxImageSide ||
      int64_t{width} * height > kMaxImagePixels) {
    return absl::InvalidArgumentError(absl::StrCat("image size ", width, "x", height, " is out of range"));
  }
  cv::Mat bgr(height, width, CV_8UC3);
  if (auto status = DecodeColorInto(codec, bytes, width, height, bgr.data); !status.ok()) {
    return status;
  }
  return bgr;
}

absl::StatusOr<cv::Mat> DecodeColor(std::string_view bytes, int width, int height) {
  auto codec = DetectColorCodec(bytes);
  if (!codec.ok()) return codec.status();
  return DecodeColor(*codec, bytes, width, height);
}

absl::StatusOr<std::string> EncodeDepthImage(DepthCodec codec, const cv::Mat& depth) {
  if (depth.empty() || depth.type() != CV_16UC1) {
    return absl::InvalidArgumentError("depth image must be a non-empty CV_16UC1 image");
  }
  const cv::Mat continuous = depth.isContinuous() ? depth : depth.clone();
  return EncodeDepth(codec, continuous.ptr<uint16_t>(), continuous.cols, continuous.rows);
}

absl::StatusOr<cv::Mat> DecodeDepthImage(DepthCodec codec, std::string_view bytes, int width, int height) {
  if (width < 1 || height < 1 || width > kMaxImageSide || height > kMaxImageSide ||
      int64_t{width} * height > kMaxImagePixels) {
    return absl::InvalidArgumentError(absl::StrCat("image size ", width, "x", height, " is out of range"));
  }
  cv::Mat depth(height, width, CV_16UC1);
  if (auto status = DecodeDepthInto(codec, bytes, width, height, depth.ptr<uint16_t>()); !status.ok()) {
    return status;
  }
  return depth;
}

}  // namespace rgbd::codec
