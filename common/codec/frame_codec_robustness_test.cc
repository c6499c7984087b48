// Fuzz-style robustness of every decoder: random mutations (bit flips, byte
// overwrites, truncations, insertions, duplicated and deleted spans, header
// fields set at random) of valid payloads, with a fixed seed and a bounded
// number of iterations. Each mutated payload must either decode to an image of
// exactly the expected size or fail with kDataLoss or kInvalidArgument;
// out-of-bounds access is caught by the sanitizer build (RGBD_SANITIZE=ON).
#include <gtest/gtest.h>

#include <cstring>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <random>
#include <string>
#include <vector>

#include "common/codec/codec_test_data.h"
#include "common/codec/frame_codec.h"
#include "common/codec/internal/codecs.h"

namespace rgbd::codec {
namespace {

class Mutator {
 public:
  explicit Mutator(uint64_t seed) : rng_(seed) {}

  std::string Mutate(const std::string& input) {
    std::string out = input;
    const int steps = 1 + static_cast<int>(rng_() % 4);
    for (int s = 0; s < steps; ++s) Step(&out);
    return out;
  }

 private:
  size_t Below(size_t n) { return n == 0 ? 0 : rng_() % n; }

  void Step(std::string* s) {
    switch (rng_() % 8) {
      case 0:  // flip one bit
        if (!s->empty()) (*s)[Below(s->size())] ^= static_cast<char>(1 << Below(8));
        break;
      case 1:  // overwrite a byte
        if (!s->empty()) (*s)[Below(s->size())] = static_cast<char>(rng_());
        break;
      case 2:  // truncate
        s->resize(Below(s->size() + 1));
        break;
      case 3: {  // insert random bytes
        std::string bytes(1 + Below(16), '\0');
        for (auto& c : bytes) c = static_cast<char>(rng_());
        s->insert(Below(s->size() + 1), bytes);
        break;
      }
      case 4: {  // duplicate a span
        if (s->empty()) break;
        const size_t at = Below(s->size());
        const size_t length = 1 + Below(std::min<size_t>(64, s->size() - at));
        s->insert(Below(s->size() + 1), s->substr(at, length));
        break;
      }
      case 5: {  // delete a span
        if (s->empty()) break;
        const size_t at = Below(s->size());
        s->erase(at, 1 + Below(std::min<size_t>(64, s->size() - at)));
        break;
      }
      case 6:  // a header byte (the first 32 bytes hold every format's header)
        if (!s->empty()) (*s)[Below(std::min<size_t>(32, s->size()))] = static_cast<char>(rng_());
        break;
      default: {  // an interesting 32-bit value somewhere
        static constexpr uint32_t kValues[] = {0, 1, 0x7fffffff, 0xffffffff, 0x10000, 640, 480};
        if (s->size() < 4) break;
        const uint32_t v = kValues[Below(std::size(kValues))];
        std::memcpy(s->data() + Below(s->size() - 3), &v, 4);
        break;
      }
    }
  }

  std::mt19937_64 rng_;
};

struct Counts {
  int decoded = 0;
  int rejected = 0;
};

void FuzzDepth(DepthCodec codec, const std::string& valid, int width, int height, int iterations, uint64_t seed,
               Counts* counts) {
  Mutator mutator(seed);
  std::vector<uint16_t> out;
  for (int i = 0; i < iterations; ++i) {
    const std::string input = mutator.Mutate(valid);
    const absl::Status status = DecodeDepth(codec, input, width, height, &out);
    if (status.ok()) {
      ASSERT_EQ(out.size(), static_cast<size_t>(width) * height);
      ++counts->decoded;
    } else {
      ASSERT_TRUE(status.code() == absl::StatusCode::kDataLoss || status.code() == absl::StatusCode::kInvalidArgument)
          << DepthCodecName(codec) << " iteration " << i << ": " << status;
      ASSERT_FALSE(status.message().empty());
      ++counts->rejected;
    }
  }
}

std::vector<uint16_t> SmallScene(int width, int height) {
  std::vector<uint16_t> pixels(static_cast<size_t>(width) * height);
  for (int y = 0; y < height; ++y) {
    for (int x = 0; x < width; ++x) {
      pixels[static_cast<size_t>(y) * width + x] =
          (x + 2 * y) % 9 == 0 ? 0 : static_cast<uint16_t>(3000 + 40 * x - 17 * y);
    }
  }
  return pixels;
}

TEST(FrameCodecRobustnessTest, MutatedDepthPayloadsDecodeOrFailCleanly) {
  const int width = 23, height = 11;
  const auto pixels = SmallScene(width, height);
  for (DepthCodec codec : {DepthCodec::kRvl, DepthCodec::kZstdDelta, DepthCodec::kPng16}) {
    auto valid = EncodeDepth(codec, pixels.data(), width, height);
    ASSERT_TRUE(valid.ok());
    Counts counts;
    FuzzDepth(codec, *valid, width, height, 20000, 1234 + static_cast<int>(codec), &counts);
    // Most mutations must be caught; some (e.g. a flipped RVL delta bit) give
    // another image.
    EXPECT_GT(counts.rejected, counts.decoded) << DepthCodecName(codec);
    RecordProperty(std::string(DepthCodecName(codec)) + "_rejected", counts.rejected);
  }
  // Every zstd-delta variant (predictors, layout, palette, raw or zstd packed)
  // reads its own parameter byte.
  for (uint8_t predictor = 0; predictor < 4; ++predictor) {
    for (bool palette : {false, true}) {
      for (auto layout : {internal::ResidualLayout::kInterleaved, internal::ResidualLayout::kPacked}) {
        for (bool packed_zstd : {false, true}) {
          if (layout != internal::ResidualLayout::kPacked && !packed_zstd) continue;
          auto valid =
              internal::EncodeZstdDelta(pixels.data(), width, height,
                                        {static_cast<internal::Predictor>(predictor), layout, palette, 1, packed_zstd});
          ASSERT_TRUE(valid.ok());
          Counts counts;
          FuzzDepth(DepthCodec::kZstdDelta, *valid, width, height, 2000, 99 + predictor, &counts);
        }
      }
    }
  }
}

TEST(FrameCodecRobustnessTest, MutatedRealDepthFramesDecodeOrFailCleanly) {
  const auto frames = testdata::LoadTumDepth(1, 50);
  ASSERT_FALSE(frames.empty()) << "no TUM depth frames under ../shared/data";
  const auto& frame = frames[0];
  for (DepthCodec codec : {DepthCodec::kRvl, DepthCodec::kZstdDelta, DepthCodec::kPng16}) {
    auto valid = EncodeDepth(codec, frame.pixels.data(), frame.width, frame.height);
    ASSERT_TRUE(valid.ok());
    Counts counts;
    FuzzDepth(codec, *valid, frame.width, frame.height, 300, 77, &counts);
  }
}

TEST(FrameCodecRobustnessTest, MutatedColorPayloadsValidateOrFailCleanly) {
  // A small real crop keeps the iterations cheap.
  const auto paths = testdata::TumColorPaths();
  ASSERT_FALSE(paths.empty()) << "no TUM colour frames under ../shared/data";
  const cv::Mat crop = cv::imread(paths[0], cv::IMREAD_COLOR)(cv::Rect(200, 150, 48, 32)).clone();
  for (ColorCodec codec : {ColorCodec::kJpeg, ColorCodec::kPng}) {
    std::vector<uchar> buffer;
    ASSERT_TRUE(cv::imencode(codec == ColorCodec::kJpeg ? ".jpg" : ".png", crop, buffer));
    const std::string valid(buffer.begin(), buffer.end());
    ASSERT_TRUE(ValidateColor(codec, valid, crop.cols, crop.rows).ok());
    Mutator mutator(555 + static_cast<int>(codec));
    std::vector<uint8_t> bgr(crop.total() * 3);
    int rejected = 0;
    for (int i = 0; i < 5000; ++i) {
      const std::string input = mutator.Mutate(valid);
      const absl::Status status = DecodeColorInto(codec, input, crop.cols, crop.rows, i % 2 ? bgr.data() : nullptr);
      if (!status.ok()) {
        ASSERT_TRUE(status.code() == absl::StatusCode::kDataLoss || status.code() == absl::StatusCode::kInvalidArgument)
            << ColorCodecName(codec) << " iteration " << i << ": " << status;
        ++rejected;
      }
    }
    EXPECT_GT(rejected, 2500) << ColorCodecName(codec);
  }
}

}  // namespace
}  // namespace rgbd::codec
