// Internals of the frame codec (frame_codec.h): the depth payload header and
// one encoder/decoder pair per format. Callers outside common/codec use
// frame_codec.h; the tests and the benchmark use these to reach the codec
// variants (predictors, levels) that frame_codec.h does not expose.
//
// Arguments are checked by frame_codec.cc before they get here: width and
// height are within kMaxImageSide / kMaxImagePixels, pointers are non-null.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "absl/status/status.h"
#include "common/codec/frame_codec.h"

namespace rgbd::codec::internal {

// ---- Depth payload header (kRvl, kZstdDelta)
// ------------------------------------------------ 16 bytes: "RGBD", version,
// codec id, codec parameter, 0, width u32 LE, height u32 LE.
inline constexpr size_t kDepthHeaderSize = 16;
inline constexpr uint8_t kDepthFormatVersion = 1;

struct DepthHeader {
  DepthCodec codec = DepthCodec::kRvl;
  uint8_t param = 0;  // codec specific (kZstdDelta: predictor and layout)
  uint32_t width = 0;
  uint32_t height = 0;
};

void AppendDepthHeader(const DepthHeader& header, std::string* out);
// Parses and checks the header of `bytes` against the expected codec and size;
// on success *payload is the part after the header and *param the codec
// parameter.
absl::Status ParseDepthHeader(std::string_view bytes, DepthCodec codec, int width, int height, uint8_t* param,
                              std::string_view* payload);

// ---- RVL
// ------------------------------------------------------------------------------------
std::string EncodeRvl(const uint16_t* depth, int width, int height);
absl::Status DecodeRvl(std::string_view bytes, int width, int height, uint16_t* out);

// ---- zstd over a prediction residual
// -------------------------------------------------------- Predictor of pixel x
// from its causal neighbours a = left, b = up, c = up-left (0 outside the image
// except as noted): kLeft: a (b on the first column); kUp: b (a on the first
// row); kAverage: (a + b) / 2; kMed: LOCO-I's median edge detector, min(a,b) if
// c >= max(a,b), max(a,b) if c <= min(a,b), else a + b - c.
enum class Predictor : uint8_t { kLeft = 0, kUp = 1, kAverage = 2, kMed = 3 };
// kPlanes: all low bytes of the zig-zag residuals, then all high bytes;
// kInterleaved: uint16 LE; kPacked: one 2-bit symbol per pixel (min(code, 3),
// four pixels per byte, pixel i in bits 2*(i%4)) followed by the escapes, one
// per pixel whose symbol is 3, in scan order: a byte b < 255 for code 3 + b, or
// 255 then the code as uint16 LE (codes >= 258 only). Written for speed: the
// packing and the escape search vectorise, and on the TUM frames (palette, up
// predictor) 96 % of the pixels have a code of 0, 1 or 2, so the packed content
// alone is ~6.6x smaller than raw.
enum class ResidualLayout : uint8_t { kPlanes = 0, kInterleaved = 1, kPacked = 2 };

// With `palette`, the image's distinct values are listed in increasing order
// and each pixel is replaced by its index in that list before prediction. Depth
// sensors that measure disparity (Kinect v1, the TUM frames) produce a few
// hundred distinct values per frame, spaced further apart the deeper they are;
// in index space a smooth surface has residuals of 0 and +-1.
//
// Content: with the palette, first the palette size K (uint32 LE) and the K
// differences of consecutive palette values (the first from 0) as a low-byte
// then a high-byte plane; then, for kPlanes / kInterleaved, the 2*N residual
// bytes; for kPacked, the number E of escape bytes (uint32 LE), the ceil(N/4)
// packed symbol bytes (padding symbols 0) and the E escape bytes.
//
// Body after the 16-byte header: a zstd frame of the content (declared content
// size, zstd's content checksum) for kPlanes and kInterleaved, and for kPacked
// with packed_zstd; for kPacked without packed_zstd, the content itself
// followed by its XXH3-64 (uint64 LE), so that a corrupt body is still
// detected.
//
// Parameter byte: bits 0-3 the predictor, bit 5 the palette, bits 4 and 6 the
// layout (bit 4 = layout & 1, bit 6 = layout >> 1), bit 7 set for kPacked
// without zstd. Payloads written before kPacked existed (bits 6-7 zero) keep
// their meaning and still decode.
struct ZstdDeltaOptions {
  Predictor predictor = Predictor::kUp;
  ResidualLayout layout = ResidualLayout::kPacked;
  bool palette = true;
  int level = 1;  // zstd compression level (negative = faster modes); unused for
                  // raw kPacked
  // kPacked only: compress the packed content with zstd at `level` (kPlanes and
  // kInterleaved always use zstd).
  bool packed_zstd = false;
};
// The variant that frame_codec.h's kZstdDelta encodes (chosen in
// docs/benchmarks.md).
ZstdDeltaOptions DefaultZstdDeltaOptions();

absl::StatusOr<std::string> EncodeZstdDelta(const uint16_t* depth, int width, int height,
                                            const ZstdDeltaOptions& options);
absl::Status DecodeZstdDelta(std::string_view bytes, int width, int height, uint16_t* out);

// ---- PNG (libpng)
// ---------------------------------------------------------------------------
struct Png16Options {
  int zlib_level = 1;     // 0..9
  bool filter_up = true;  // PNG "Up" filter on every row (else libpng's adaptive choice)
};
Png16Options DefaultPng16Options();
absl::StatusOr<std::string> EncodePng16(const uint16_t* depth, int width, int height, const Png16Options& options);
absl::Status DecodePng16(std::string_view bytes, int width, int height, uint16_t* out);
// Decodes an 8-bit RGB PNG of exactly width x height into B, G, R bytes (or
// validates it only, when bgr is null).
absl::Status DecodePngColor(std::string_view bytes, int width, int height, uint8_t* bgr);

// ---- JPEG (libjpeg-turbo)
// ------------------------------------------------------------------- Decodes a
// 3-component JPEG of exactly width x height into B, G, R bytes (or validates
// it only, when bgr is null). Any libjpeg warning (corrupt data, premature end)
// is an error.
absl::Status DecodeJpegColor(std::string_view bytes, int width, int height, uint8_t* bgr);

}  // namespace rgbd::codec::internal
