// The frame codec shared by clients, server and workers (docs/benchmarks.md
// compares the codecs).
//
// Depth is always lossless. Colour is JPEG (quality chosen by the client) or
// PNG passthrough. This header has no OpenCV dependency, so the server can
// validate payloads without OpenCV; frame_codec_cv.h adds the cv::Mat
// conveniences for clients and workers.
//
// Every decoder bounds its output by the expected image size (no decompression
// bombs) and fails with a status on truncated or corrupt input, never crashes.
//
// Payload formats (docs/benchmarks.md, "Frame codec", has the measurements
// behind the choices):
//  - kRvl: Wilson 2017, "Fast Lossless Depth Image Compression": runs of zero
//  pixels and of
//    non-zero pixels, the non-zero pixels as zig-zag deltas of the previous
//    non-zero pixel, all numbers as variable-length nibbles (3 value bits + 1
//    continuation bit), packed into 32-bit little-endian words, first nibble in
//    the high bits.
//  - kZstdDelta: the zig-zag residuals of a per-pixel predictor (left, up,
//  average or LOCO-I
//    median edge detector), optionally after a palette transform (each pixel
//    replaced by its index among the frame's sorted distinct values, which for
//    a Kinect-style disparity sensor are a few hundred), in one of three
//    layouts: a zstd frame (with zstd's content checksum) of a low- and a
//    high-byte plane or of interleaved bytes (the first format), or "packed":
//    one 2-bit symbol per pixel (codes 0, 1, 2 or an escape) plus escape bytes,
//    raw with an XXH3-64 checksum or inside a zstd frame. Predictor, layout,
//    palette and zstd are recorded in the payload's parameter byte, so payloads
//    of the first format still decode. The encoder writes the up predictor,
//    palette, packed, raw (no zstd): the one that reaches 10x the encode speed
//    of PNG at more than PNG's ratio (common/codec/internal/codecs.h has the
//    exact layout).
//  - kPng16: a standard 16-bit greyscale PNG (readable by any PNG tool), size
//  checked from IHDR. kRvl and kZstdDelta start with a 16-byte header: magic
//  "RGBD", format version (1), codec id (1 or 2), a codec parameter byte, a
//  zero byte, width and height as uint32 little-endian. The header is checked
//  against the expected size before anything is decompressed.
//
// Errors: kInvalidArgument for bad arguments (size out of range, null pointer,
// unknown codec) and for a well-formed payload of another size, codec or
// channel count; kDataLoss for a truncated, corrupt or over-long payload.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/statusor.h"

namespace rgbd::codec {

// Values equal the proto's DepthCodec / ColorCodec enums
// (proto/rgbd/v1/rgbd.proto).
enum class DepthCodec { kRvl = 1, kZstdDelta = 2, kPng16 = 3 };
enum class ColorCodec { kJpeg = 1, kPng = 2 };

// The depth codec the clients send by default (docs/benchmarks.md, "Frame
// codec": on the TUM frames about 6.6x smaller than raw, 1.22x the ratio of
// OpenCV's default PNG-16, at 10-12x its encode speed, measured).
inline constexpr DepthCodec kDefaultDepthCodec = DepthCodec::kZstdDelta;

// Images accepted by the codecs: 1 <= width, height <= kMaxImageSide and
// width * height <= kMaxImagePixels.
inline constexpr int kMaxImageSide = 65535;
inline constexpr int64_t kMaxImagePixels = int64_t{1} << 26;

// "rvl", "zstd_delta", "png16" / "jpeg", "png".
const char* DepthCodecName(DepthCodec codec);
const char* ColorCodecName(ColorCodec codec);

// XXH64 (seed 0) of a payload, the checksum of the capture protocol.
uint64_t Xxh64(std::string_view bytes);

// Encodes a width x height 16-bit depth image (row-major).
absl::StatusOr<std::string> EncodeDepth(DepthCodec codec, const uint16_t* depth, int width, int height);
// Decodes into *out (resized to width*height). Fails when the payload does not
// decode to exactly width x height pixels.
absl::Status DecodeDepth(DepthCodec codec, std::string_view bytes, int width, int height, std::vector<uint16_t>* out);
// As DecodeDepth, into a caller-owned buffer of width*height pixels (row-major,
// no padding). *out may be partly written when it fails.
absl::Status DecodeDepthInto(DepthCodec codec, std::string_view bytes, int width, int height, uint16_t* out);

struct ImageInfo {
  int width = 0;
  int height = 0;
  int channels = 0;
};
// Fully decodes a colour payload (without keeping the pixels) and checks it is
// a complete width x height, 3-channel 8-bit image of the given codec.
absl::StatusOr<ImageInfo> ValidateColor(ColorCodec codec, std::string_view bytes, int width, int height);

// Fully decodes a colour payload, with the same checks as ValidateColor, into
// width*height*3 bytes of 8-bit B, G, R (row-major, no padding), caller-owned.
// `bgr` may be null (validation only). *bgr may be partly written when it
// fails.
absl::Status DecodeColorInto(ColorCodec codec, std::string_view bytes, int width, int height, uint8_t* bgr);

// The colour codec of a payload from its signature (JPEG: FF D8 FF; PNG: the
// 8-byte PNG signature), kInvalidArgument when it is neither.
absl::StatusOr<ColorCodec> DetectColorCodec(std::string_view bytes);

}  // namespace rgbd::codec
