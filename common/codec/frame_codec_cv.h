// cv::Mat conveniences over frame_codec.h for the clients and workers (the server uses
// frame_codec.h alone, without OpenCV).
//
// Colour images are 8-bit 3-channel BGR (OpenCV's order), depth images CV_16UC1 in the
// dataset's depth units (TUM: 1/5000 m, 0 = no measurement). Decoders check the payload against
// the expected size before decoding anything, as frame_codec.h's do.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <string_view>

#include "absl/status/statusor.h"
#include "common/codec/frame_codec.h"

namespace rgbd::codec {

// Encodes a CV_8UC3 BGR image as JPEG (jpeg_quality 1..100, ignored for PNG) or PNG.
absl::StatusOr<std::string> EncodeColor(ColorCodec codec, const cv::Mat& bgr, int jpeg_quality);

// Decodes a JPEG or PNG payload (told apart by its signature) that must be a width x height
// 3-channel 8-bit image, into a CV_8UC3 BGR image.
absl::StatusOr<cv::Mat> DecodeColor(std::string_view bytes, int width, int height);
// As above, requiring the payload to be of `codec`.
absl::StatusOr<cv::Mat> DecodeColor(ColorCodec codec, std::string_view bytes, int width, int height);

// Encodes a CV_16UC1 depth image (any step) losslessly with `codec`.
absl::StatusOr<std::string> EncodeDepthImage(DepthCodec codec, const cv::Mat& depth);
// Decodes a depth payload that must be width x height into a CV_16UC1 image.
absl::StatusOr<cv::Mat> DecodeDepthImage(DepthCodec codec, std::string_view bytes, int width, int height);

}  // namespace rgbd::codec
