// The frame codec shared by clients, server and workers (docs/benchmarks.md compares the codecs).
//
// Depth is always lossless. Colour is JPEG (quality chosen by the client) or PNG passthrough.
// This header has no OpenCV dependency, so the server can validate payloads without OpenCV;
// frame_codec_cv.h adds the cv::Mat conveniences for clients and workers.
//
// Every decoder bounds its output by the expected image size (no decompression bombs) and fails
// with a status on truncated or corrupt input, never crashes.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/statusor.h"

namespace rgbd::codec {

// Values equal the proto's DepthCodec / ColorCodec enums (proto/rgbd/v1/rgbd.proto).
enum class DepthCodec { kRvl = 1, kZstdDelta = 2, kPng16 = 3 };
enum class ColorCodec { kJpeg = 1, kPng = 2 };

// XXH64 (seed 0) of a payload, the checksum of the capture protocol.
uint64_t Xxh64(std::string_view bytes);

// Encodes a width x height 16-bit depth image (row-major).
absl::StatusOr<std::string> EncodeDepth(DepthCodec codec, const uint16_t* depth, int width, int height);
// Decodes into *out (resized to width*height). Fails when the payload does not decode to exactly
// width x height pixels.
absl::Status DecodeDepth(DepthCodec codec, std::string_view bytes, int width, int height,
                         std::vector<uint16_t>* out);

struct ImageInfo {
  int width = 0;
  int height = 0;
  int channels = 0;
};
// Fully decodes a colour payload (without keeping the pixels) and checks it is a complete
// width x height, 3-channel 8-bit image of the given codec.
absl::StatusOr<ImageInfo> ValidateColor(ColorCodec codec, std::string_view bytes, int width, int height);

}  // namespace rgbd::codec
