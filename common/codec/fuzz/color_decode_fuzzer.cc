// libFuzzer target: the colour payload checks the server runs on every uploaded frame
// (ValidateColor in server/api/ingest.cc) and the decoder the worker runs (DecodeColorInto),
// JPEG and PNG, on arbitrary bytes. codec_fuzzer (depth_decode_fuzzer.cc) reaches the colour
// decoders only with random bytes; this one starts from real small images (seed corpus
// common/codec/fuzz/corpus/color_decode, made with ImageMagick from a TUM frame), so the
// mutations land inside valid headers, Huffman tables and zlib streams.
//
// Input: byte 0 picks the codec (bit 0: PNG, else JPEG) and the size the payload must decode to
// (bits 1-2: 1x1, 7x3, 23x11, 64x48, the sizes of the seeds); the rest is the payload.
// Oracle: ValidateColor and DecodeColorInto agree (both OK or both not), an accepted payload
// reports exactly the asked size with 3 channels, and decoding it twice gives the same pixels.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string_view>
#include <vector>

#include "common/codec/frame_codec.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using rgbd::codec::ColorCodec;
  if (size < 1) return 0;
  static constexpr int kSizes[4][2] = {{1, 1}, {7, 3}, {23, 11}, {64, 48}};
  const ColorCodec codec = (data[0] & 1) != 0 ? ColorCodec::kPng : ColorCodec::kJpeg;
  const int width = kSizes[(data[0] >> 1) & 3][0];
  const int height = kSizes[(data[0] >> 1) & 3][1];
  const std::string_view payload(reinterpret_cast<const char*>(data + 1), size - 1);

  const auto info = rgbd::codec::ValidateColor(codec, payload, width, height);
  std::vector<uint8_t> first(static_cast<size_t>(width) * height * 3);
  const bool decoded = rgbd::codec::DecodeColorInto(codec, payload, width, height, first.data()).ok();
  if (info.ok() != decoded) std::abort();
  if (!decoded) return 0;
  if (info->width != width || info->height != height || info->channels != 3) std::abort();
  std::vector<uint8_t> second(first.size());
  if (!rgbd::codec::DecodeColorInto(codec, payload, width, height, second.data()).ok() || first != second) {
    std::abort();
  }
  return 0;
}
