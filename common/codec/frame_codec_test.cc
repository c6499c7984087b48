// Tests of frame_codec.h: exact depth round trips (real TUM frames and
// synthetic edge cases), clean failures on truncated, corrupt, over-long,
// wrong-size and bomb payloads, and the colour validators on real and damaged
// JPEG/PNG images.
#include "common/codec/frame_codec.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <zlib.h>
#include <zstd.h>

#include <cstring>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <random>
#include <string>
#include <vector>

#include "common/codec/codec_test_data.h"
#include "common/codec/internal/codecs.h"
#include "xxhash.h"

namespace rgbd::codec {
namespace {

using ::testing::HasSubstr;

constexpr DepthCodec kAllDepthCodecs[] = {DepthCodec::kRvl, DepthCodec::kZstdDelta, DepthCodec::kPng16};

struct Image {
  int width;
  int height;
  std::vector<uint16_t> pixels;
};

void ExpectRoundTrip(DepthCodec codec, const Image& image, const std::string& what) {
  auto bytes = EncodeDepth(codec, image.pixels.data(), image.width, image.height);
  ASSERT_TRUE(bytes.ok()) << DepthCodecName(codec) << " " << what << ": " << bytes.status();
  std::vector<uint16_t> decoded;
  const absl::Status status = DecodeDepth(codec, *bytes, image.width, image.height, &decoded);
  ASSERT_TRUE(status.ok()) << DepthCodecName(codec) << " " << what << ": " << status;
  ASSERT_EQ(decoded, image.pixels) << DepthCodecName(codec) << " " << what;
}

Image Filled(int width, int height, uint16_t value) {
  return Image{width, height, std::vector<uint16_t>(static_cast<size_t>(width) * height, value)};
}

Image Noise(int width, int height, uint64_t seed, double zero_fraction) {
  std::mt19937_64 rng(seed);
  std::uniform_int_distribution<int> value(0, 65535);
  std::bernoulli_distribution zero(zero_fraction);
  Image image = Filled(width, height, 0);
  for (auto& p : image.pixels) p = zero(rng) ? 0 : static_cast<uint16_t>(value(rng));
  return image;
}

// A smooth depth ramp with holes: a plausible small depth image.
Image Scene(int width, int height) {
  Image image = Filled(width, height, 0);
  for (int y = 0; y < height; ++y) {
    for (int x = 0; x < width; ++x) {
      const bool hole = (x / 5 + y / 3) % 7 == 0;
      image.pixels[static_cast<size_t>(y) * width + x] =
          hole ? 0 : static_cast<uint16_t>(5000 + 13 * x + 7 * y + (x * y) % 11);
    }
  }
  return image;
}

std::vector<Image> EdgeCases() {
  std::vector<Image> cases = {
      Filled(1, 1, 0),       Filled(1, 1, 1),     Filled(1, 1, 65535),   Filled(64, 48, 0),     Filled(64, 48, 65535),
      Filled(1, 1000, 4321), Filled(1000, 1, 17), Noise(37, 23, 1, 0.0), Noise(37, 23, 2, 0.3), Noise(640, 480, 3, 0.1),
      Scene(7, 3),           Scene(641, 479),     Scene(1, 97),          Scene(97, 1)};
  // Alternating 0 / 65535 and 1 / 65535: the largest runs-of-one and deltas RVL
  // can meet.
  Image alternating = Filled(33, 9, 0), extremes = Filled(33, 9, 0);
  for (size_t i = 0; i < alternating.pixels.size(); ++i) {
    alternating.pixels[i] = i % 2 ? 65535 : 0;
    extremes.pixels[i] = i % 2 ? 65535 : 1;
  }
  cases.push_back(alternating);
  cases.push_back(extremes);
  return cases;
}

TEST(FrameCodecTest, RoundTripsSyntheticEdgeCasesExactly) {
  const auto cases = EdgeCases();
  for (DepthCodec codec : kAllDepthCodecs) {
    for (size_t i = 0; i < cases.size(); ++i) {
      ExpectRoundTrip(codec, cases[i],
                      "case " + std::to_string(i) + " (" + std::to_string(cases[i].width) + "x" +
                          std::to_string(cases[i].height) + ")");
    }
  }
}

TEST(FrameCodecTest, RoundTripsAllRealTumDepthFramesExactly) {
  const auto frames = testdata::LoadTumDepth();
  ASSERT_EQ(frames.size(), 200u) << "expected the 200 TUM fr1/rpy depth frames under "
                                    "../shared/data (run from the repository root)";
  for (DepthCodec codec : kAllDepthCodecs) {
    double raw = 0, compressed = 0;
    for (const auto& frame : frames) {
      auto bytes = EncodeDepth(codec, frame.pixels.data(), frame.width, frame.height);
      ASSERT_TRUE(bytes.ok()) << frame.name << ": " << bytes.status();
      std::vector<uint16_t> decoded;
      ASSERT_TRUE(DecodeDepth(codec, *bytes, frame.width, frame.height, &decoded).ok())
          << DepthCodecName(codec) << " " << frame.name;
      ASSERT_EQ(decoded, frame.pixels) << DepthCodecName(codec) << " " << frame.name;
      raw += 2.0 * frame.pixels.size();
      compressed += static_cast<double>(bytes->size());
    }
    // Every lossless codec here compresses these frames (RVL, the weakest,
    // about 3.6x).
    EXPECT_GT(raw / compressed, 2.0) << DepthCodecName(codec);
  }
}

TEST(FrameCodecTest, EveryZstdDeltaVariantRoundTrips) {
  using internal::Predictor;
  using internal::ResidualLayout;
  auto frames = testdata::LoadTumDepth(10, 20);
  ASSERT_FALSE(frames.empty());
  std::vector<Image> images;
  for (auto& frame : frames) images.push_back({frame.width, frame.height, frame.pixels});
  for (auto& edge : EdgeCases()) images.push_back(edge);
  for (Predictor predictor : {Predictor::kLeft, Predictor::kUp, Predictor::kAverage, Predictor::kMed}) {
    for (ResidualLayout layout : {ResidualLayout::kPlanes, ResidualLayout::kInterleaved, ResidualLayout::kPacked}) {
      for (bool palette : {false, true}) {
        // For kPacked, level 0 stands for the raw body (no zstd).
        for (int level : {-3, 0, 1, 5}) {
          if (level == 0 && layout != ResidualLayout::kPacked) continue;
          for (const Image& image : images) {
            auto bytes = internal::EncodeZstdDelta(image.pixels.data(), image.width, image.height,
                                                   {predictor, layout, palette, level, level != 0});
            ASSERT_TRUE(bytes.ok()) << bytes.status();
            std::vector<uint16_t> decoded;
            ASSERT_TRUE(DecodeDepth(DepthCodec::kZstdDelta, *bytes, image.width, image.height, &decoded).ok());
            ASSERT_EQ(decoded, image.pixels)
                << "predictor " << static_cast<int>(predictor) << " layout " << static_cast<int>(layout) << " palette "
                << palette << " level " << level;
          }
        }
      }
    }
  }
}

// A kZstdDelta payload as written before the kPacked layout existed (commit
// d152b6d: up predictor, byte planes, palette, zstd level 1; parameter byte
// 0x21) must keep decoding.
TEST(FrameCodecTest, ZstdDeltaDecodesPayloadsOfTheFirstFormat) {
  static constexpr unsigned char kPayload[] = {
      0x52, 0x47, 0x42, 0x44, 0x01, 0x02, 0x21, 0x00, 0x08, 0x00, 0x00, 0x00, 0x04, 0x00, 0x00, 0x00, 0x28, 0xb5,
      0x2f, 0xfd, 0x24, 0x66, 0x55, 0x01, 0x00, 0xc0, 0x11, 0x00, 0x00, 0x00, 0x00, 0xe8, 0x05, 0x05, 0x05, 0x16,
      0x00, 0x03, 0x00, 0x02, 0x00, 0x08, 0x02, 0x02, 0x09, 0x02, 0x02, 0x0e, 0x00, 0x00, 0x07, 0x00, 0x40, 0x20,
      0x78, 0x91, 0x22, 0x17, 0x9c, 0xce, 0xb5, 0x03, 0x27, 0xc7, 0xb1, 0x43, 0x02, 0xac, 0x48, 0xc7, 0x5a};
  std::vector<uint16_t> expected(32);
  for (int y = 0; y < 4; ++y) {
    for (int x = 0; x < 8; ++x) {
      expected[y * 8 + x] = (x == 2 && y == 1) ? 0 : static_cast<uint16_t>(1000 + 37 * (x / 2) + 5 * y);
    }
  }
  std::vector<uint16_t> decoded;
  const std::string_view bytes(reinterpret_cast<const char*>(kPayload), sizeof(kPayload));
  ASSERT_TRUE(DecodeDepth(DepthCodec::kZstdDelta, bytes, 8, 4, &decoded).ok());
  EXPECT_EQ(decoded, expected);
  // The same image now encodes to the packed layout (parameter byte: up,
  // palette, kPacked, raw) and decodes to the same pixels.
  auto now = EncodeDepth(DepthCodec::kZstdDelta, expected.data(), 8, 4);
  ASSERT_TRUE(now.ok());
  EXPECT_EQ(static_cast<unsigned char>((*now)[6]), 0x01 | 0x20 | 0x40 | 0x80);
  ASSERT_TRUE(DecodeDepth(DepthCodec::kZstdDelta, *now, 8, 4, &decoded).ok());
  EXPECT_EQ(decoded, expected);
}

// The default depth codec keeps at least PNG-16's compression ratio on the real
// frames (issue 3: "at least PNG's ratio"; OpenCV's default PNG writer is the
// reference).
TEST(FrameCodecTest, DefaultDepthCodecCompressesAtLeastAsWellAsPng) {
  const auto frames = testdata::LoadTumDepth(0, 4);
  ASSERT_GE(frames.size(), 50u) << "no TUM depth frames under ../shared/data";
  double ours = 0, png = 0;
  for (const auto& frame : frames) {
    auto bytes = EncodeDepth(kDefaultDepthCodec, frame.pixels.data(), frame.width, frame.height);
    ASSERT_TRUE(bytes.ok());
    ours += static_cast<double>(bytes->size());
    std::vector<uchar> buffer;
    const cv::Mat mat(frame.height, frame.width, CV_16UC1, const_cast<uint16_t*>(frame.pixels.data()));
    ASSERT_TRUE(cv::imencode(".png", mat, buffer));
    png += static_cast<double>(buffer.size());
  }
  EXPECT_LE(ours, png) << "default codec " << ours / frames.size() << " B/frame, PNG-16 " << png / frames.size()
                       << " B/frame";
}

// A raw kPacked payload built by hand: header, content, XXH3-64 of the content.
std::string PackedPayload(uint32_t width, uint32_t height, uint8_t param, const std::string& content) {
  std::string out;
  internal::AppendDepthHeader({DepthCodec::kZstdDelta, param, width, height}, &out);
  out += content;
  const uint64_t sum = XXH3_64bits(content.data(), content.size());
  for (int i = 0; i < 8; ++i) out.push_back(static_cast<char>(sum >> (8 * i)));
  return out;
}

std::string U32(uint32_t v) {
  std::string s;
  for (int i = 0; i < 4; ++i) s.push_back(static_cast<char>(v >> (8 * i)));
  return s;
}

TEST(FrameCodecTest, ZstdDeltaPackedRejectsInconsistentContent) {
  // 5x1 image, left... the up predictor, no palette: pixel 0 from 0, the rest
  // from the left. Codes: zz(7) = 14 (escape byte 11), then 0, 0, zz(-1) = 1,
  // zz(+300) = 600 (long escape).
  const uint8_t param = 0x01 | 0x40 | 0x80;  // up, kPacked, raw
  const std::string symbols = {static_cast<char>(3 | (0 << 2) | (0 << 4) | (1 << 6)), static_cast<char>(3)};
  const std::string escapes = {11, static_cast<char>(255), static_cast<char>(600 & 0xff), static_cast<char>(600 >> 8)};
  std::vector<uint16_t> out;
  ASSERT_TRUE(
      DecodeDepth(DepthCodec::kZstdDelta, PackedPayload(5, 1, param, U32(4) + symbols + escapes), 5, 1, &out).ok());
  EXPECT_EQ(out, (std::vector<uint16_t>{7, 7, 7, 6, 306}));
  // And the encoder writes exactly these bytes.
  auto encoded = internal::EncodeZstdDelta(
      out.data(), 5, 1, {internal::Predictor::kUp, internal::ResidualLayout::kPacked, false, 1, false});
  ASSERT_TRUE(encoded.ok());
  EXPECT_EQ(*encoded, PackedPayload(5, 1, param, U32(4) + symbols + escapes));
  struct Bad {
    std::string content;
    const char* why;
  };
  const std::string padded = {symbols[0], static_cast<char>(3 | (1 << 2))};
  const std::string short_form = {11, static_cast<char>(255), 5, 0};  // code 5 sent long
  for (const Bad& bad : std::vector<Bad>{{U32(5) + symbols + escapes + "x", "unused escape bytes"},
                                         {U32(3) + symbols + escapes.substr(0, 3), "truncated"},
                                         {U32(1) + symbols + escapes.substr(0, 1), "lacks escapes"},
                                         {U32(4) + padded + escapes, "non-zero padding"},
                                         {U32(4) + symbols + short_form, "not canonical"},
                                         {U32(9) + symbols + escapes, "escape count"},
                                         {U32(4) + symbols.substr(0, 1), "too short"}}) {
    const absl::Status status =
        DecodeDepth(DepthCodec::kZstdDelta, PackedPayload(5, 1, param, bad.content), 5, 1, &out);
    EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss) << bad.why << ": " << status;
    EXPECT_THAT(status.message(), HasSubstr(bad.why));
  }
  // A body whose checksum does not match.
  std::string damaged = PackedPayload(5, 1, param, U32(4) + symbols + escapes);
  damaged.back() = static_cast<char>(damaged.back() ^ 1);
  EXPECT_THAT(DecodeDepth(DepthCodec::kZstdDelta, damaged, 5, 1, &out).message(), HasSubstr("checksum"));
  // The raw bit is only defined for kPacked.
  EXPECT_THAT(DecodeDepth(DepthCodec::kZstdDelta, PackedPayload(5, 1, 0x01 | 0x80, ""), 5, 1, &out).message(),
              HasSubstr("unknown parameter byte"));
}

TEST(FrameCodecTest, RvlMatchesTheFormatOfThePaper) {
  // 2 zeros, then 3 non-zero pixels 5, 6, 4: numbers 2, 3, zz(5)=10, zz(1)=2,
  // zz(-2)=3, then a final zero run of 1 and an empty non-zero run: 1, 0.
  // Nibbles: 2 | 3 | 10 = 0b1010 -> value bits 010 with continuation, then 001
  // -> nibbles 0xA, 0x1 | 2 | 3 | 1 | 0 -> 8 nibbles.
  const std::vector<uint16_t> pixels = {0, 0, 5, 6, 4, 0};
  auto bytes = EncodeDepth(DepthCodec::kRvl, pixels.data(), 6, 1);
  ASSERT_TRUE(bytes.ok());
  ASSERT_EQ(bytes->size(), internal::kDepthHeaderSize + 4);
  const auto* body = reinterpret_cast<const unsigned char*>(bytes->data()) + internal::kDepthHeaderSize;
  const uint32_t word = body[0] | body[1] << 8 | body[2] << 16 | uint32_t{body[3]} << 24;
  EXPECT_EQ(word, 0x23A12310u);
}

TEST(FrameCodecTest, HeaderCarriesMagicVersionCodecAndSize) {
  const Image image = Scene(21, 13);
  for (DepthCodec codec : {DepthCodec::kRvl, DepthCodec::kZstdDelta}) {
    auto bytes = EncodeDepth(codec, image.pixels.data(), image.width, image.height);
    ASSERT_TRUE(bytes.ok());
    EXPECT_EQ(bytes->substr(0, 4), "RGBD");
    EXPECT_EQ((*bytes)[4], 1);
    EXPECT_EQ((*bytes)[5], static_cast<char>(codec));
    EXPECT_EQ(static_cast<unsigned char>((*bytes)[8]), 21);
    EXPECT_EQ(static_cast<unsigned char>((*bytes)[12]), 13);
  }
}

TEST(FrameCodecTest, RejectsWrongSizeBeforeDecoding) {
  const Image image = Scene(40, 30);
  std::vector<uint16_t> out;
  for (DepthCodec codec : kAllDepthCodecs) {
    auto bytes = EncodeDepth(codec, image.pixels.data(), 40, 30);
    ASSERT_TRUE(bytes.ok());
    for (auto [w, h] : {std::pair{30, 40}, {40, 31}, {39, 30}, {640, 480}, {1, 1}}) {
      const absl::Status status = DecodeDepth(codec, *bytes, w, h, &out);
      EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument)
          << DepthCodecName(codec) << " " << w << "x" << h << ": " << status;
    }
  }
}

TEST(FrameCodecTest, RejectsAPayloadOfAnotherCodec) {
  const Image image = Scene(16, 16);
  std::vector<uint16_t> out;
  for (DepthCodec encoded_as : kAllDepthCodecs) {
    auto bytes = EncodeDepth(encoded_as, image.pixels.data(), 16, 16);
    ASSERT_TRUE(bytes.ok());
    for (DepthCodec decoded_as : kAllDepthCodecs) {
      if (decoded_as == encoded_as) continue;
      EXPECT_FALSE(DecodeDepth(decoded_as, *bytes, 16, 16, &out).ok())
          << DepthCodecName(encoded_as) << " as " << DepthCodecName(decoded_as);
    }
  }
}

TEST(FrameCodecTest, RejectsEveryTruncationAndTrailingBytes) {
  const Image image = Scene(29, 17);
  std::vector<uint16_t> out;
  for (DepthCodec codec : kAllDepthCodecs) {
    auto bytes = EncodeDepth(codec, image.pixels.data(), 29, 17);
    ASSERT_TRUE(bytes.ok());
    for (size_t length = 0; length < bytes->size(); ++length) {
      const absl::Status status = DecodeDepth(codec, std::string_view(*bytes).substr(0, length), 29, 17, &out);
      EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss)
          << DepthCodecName(codec) << " truncated to " << length << " of " << bytes->size() << ": " << status;
    }
    for (const std::string& tail : {std::string(1, '\0'), std::string(4, '\0'), std::string("xyz!")}) {
      const absl::Status status = DecodeDepth(codec, *bytes + tail, 29, 17, &out);
      EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss)
          << DepthCodecName(codec) << " with " << tail.size() << " extra bytes: " << status;
    }
  }
}

TEST(FrameCodecTest, RejectsDamagedHeaders) {
  const Image image = Scene(24, 12);
  std::vector<uint16_t> out;
  for (DepthCodec codec : {DepthCodec::kRvl, DepthCodec::kZstdDelta}) {
    auto bytes = EncodeDepth(codec, image.pixels.data(), 24, 12);
    ASSERT_TRUE(bytes.ok());
    for (int offset : {0, 3, 4, 5, 6, 7, 8, 11, 12, 15}) {
      std::string damaged = *bytes;
      damaged[offset] = static_cast<char>(damaged[offset] ^ 0x40);
      const absl::Status status = DecodeDepth(codec, damaged, 24, 12, &out);
      EXPECT_FALSE(status.ok()) << DepthCodecName(codec) << " header byte " << offset;
    }
  }
}

TEST(FrameCodecTest, ZstdDeltaNeverDecodesACorruptBodyToAWrongImage) {
  // zstd's content checksum: a damaged body either fails or (where the damaged
  // bits were unused) still decodes to the original image, never to another
  // one.
  const auto frames = testdata::LoadTumDepth(1);
  ASSERT_EQ(frames.size(), 1u);
  const auto& frame = frames[0];
  auto bytes = EncodeDepth(DepthCodec::kZstdDelta, frame.pixels.data(), frame.width, frame.height);
  ASSERT_TRUE(bytes.ok());
  std::vector<uint16_t> out;
  std::mt19937_64 rng(7);
  int failed = 0;
  for (int trial = 0; trial < 100; ++trial) {
    std::string damaged = *bytes;
    const size_t at = internal::kDepthHeaderSize + rng() % (damaged.size() - internal::kDepthHeaderSize);
    damaged[at] = static_cast<char>(damaged[at] ^ (1 << (rng() % 8)));
    const absl::Status status = DecodeDepth(DepthCodec::kZstdDelta, damaged, frame.width, frame.height, &out);
    if (status.ok()) {
      EXPECT_EQ(out, frame.pixels) << "bit flip at " << at << " decoded to another image";
    } else {
      EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss) << status;
      ++failed;
    }
  }
  EXPECT_GE(failed, 90);
}

std::string ZstdDeltaPayload(uint32_t width, uint32_t height, uint8_t param, const std::string& content,
                             bool declare_size) {
  std::string out;
  internal::AppendDepthHeader({DepthCodec::kZstdDelta, param, width, height}, &out);
  std::string frame(ZSTD_compressBound(content.size()), '\0');
  ZSTD_CCtx* cctx = ZSTD_createCCtx();
  ZSTD_CCtx_setParameter(cctx, ZSTD_c_contentSizeFlag, declare_size ? 1 : 0);
  const size_t n = ZSTD_compress2(cctx, frame.data(), frame.size(), content.data(), content.size());
  ZSTD_freeCCtx(cctx);
  frame.resize(n);
  return out + frame;
}

TEST(FrameCodecTest, ZstdDeltaRefusesDecompressionBombs) {
  std::vector<uint16_t> out;
  const std::string huge(64 << 20,
                         '\0');  // 64 MiB of zeros: a few KiB compressed
  const std::string bomb = ZstdDeltaPayload(64, 48, 0x01, huge, /*declare_size=*/true);
  ASSERT_LT(bomb.size(), 64u << 10);
  absl::Status status = DecodeDepth(DepthCodec::kZstdDelta, bomb, 64, 48, &out);
  EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss) << status;
  EXPECT_THAT(status.message(), HasSubstr("content bytes"));
  // Without a declared size, even of the right amount of data.
  const std::string undeclared = ZstdDeltaPayload(64, 48, 0x01, std::string(64 * 48 * 2, '\0'), /*declare_size=*/false);
  status = DecodeDepth(DepthCodec::kZstdDelta, undeclared, 64, 48, &out);
  EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss) << status;
  // The right declared size decodes (all residuals zero: a flat image of
  // zeros).
  const std::string flat = ZstdDeltaPayload(64, 48, 0x01, std::string(64 * 48 * 2, '\0'), /*declare_size=*/true);
  ASSERT_TRUE(DecodeDepth(DepthCodec::kZstdDelta, flat, 64, 48, &out).ok());
  EXPECT_EQ(out, std::vector<uint16_t>(64 * 48, 0));
}

TEST(FrameCodecTest, ZstdDeltaRejectsBadPalettes) {
  std::vector<uint16_t> out;
  const uint8_t param = 0x01 | 0x20;  // up predictor, planes, palette
  const size_t n = 8 * 4;
  auto content = [&](uint32_t k, const std::vector<uint16_t>& deltas, uint16_t index_residual) {
    std::string c(4, '\0');
    for (int i = 0; i < 4; ++i) c[i] = static_cast<char>(k >> (8 * i));
    for (uint16_t d : deltas) c.push_back(static_cast<char>(d & 0xff));
    for (uint16_t d : deltas) c.push_back(static_cast<char>(d >> 8));
    std::string residuals(2 * n, '\0');
    residuals[0] = static_cast<char>(index_residual);  // first pixel's zig-zag index
    return c + residuals;
  };
  // A valid palette {100, 200}: the first pixel has index 1 (zig-zag 2), the
  // rest predict it.
  ASSERT_TRUE(
      DecodeDepth(DepthCodec::kZstdDelta, ZstdDeltaPayload(8, 4, param, content(2, {100, 100}, 2), true), 8, 4, &out)
          .ok());
  EXPECT_EQ(out, std::vector<uint16_t>(n, 200));
  struct Bad {
    uint32_t k;
    std::vector<uint16_t> deltas;
    uint16_t residual;
    const char* why;
  };
  for (const Bad& bad : std::vector<Bad>{{2, {100, 0}, 0, "not increasing"},
                                         {2, {65000, 1000}, 0, "exceeds 16 bits"},
                                         {2, {100, 100}, 4, "outside its palette"},
                                         {0, {}, 0, "palette of 0"},
                                         {3, {1, 1}, 0, "palette of 3"},
                                         {33, std::vector<uint16_t>(33, 1), 0, "content bytes"}}) {
    const absl::Status status =
        DecodeDepth(DepthCodec::kZstdDelta,
                    ZstdDeltaPayload(8, 4, param, content(bad.k, bad.deltas, bad.residual), true), 8, 4, &out);
    EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss) << bad.why << ": " << status;
    EXPECT_THAT(status.message(), HasSubstr(bad.why));
  }
}

// A PNG built by hand, so that its chunks can be made wrong on purpose.
void AppendChunk(const char* type, const std::string& data, std::string* png) {
  auto put32 = [png](uint32_t v) {
    for (int i = 3; i >= 0; --i) png->push_back(static_cast<char>(v >> (8 * i)));
  };
  put32(static_cast<uint32_t>(data.size()));
  const std::string body = std::string(type, 4) + data;
  png->append(body);
  put32(static_cast<uint32_t>(crc32(0, reinterpret_cast<const Bytef*>(body.data()), static_cast<uInt>(body.size()))));
}

std::string HandmadePng16(uint32_t width, uint32_t height, uint32_t data_rows) {
  std::string png = "\x89PNG\r\n\x1a\n";
  std::string ihdr;
  for (uint32_t v : {width, height}) {
    for (int i = 3; i >= 0; --i) ihdr.push_back(static_cast<char>(v >> (8 * i)));
  }
  ihdr += std::string("\x10\x00\x00\x00\x00",
                      5);  // 16-bit, grey, deflate, filter 0, no interlace
  AppendChunk("IHDR", ihdr, &png);
  const std::string raw(static_cast<size_t>(data_rows) * (1 + 2 * width), '\0');
  std::string z(compressBound(static_cast<uLong>(raw.size())), '\0');
  uLongf z_size = static_cast<uLongf>(z.size());
  compress2(reinterpret_cast<Bytef*>(z.data()), &z_size, reinterpret_cast<const Bytef*>(raw.data()),
            static_cast<uLong>(raw.size()), 9);
  z.resize(z_size);
  AppendChunk("IDAT", z, &png);
  AppendChunk("IEND", "", &png);
  return png;
}

TEST(FrameCodecTest, Png16ChecksSizeAndRefusesExtraImageData) {
  std::vector<uint16_t> out;
  ASSERT_TRUE(DecodeDepth(DepthCodec::kPng16, HandmadePng16(32, 8, 8), 32, 8, &out).ok());
  EXPECT_EQ(out, std::vector<uint16_t>(32 * 8, 0));
  // 8 rows declared, 8000 rows of data: the reader stops at the image's size
  // and fails.
  absl::Status status = DecodeDepth(DepthCodec::kPng16, HandmadePng16(32, 8, 8000), 32, 8, &out);
  EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss) << status;
  status = DecodeDepth(DepthCodec::kPng16, HandmadePng16(32, 8, 4), 32, 8, &out);
  EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss) << status;
  // A huge declared size is refused from IHDR alone.
  status = DecodeDepth(DepthCodec::kPng16, HandmadePng16(1000000, 1000000, 1), 32, 8, &out);
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << status;
  status = DecodeDepth(DepthCodec::kPng16, HandmadePng16(33, 8, 8), 32, 8, &out);
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << status;
}

TEST(FrameCodecTest, Png16RejectsCrcErrorsAndOtherPixelFormats) {
  const Image image = Scene(31, 9);
  auto bytes = EncodeDepth(DepthCodec::kPng16, image.pixels.data(), 31, 9);
  ASSERT_TRUE(bytes.ok());
  std::vector<uint16_t> out;
  std::string damaged = *bytes;
  damaged[damaged.size() - 20] ^= 0x01;  // inside IDAT (IEND is the last 12 bytes)
  EXPECT_EQ(DecodeDepth(DepthCodec::kPng16, damaged, 31, 9, &out).code(), absl::StatusCode::kDataLoss);
  // An 8-bit grey PNG of the right size is not a depth image.
  cv::Mat gray8(9, 31, CV_8UC1, cv::Scalar(7));
  std::vector<uchar> png8;
  ASSERT_TRUE(cv::imencode(".png", gray8, png8));
  const absl::Status status = DecodeDepth(DepthCodec::kPng16, std::string(png8.begin(), png8.end()), 31, 9, &out);
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << status;
}

TEST(FrameCodecTest, RejectsBadArguments) {
  const std::vector<uint16_t> pixels(16, 1);
  std::vector<uint16_t> out;
  for (DepthCodec codec : kAllDepthCodecs) {
    EXPECT_EQ(EncodeDepth(codec, pixels.data(), 0, 4).status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_EQ(EncodeDepth(codec, nullptr, 4, 4).status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_EQ(EncodeDepth(codec, pixels.data(), 70000, 1).status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_EQ(DecodeDepth(codec, "x", -1, 4, &out).code(), absl::StatusCode::kInvalidArgument);
    EXPECT_EQ(DecodeDepth(codec, "x", 60000, 60000, &out).code(), absl::StatusCode::kInvalidArgument);
  }
  EXPECT_EQ(EncodeDepth(static_cast<DepthCodec>(9), pixels.data(), 4, 4).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(DecodeDepth(static_cast<DepthCodec>(0), "x", 4, 4, &out).code(), absl::StatusCode::kInvalidArgument);
}

TEST(FrameCodecTest, Xxh64MatchesTheReferenceValues) {
  // XXH64 test vectors with seed 0 (the empty string and "abc").
  EXPECT_EQ(Xxh64(""), 0xEF46DB3751D8E999ull);
  EXPECT_EQ(Xxh64("abc"), 0x44BC2CF5AD770999ull);
  EXPECT_NE(Xxh64("abd"), Xxh64("abc"));
}

// ---- Colour validation
// -------------------------------------------------------------------

std::string ReadFile(const std::string& path) {
  const cv::Mat raw = cv::imread(path, cv::IMREAD_UNCHANGED);  // only to check it exists
  FILE* f = std::fopen(path.c_str(), "rb");
  std::string bytes;
  if (f == nullptr || raw.empty()) return bytes;
  char buffer[1 << 16];
  size_t n = 0;
  while ((n = std::fread(buffer, 1, sizeof(buffer), f)) > 0) bytes.append(buffer, n);
  std::fclose(f);
  return bytes;
}

std::string Encode(const cv::Mat& image, const std::string& ext, std::vector<int> params = {}) {
  std::vector<uchar> buffer;
  if (!cv::imencode(ext, image, buffer, params)) return {};
  return std::string(buffer.begin(), buffer.end());
}

class ColorTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto paths = testdata::TumColorPaths();
    ASSERT_FALSE(paths.empty()) << "no TUM colour frames under ../shared/data";
    png_ = ReadFile(paths[0]);
    ASSERT_FALSE(png_.empty());
    bgr_ = cv::imread(paths[0], cv::IMREAD_COLOR);
    ASSERT_EQ(bgr_.type(), CV_8UC3);
    jpeg_ = Encode(bgr_, ".jpg", {cv::IMWRITE_JPEG_QUALITY, 90});
    ASSERT_FALSE(jpeg_.empty());
  }
  cv::Mat bgr_;
  std::string png_;   // the dataset's own PNG file (passthrough)
  std::string jpeg_;  // OpenCV's JPEG of it
};

TEST_F(ColorTest, AcceptsRealJpegAndPngAndDecodesThemLikeOpenCv) {
  auto info = ValidateColor(ColorCodec::kPng, png_, 640, 480);
  ASSERT_TRUE(info.ok()) << info.status();
  EXPECT_EQ(info->width, 640);
  EXPECT_EQ(info->height, 480);
  EXPECT_EQ(info->channels, 3);
  info = ValidateColor(ColorCodec::kJpeg, jpeg_, 640, 480);
  ASSERT_TRUE(info.ok()) << info.status();

  std::vector<uint8_t> pixels(640 * 480 * 3);
  ASSERT_TRUE(DecodeColorInto(ColorCodec::kPng, png_, 640, 480, pixels.data()).ok());
  EXPECT_EQ(0, std::memcmp(pixels.data(), bgr_.data, pixels.size()));
  ASSERT_TRUE(DecodeColorInto(ColorCodec::kJpeg, jpeg_, 640, 480, pixels.data()).ok());
  const cv::Mat from_opencv =
      cv::imdecode(cv::Mat(1, static_cast<int>(jpeg_.size()), CV_8UC1, jpeg_.data()), cv::IMREAD_COLOR);
  const cv::Mat ours(480, 640, CV_8UC3, pixels.data());
  EXPECT_LE(cv::norm(ours, from_opencv, cv::NORM_INF), 1.0);

  const std::string progressive = Encode(bgr_, ".jpg", {cv::IMWRITE_JPEG_QUALITY, 75, cv::IMWRITE_JPEG_PROGRESSIVE, 1});
  EXPECT_TRUE(ValidateColor(ColorCodec::kJpeg, progressive, 640, 480).ok());
}

TEST_F(ColorTest, DetectsTheCodecFromTheSignature) {
  EXPECT_EQ(*DetectColorCodec(png_), ColorCodec::kPng);
  EXPECT_EQ(*DetectColorCodec(jpeg_), ColorCodec::kJpeg);
  EXPECT_FALSE(DetectColorCodec("GIF89a").ok());
  EXPECT_FALSE(DetectColorCodec("").ok());
}

TEST_F(ColorTest, RejectsWrongSizeCodecAndChannels) {
  for (ColorCodec codec : {ColorCodec::kJpeg, ColorCodec::kPng}) {
    const std::string& bytes = codec == ColorCodec::kJpeg ? jpeg_ : png_;
    EXPECT_EQ(ValidateColor(codec, bytes, 640, 479).status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_EQ(ValidateColor(codec, bytes, 320, 240).status().code(), absl::StatusCode::kInvalidArgument);
  }
  EXPECT_FALSE(ValidateColor(ColorCodec::kJpeg, png_, 640, 480).ok());
  EXPECT_FALSE(ValidateColor(ColorCodec::kPng, jpeg_, 640, 480).ok());
  cv::Mat gray;
  cv::extractChannel(bgr_, gray, 1);
  EXPECT_EQ(ValidateColor(ColorCodec::kJpeg, Encode(gray, ".jpg"), 640, 480).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ValidateColor(ColorCodec::kPng, Encode(gray, ".png"), 640, 480).status().code(),
            absl::StatusCode::kInvalidArgument);
  cv::Mat bgra;
  cv::Mat channels[] = {gray, gray, gray, gray};
  cv::merge(channels, 4, bgra);
  EXPECT_EQ(ValidateColor(ColorCodec::kPng, Encode(bgra, ".png"), 640, 480).status().code(),
            absl::StatusCode::kInvalidArgument);
  cv::Mat bgr16;
  bgr_.convertTo(bgr16, CV_16UC3, 256.0);
  EXPECT_EQ(ValidateColor(ColorCodec::kPng, Encode(bgr16, ".png"), 640, 480).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST_F(ColorTest, RejectsTruncatedImages) {
  for (ColorCodec codec : {ColorCodec::kJpeg, ColorCodec::kPng}) {
    const std::string& bytes = codec == ColorCodec::kJpeg ? jpeg_ : png_;
    for (size_t length : {size_t{0}, size_t{2}, size_t{10}, size_t{100}, bytes.size() / 3, bytes.size() / 2,
                          bytes.size() - 100, bytes.size() - 2, bytes.size() - 1}) {
      const auto result = ValidateColor(codec, std::string_view(bytes).substr(0, length), 640, 480);
      EXPECT_EQ(result.status().code(), absl::StatusCode::kDataLoss)
          << ColorCodecName(codec) << " truncated to " << length << ": " << result.status();
    }
  }
}

TEST_F(ColorTest, RejectsCorruptImagesAndTrailingBytes) {
  // PNG: any flipped bit in a chunk fails its CRC.
  for (size_t at : {size_t{40}, png_.size() / 2, png_.size() - 30}) {
    std::string damaged = png_;
    damaged[at] ^= 0x10;
    EXPECT_EQ(ValidateColor(ColorCodec::kPng, damaged, 640, 480).status().code(), absl::StatusCode::kDataLoss)
        << "PNG byte " << at;
  }
  // JPEG: a run of 0xFF in the entropy-coded data is a broken marker sequence.
  std::string damaged = jpeg_;
  std::memset(damaged.data() + damaged.size() / 2, 0xff, 64);
  EXPECT_EQ(ValidateColor(ColorCodec::kJpeg, damaged, 640, 480).status().code(), absl::StatusCode::kDataLoss);
  // JPEG: a destroyed Huffman table segment.
  damaged = jpeg_;
  const size_t dht = damaged.find("\xff\xc4");
  ASSERT_NE(dht, std::string::npos);
  std::memset(damaged.data() + dht + 4, 0xee, 40);
  EXPECT_FALSE(ValidateColor(ColorCodec::kJpeg, damaged, 640, 480).ok());
  // Both: bytes after the end of the image.
  EXPECT_EQ(ValidateColor(ColorCodec::kJpeg, jpeg_ + "junk", 640, 480).status().code(), absl::StatusCode::kDataLoss);
  EXPECT_EQ(ValidateColor(ColorCodec::kPng, png_ + "junk", 640, 480).status().code(), absl::StatusCode::kDataLoss);
  EXPECT_FALSE(ValidateColor(ColorCodec::kJpeg, "\xff\xd8\xff\xe0garbage", 640, 480).ok());
}

}  // namespace
}  // namespace rgbd::codec
