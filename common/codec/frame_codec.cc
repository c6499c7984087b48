#include "common/codec/frame_codec.h"

#include <cstring>

#include "absl/strings/str_cat.h"
#include "common/codec/internal/codecs.h"
#include "xxhash.h"

namespace rgbd::codec {
namespace {

absl::Status CheckSize(int width, int height) {
  if (width < 1 || height < 1 || width > kMaxImageSide || height > kMaxImageSide ||
      int64_t{width} * height > kMaxImagePixels) {
    return absl::InvalidArgumentError(absl::StrCat("image size ", width, "x", height, " is out of range (1..",
                                                   kMaxImageSide, " per side, at most ", kMaxImagePixels, " pixels)"));
  }
  return absl::OkStatus();
}

bool IsKnown(DepthCodec codec) {
  return codec == DepthCodec::kRvl || codec == DepthCodec::kZstdDelta || codec == DepthCodec::kPng16;
}

}  // namespace

uint64_t Xxh64(std::string_view bytes) { return XXH64(bytes.data(), bytes.size(), 0); }

const char* DepthCodecName(DepthCodec codec) {
  switch (codec) {
    case DepthCodec::kRvl:
      return "rvl";
    case DepthCodec::kZstdDelta:
      return "zstd_delta";
    case DepthCodec::kPng16:
      return "png16";
  }
  return "unknown";
}

const char* ColorCodecName(ColorCodec codec) {
  switch (codec) {
    case ColorCodec::kJpeg:
      return "jpeg";
    case ColorCodec::kPng:
      return "png";
  }
  return "unknown";
}

absl::StatusOr<std::string> EncodeDepth(DepthCodec codec, const uint16_t* depth, int width, int height) {
  if (auto status = CheckSize(width, height); !status.ok()) return status;
  if (depth == nullptr) return absl::InvalidArgumentError("depth image is null");
  switch (codec) {
    case DepthCodec::kRvl:
      return internal::EncodeRvl(depth, width, height);
    case DepthCodec::kZstdDelta:
      return internal::EncodeZstdDelta(depth, width, height, internal::DefaultZstdDeltaOptions());
    case DepthCodec::kPng16:
      return internal::EncodePng16(depth, width, height, internal::DefaultPng16Options());
  }
  return absl::InvalidArgumentError(absl::StrCat("unknown depth codec ", static_cast<int>(codec)));
}

absl::Status DecodeDepthInto(DepthCodec codec, std::string_view bytes, int width, int height, uint16_t* out) {
  if (auto status = CheckSize(width, height); !status.ok()) return status;
  if (out == nullptr) return absl::InvalidArgumentError("output buffer is null");
  switch (codec) {
    case DepthCodec::kRvl:
      return internal::DecodeRvl(bytes, width, height, out);
    case DepthCodec::kZstdDelta:
      return internal::DecodeZstdDelta(bytes, width, height, out);
    case DepthCodec::kPng16:
      return internal::DecodePng16(bytes, width, height, out);
  }
  return absl::InvalidArgumentError(absl::StrCat("unknown depth codec ", static_cast<int>(codec)));
}

absl::Status DecodeDepth(DepthCodec codec, std::string_view bytes, int width, int height, std::vector<uint16_t>* out) {
  if (out == nullptr) return absl::InvalidArgumentError("output vector is null");
  if (auto status = CheckSize(width, height); !status.ok()) return status;
  if (!IsKnown(codec)) {
    return absl::InvalidArgumentError(absl::StrCat("unknown depth codec ", static_cast<int>(codec)));
  }
  out->resize(static_cast<size_t>(width) * static_cast<size_t>(height));
  return DecodeDepthInto(codec, bytes, width, height, out->data());
}

absl::Status DecodeColorInto(ColorCodec codec, std::string_view bytes, int width, int height, uint8_t* bgr) {
  if (auto status = CheckSize(width, height); !status.ok()) return status;
  switch (codec) {
    case ColorCodec::kJpeg:
      return internal::DecodeJpegColor(bytes, width, height, bgr);
    case ColorCodec::kPng:
      return internal::DecodePngColor(bytes, width, height, bgr);
  }
  return absl::InvalidArgumentError(absl::StrCat("unknown colour codec ", static_cast<int>(codec)));
}

absl::StatusOr<ImageInfo> ValidateColor(ColorCodec codec, std::string_view bytes, int width, int height) {
  if (auto status = DecodeColorInto(codec, bytes, width, height, nullptr); !status.ok()) {
    return status;
  }
  return ImageInfo{width, height, 3};
}

absl::StatusOr<ColorCodec> DetectColorCodec(std::string_view bytes) {
  static constexpr unsigned char kPngSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  if (bytes.size() >= 3 && static_cast<unsigned char>(bytes[0]) == 0xff &&
      static_cast<unsigned char>(bytes[1]) == 0xd8 && static_cast<unsigned char>(bytes[2]) == 0xff) {
    return ColorCodec::kJpeg;
  }
  if (bytes.size() >= 8 && std::memcmp(bytes.data(), kPngSignature, 8) == 0) {
    return ColorCodec::kPng;
  }
  return absl::InvalidArgumentError("colour payload is neither JPEG nor PNG (bad signature)");
}

namespace internal {

void AppendDepthHeader(const DepthHeader& header, std::string* out) {
  unsigned char bytes[kDepthHeaderSize] = {
      'R', 'G', 'B', 'D', kDepthFormatVersion, static_cast<unsigned char>(header.codec), header.param, 0};
  for (int i = 0; i < 4; ++i) {
    bytes[8 + i] = static_cast<unsigned char>(header.width >> (8 * i));
    bytes[12 + i] = static_cast<unsigned char>(header.height >> (8 * i));
  }
  out->append(reinterpret_cast<const char*>(bytes), kDepthHeaderSize);
}

absl::Status ParseDepthHeader(std::string_view bytes, DepthCodec codec, int width, int height, uint8_t* param,
                              std::string_view* payload) {
  if (bytes.size() < kDepthHeaderSize) {
    return absl::DataLossError(
        absl::StrCat(DepthCodecName(codec), " payload of ", bytes.size(), " bytes is shorter than its header"));
  }
  const auto* b = reinterpret_cast<const unsigned char*>(bytes.data());
  if (std::memcmp(b, "RGBD", 4) != 0) {
    return absl::DataLossError(absl::StrCat(DepthCodecName(codec), " payload has no RGBD magic"));
  }
  if (b[4] != kDepthFormatVersion) {
    return absl::InvalidArgumentError(absl::StrCat(DepthCodecName(codec), " payload has format version ", b[4],
                                                   ", this build reads version ", kDepthFormatVersion));
  }
  if (b[5] != static_cast<unsigned char>(codec)) {
    return absl::InvalidArgumentError(absl::StrCat("payload is of depth codec ", b[5], ", expected ",
                                                   DepthCodecName(codec), " (", static_cast<int>(codec), ")"));
  }
  if (b[7] != 0) return absl::DataLossError("depth payload header has a non-zero reserved byte");
  uint32_t w = 0, h = 0;
  for (int i = 0; i < 4; ++i) {
    w |= uint32_t{b[8 + i]} << (8 * i);
    h |= uint32_t{b[12 + i]} << (8 * i);
  }
  if (w != static_cast<uint32_t>(width) || h != static_cast<uint32_t>(height)) {
    return absl::InvalidArgumentError(absl::StrCat("depth payload is ", w, "x", h, ", expected ", width, "x", height));
  }
  *param = b[6];
  *payload = bytes.substr(kDepthHeaderSize);
  return absl::OkStatus();
}

}  // namespace internal
}  // namespace rgbd::codec
