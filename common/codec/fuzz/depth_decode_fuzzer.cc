// libFuzzer target: every depth decoder and both colour validators on arbitrary
// bytes. The first input byte picks the decoder and the expected size (small,
// so iterations are fast); the rest is the payload. With bit 7 of the first
// byte set, the second byte is a kZstdDelta parameter byte and the rest is a
// raw kPacked content that gets a valid header and checksum, so that the parser
// behind the checksum is fuzzed too. Build (clang only):
//   cmake -S . -B build-fuzz -G Ninja -DCMAKE_CXX_COMPILER=clang++
//   -DCMAKE_C_COMPILER=clang \
//     -DRGBD_BUILD_FUZZERS=ON && ninja -C build-fuzz codec_fuzzer
//   build-fuzz/bin/codec_fuzzer -max_total_time=60
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <string_view>
#include <vector>

#include "common/codec/frame_codec.h"
#include "common/codec/internal/codecs.h"
#include "xxhash.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using rgbd::codec::ColorCodec;
  using rgbd::codec::DepthCodec;
  if (size < 1) return 0;
  static constexpr int kSizes[4][2] = {{1, 1}, {7, 3}, {23, 11}, {64, 48}};
  const int selector = data[0];
  const int width = kSizes[(selector >> 3) & 3][0];
  const int height = kSizes[(selector >> 3) & 3][1];
  const std::string_view payload(reinterpret_cast<const char*>(data + 1), size - 1);
  if ((selector & 0x80) != 0 && size >= 2) {
    std::string framed;
    rgbd::codec::internal::AppendDepthHeader(
        {DepthCodec::kZstdDelta, data[1], static_cast<uint32_t>(width), static_cast<uint32_t>(height)}, &framed);
    framed.append(payload.substr(1));
    const uint64_t sum = XXH3_64bits(payload.data() + 1, payload.size() - 1);
    for (int i = 0; i < 8; ++i) framed.push_back(static_cast<char>(sum >> (8 * i)));
    std::vector<uint16_t> out;
    if (rgbd::codec::DecodeDepth(DepthCodec::kZstdDelta, framed, width, height, &out).ok() &&
        out.size() != static_cast<size_t>(width) * height) {
      std::abort();
    }
    return 0;
  }
  switch (selector % 5) {
    case 0:
    case 1:
    case 2: {
      const auto codec = static_cast<DepthCodec>(1 + selector % 5);
      std::vector<uint16_t> out;
      if (rgbd::codec::DecodeDepth(codec, payload, width, height, &out).ok() &&
          out.size() != static_cast<size_t>(width) * height) {
        std::abort();
      }
      break;
    }
    default: {
      const auto codec = selector % 5 == 3 ? ColorCodec::kJpeg : ColorCodec::kPng;
      std::vector<uint8_t> bgr(static_cast<size_t>(width) * height * 3);
      (void)rgbd::codec::DecodeColorInto(codec, payload, width, height, bgr.data());
      break;
    }
  }
  return 0;
}
