// Depth codec benchmark on the real TUM fr1/rpy depth frames (../shared/data).
//
// For each codec variant: BM_Encode/<variant> and BM_Decode/<variant>; one
// iteration encodes or decodes one frame (cycling through all frames).
// Counters:
//   ratio  raw 16-bit bytes / compressed bytes, over all frames
//   MBps   raw (decoded) megabytes (1e6 bytes) per second of the iteration's
//   work bytes_per_frame  mean compressed size
// Run from the repository root (docs/benchmarks.md, "Frame codec", has the
// command and table):
//   build/bench/codec_benchmark --benchmark_repetitions=5
//   --benchmark_report_aggregates_only=true
#include <benchmark/benchmark.h>

#include <functional>
#include <map>
#include <memory>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/codec/codec_test_data.h"
#include "common/codec/frame_codec.h"
#include "common/codec/internal/codecs.h"

namespace rgbd::codec {
namespace {

using testdata::DepthImage;

const std::vector<DepthImage>& Frames() {
  static const auto* frames = new std::vector<DepthImage>(testdata::LoadTumDepth());
  return *frames;
}

struct Variant {
  std::string name;
  std::function<std::string(const DepthImage&)> encode;  // empty string on failure
  std::function<bool(const std::string&, const DepthImage&, std::vector<uint16_t>*)> decode;
};

cv::Mat AsMat(const DepthImage& image) {
  return cv::Mat(image.height, image.width, CV_16UC1, const_cast<uint16_t*>(image.pixels.data()));
}

Variant OpenCvPng(const std::string& name, std::vector<int> params) {
  return Variant{name,
                 [params](const DepthImage& image) {
                   std::vector<uchar> buffer;
                   if (!cv::imencode(".png", AsMat(image), buffer, params)) return std::string();
                   return std::string(buffer.begin(), buffer.end());
                 },
                 [](const std::string& bytes, const DepthImage& image, std::vector<uint16_t>* out) {
                   const cv::Mat wrapped(1, static_cast<int>(bytes.size()), CV_8UC1, const_cast<char*>(bytes.data()));
                   cv::Mat decoded = cv::imdecode(wrapped, cv::IMREAD_UNCHANGED);
                   if (decoded.type() != CV_16UC1 || decoded.cols != image.width || decoded.rows != image.height) {
                     return false;
                   }
                   out->assign(decoded.ptr<uint16_t>(), decoded.ptr<uint16_t>() + decoded.total());
                   return true;
                 }};
}

Variant Ours(const std::string& name, std::function<absl::StatusOr<std::string>(const DepthImage&)> encode,
             DepthCodec codec) {
  return Variant{name,
                 [encode](const DepthImage& image) {
                   auto bytes = encode(image);
                   return bytes.ok() ? *std::move(bytes) : std::string();
                 },
                 [codec](const std::string& bytes, const DepthImage& image, std::vector<uint16_t>* out) {
                   return DecodeDepth(codec, bytes, image.width, image.height, out).ok();
                 }};
}

// zstd_delta_<predictor>_<layout>[_palette]_<l<zstd level> | raw>.
Variant ZstdVariant(internal::Predictor predictor, internal::ResidualLayout layout, bool palette, int level,
                    bool packed_zstd = true) {
  static const char* kPredictorNames[] = {"left", "up", "avg", "med"};
  static const char* kLayoutNames[] = {"_planes", "_interleaved", "_packed"};
  const internal::ZstdDeltaOptions options{predictor, layout, palette, level, packed_zstd};
  const bool raw = layout == internal::ResidualLayout::kPacked && !packed_zstd;
  return Ours(
      absl::StrCat("zstd_delta_", kPredictorNames[static_cast<int>(predictor)], kLayoutNames[static_cast<int>(layout)],
                   palette ? "_palette" : "", raw ? "_raw" : absl::StrCat("_l", level)),
      [options](const DepthImage& image) {
        return internal::EncodeZstdDelta(image.pixels.data(), image.width, image.height, options);
      },
      DepthCodec::kZstdDelta);
}

Variant Png16Variant(int zlib_level, bool filter_up) {
  const internal::Png16Options options{zlib_level, filter_up};
  return Ours(
      absl::StrCat("png16_libpng_l", zlib_level, filter_up ? "_up" : "_adaptive"),
      [options](const DepthImage& image) {
        return internal::EncodePng16(image.pixels.data(), image.width, image.height, options);
      },
      DepthCodec::kPng16);
}

std::vector<Variant> Variants() {
  using internal::Predictor;
  using internal::ResidualLayout;
  std::vector<Variant> variants;
  variants.push_back(OpenCvPng("png16_opencv_default", {}));
  variants.push_back(OpenCvPng("png16_opencv_fast", {cv::IMWRITE_PNG_COMPRESSION, 1}));
  variants.push_back(Png16Variant(1, true));
  variants.push_back(Png16Variant(6, false));
  variants.push_back(Ours(
      "rvl",
      [](const DepthImage& image) {
        return EncodeDepth(DepthCodec::kRvl, image.pixels.data(), image.width, image.height);
      },
      DepthCodec::kRvl));
  variants.push_back(Ours(
      "zstd_delta_default",
      [](const DepthImage& image) {
        return EncodeDepth(DepthCodec::kZstdDelta, image.pixels.data(), image.width, image.height);
      },
      DepthCodec::kZstdDelta));
  // The choice of predictor, palette and layout at level 1, then of the level.
  for (Predictor predictor : {Predictor::kLeft, Predictor::kUp, Predictor::kAverage, Predictor::kMed}) {
    for (bool palette : {false, true}) {
      variants.push_back(ZstdVariant(predictor, ResidualLayout::kPlanes, palette, 1));
    }
  }
  variants.push_back(ZstdVariant(Predictor::kUp, ResidualLayout::kInterleaved, true, 1));
  for (int level : {-5, -1, 2, 3, 6, 9}) {
    variants.push_back(ZstdVariant(Predictor::kUp, ResidualLayout::kPlanes, true, level));
  }
  variants.push_back(ZstdVariant(Predictor::kMed, ResidualLayout::kPlanes, true, 3));
  // The packed 2-bit layout (the default since it was measured), raw and with
  // zstd on top.
  for (Predictor predictor : {Predictor::kLeft, Predictor::kUp, Predictor::kMed}) {
    variants.push_back(ZstdVariant(predictor, ResidualLayout::kPacked, true, 0, false));
  }
  variants.push_back(ZstdVariant(Predictor::kUp, ResidualLayout::kPacked, false, 0, false));
  for (int level : {-5, -1, 1, 3}) {
    variants.push_back(ZstdVariant(Predictor::kUp, ResidualLayout::kPacked, true, level));
  }
  return variants;
}

// Every frame of a variant encoded once, checked to decode exactly.
struct Encoded {
  std::vector<std::string> payloads;
  double raw_bytes = 0;
  double compressed_bytes = 0;
  std::string error;
};

const Encoded& EncodeAll(const Variant& variant) {
  static auto* cache = new std::map<std::string, std::unique_ptr<Encoded>>();
  auto& slot = (*cache)[variant.name];
  if (slot) return *slot;
  slot = std::make_unique<Encoded>();
  std::vector<uint16_t> decoded;
  for (const DepthImage& image : Frames()) {
    std::string bytes = variant.encode(image);
    if (bytes.empty() || !variant.decode(bytes, image, &decoded) || decoded != image.pixels) {
      slot->error = absl::StrCat(variant.name, " does not round-trip ", image.name);
      break;
    }
    slot->raw_bytes += 2.0 * image.pixels.size();
    slot->compressed_bytes += static_cast<double>(bytes.size());
    slot->payloads.push_back(std::move(bytes));
  }
  return *slot;
}

bool Prepare(benchmark::State& state, const Variant& variant, const Encoded** encoded) {
  if (Frames().empty()) {
    state.SkipWithError("no depth frames under ../shared/data (run from the repository root)");
    return false;
  }
  *encoded = &EncodeAll(variant);
  if (!(*encoded)->error.empty()) {
    state.SkipWithError((*encoded)->error.c_str());
    return false;
  }
  return true;
}

void SetCounters(benchmark::State& state, const Encoded& encoded, double raw_bytes_done) {
  state.counters["ratio"] = encoded.raw_bytes / encoded.compressed_bytes;
  state.counters["bytes_per_frame"] = encoded.compressed_bytes / static_cast<double>(encoded.payloads.size());
  state.counters["MBps"] = benchmark::Counter(raw_bytes_done / 1e6, benchmark::Counter::kIsRate);
}

void BM_Encode(benchmark::State& state, const Variant& variant) {
  const Encoded* encoded = nullptr;
  if (!Prepare(state, variant, &encoded)) return;
  const auto& frames = Frames();
  size_t i = 0;
  double raw = 0;
  for (auto _ : state) {
    const DepthImage& image = frames[i];
    std::string bytes = variant.encode(image);
    benchmark::DoNotOptimize(bytes.data());
    raw += 2.0 * image.pixels.size();
    i = (i + 1) % frames.size();
  }
  SetCounters(state, *encoded, raw);
}

void BM_Decode(benchmark::State& state, const Variant& variant) {
  const Encoded* encoded = nullptr;
  if (!Prepare(state, variant, &encoded)) return;
  const auto& frames = Frames();
  std::vector<uint16_t> decoded;
  size_t i = 0;
  double raw = 0;
  for (auto _ : state) {
    if (!variant.decode(encoded->payloads[i], frames[i], &decoded)) {
      state.SkipWithError("decode failed");
      break;
    }
    benchmark::DoNotOptimize(decoded.data());
    raw += 2.0 * frames[i].pixels.size();
    i = (i + 1) % frames.size();
  }
  SetCounters(state, *encoded, raw);
}

const bool kRegistered = [] {
  for (const Variant& variant : Variants()) {
    benchmark::RegisterBenchmark(("BM_Encode/" + variant.name).c_str(), BM_Encode, variant)
        ->Unit(benchmark::kMillisecond);
    benchmark::RegisterBenchmark(("BM_Decode/" + variant.name).c_str(), BM_Decode, variant)
        ->Unit(benchmark::kMillisecond);
  }
  return true;
}();

}  // namespace
}  // namespace rgbd::codec

BENCHMARK_MAIN();
