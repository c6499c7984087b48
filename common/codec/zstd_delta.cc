// kZstdDelta: zstd over the zig-zag residual of a causal per-pixel predictor.
//
// Parameter byte of the header: bits 0-3 the Predictor, bit 4 the ResidualLayout. The zstd frame
// must declare its content size, which must be exactly 2 * width * height bytes; it is then
// decompressed into a buffer of exactly that size, so a payload can never expand beyond the
// image (no decompression bomb).
#include <zstd.h>

#include <algorithm>
#include <memory>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/codec/internal/codecs.h"

namespace rgbd::codec::internal {
namespace {

struct CctxDeleter {
  void operator()(ZSTD_CCtx* c) const { ZSTD_freeCCtx(c); }
};
struct DctxDeleter {
  void operator()(ZSTD_DCtx* d) const { ZSTD_freeDCtx(d); }
};

// One context per thread: creating one costs more than compressing a small frame.
ZSTD_CCtx* ThreadCctx() {
  thread_local std::unique_ptr<ZSTD_CCtx, CctxDeleter> cctx(ZSTD_createCCtx());
  return cctx.get();
}
ZSTD_DCtx* ThreadDctx() {
  thread_local std::unique_ptr<ZSTD_DCtx, DctxDeleter> dctx(ZSTD_createDCtx());
  return dctx.get();
}

inline uint16_t ZigZag(uint16_t value, uint16_t prediction) {
  const int16_t r = static_cast<int16_t>(static_cast<uint16_t>(value - prediction));
  return static_cast<uint16_t>((static_cast<uint16_t>(r) << 1) ^ static_cast<uint16_t>(r >> 15));
}
inline uint16_t UnZigZag(uint16_t code, uint16_t prediction) {
  const uint16_t r = static_cast<uint16_t>((code >> 1) ^ static_cast<uint16_t>(-(code & 1)));
  return static_cast<uint16_t>(prediction + r);
}

inline uint16_t Med(uint16_t a, uint16_t b, uint16_t c) {
  const uint16_t lo = std::min(a, b), hi = std::max(a, b);
  if (c >= hi) return lo;
  if (c <= lo) return hi;
  return static_cast<uint16_t>(a + b - c);
}

// Prediction of an interior pixel (x >= 1, y >= 1) at index i from its left, up and up-left
// neighbours; the first row predicts from the left, the first column from above.
template <Predictor kPredictor>
inline uint16_t PredictInterior(const uint16_t* img, size_t i, int width) {
  const uint16_t a = img[i - 1], b = img[i - width];
  switch (kPredictor) {
    case Predictor::kLeft: return a;
    case Predictor::kUp: return b;
    case Predictor::kAverage: return static_cast<uint16_t>((uint32_t{a} + b) >> 1);
    case Predictor::kMed: return Med(a, b, img[i - width - 1]);
  }
  return a;
}

// Calls visit(i, prediction) for every pixel in scan order; `img` must hold the true values of
// all pixels before i when visit(i, ...) is called (true when encoding, and when decoding as
// long as visit stores pixel i).
template <Predictor kPredictor, typename Visit>
inline void ForEachPrediction(const uint16_t* img, int width, int height, Visit&& visit) {
  visit(size_t{0}, uint16_t{0});
  for (int x = 1; x < width; ++x) visit(static_cast<size_t>(x), img[x - 1]);
  for (int y = 1; y < height; ++y) {
    const size_t row = static_cast<size_t>(y) * width;
    visit(row, img[row - width]);
    for (size_t i = row + 1; i < row + width; ++i) {
      visit(i, PredictInterior<kPredictor>(img, i, width));
    }
  }
}

// Writes the residual of every pixel: planes (low bytes, then high bytes) or interleaved LE.
template <Predictor kPredictor>
void Residuals(const uint16_t* img, int width, int height, ResidualLayout layout,
               unsigned char* out) {
  const size_t count = static_cast<size_t>(width) * height;
  if (layout == ResidualLayout::kPlanes) {
    ForEachPrediction<kPredictor>(img, width, height, [&](size_t i, uint16_t prediction) {
      const uint16_t code = ZigZag(img[i], prediction);
      out[i] = static_cast<unsigned char>(code);
      out[count + i] = static_cast<unsigned char>(code >> 8);
    });
  } else {
    ForEachPrediction<kPredictor>(img, width, height, [&](size_t i, uint16_t prediction) {
      const uint16_t code = ZigZag(img[i], prediction);
      out[2 * i] = static_cast<unsigned char>(code);
      out[2 * i + 1] = static_cast<unsigned char>(code >> 8);
    });
  }
}

template <Predictor kPredictor>
void Reconstruct(const unsigned char* residuals, int width, int height, ResidualLayout layout,
                 uint16_t* img) {
  const size_t count = static_cast<size_t>(width) * height;
  if (layout == ResidualLayout::kPlanes) {
    ForEachPrediction<kPredictor>(img, width, height, [&](size_t i, uint16_t prediction) {
      const uint16_t code = static_cast<uint16_t>(residuals[i] | (residuals[count + i] << 8));
      img[i] = UnZigZag(code, prediction);
    });
  } else {
    ForEachPrediction<kPredictor>(img, width, height, [&](size_t i, uint16_t prediction) {
      const uint16_t code = static_cast<uint16_t>(residuals[2 * i] | (residuals[2 * i + 1] << 8));
      img[i] = UnZigZag(code, prediction);
    });
  }
}

void ResidualsFor(Predictor predictor, const uint16_t* img, int width, int height,
                  ResidualLayout layout, unsigned char* out) {
  switch (predictor) {
    case Predictor::kLeft: return Residuals<Predictor::kLeft>(img, width, height, layout, out);
    case Predictor::kUp: return Residuals<Predictor::kUp>(img, width, height, layout, out);
    case Predictor::kAverage:
      return Residuals<Predictor::kAverage>(img, width, height, layout, out);
    case Predictor::kMed: return Residuals<Predictor::kMed>(img, width, height, layout, out);
  }
}

void ReconstructFor(Predictor predictor, const unsigned char* residuals, int width, int height,
                    ResidualLayout layout, uint16_t* img) {
  switch (predictor) {
    case Predictor::kLeft:
      return Reconstruct<Predictor::kLeft>(residuals, width, height, layout, img);
    case Predictor::kUp: return Reconstruct<Predictor::kUp>(residuals, width, height, layout, img);
    case Predictor::kAverage:
      return Reconstruct<Predictor::kAverage>(residuals, width, height, layout, img);
    case Predictor::kMed:
      return Reconstruct<Predictor::kMed>(residuals, width, height, layout, img);
  }
}

}  // namespace

ZstdDeltaOptions DefaultZstdDeltaOptions() { return ZstdDeltaOptions{}; }

absl::StatusOr<std::string> EncodeZstdDelta(const uint16_t* depth, int width, int height,
                                            const ZstdDeltaOptions& options) {
  if (static_cast<uint8_t>(options.predictor) > static_cast<uint8_t>(Predictor::kMed) ||
      static_cast<uint8_t>(options.layout) > static_cast<uint8_t>(ResidualLayout::kInterleaved)) {
    return absl::InvalidArgumentError("unknown zstd-delta predictor or layout");
  }
  if (options.level < ZSTD_minCLevel() || options.level > ZSTD_maxCLevel()) {
    return absl::InvalidArgumentError(absl::StrCat("zstd level ", options.level, " out of range"));
  }
  const size_t raw_size = static_cast<size_t>(width) * height * 2;
  thread_local std::vector<unsigned char> residuals;
  residuals.resize(raw_size);
  ResidualsFor(options.predictor, depth, width, height, options.layout, residuals.data());

  const uint8_t param = static_cast<uint8_t>(static_cast<uint8_t>(options.predictor) |
                                             (static_cast<uint8_t>(options.layout) << 4));
  std::string out;
  AppendDepthHeader({DepthCodec::kZstdDelta, param, static_cast<uint32_t>(width),
                     static_cast<uint32_t>(height)},
                    &out);
  const size_t bound = ZSTD_compressBound(raw_size);
  out.resize(kDepthHeaderSize + bound);
  ZSTD_CCtx* cctx = ThreadCctx();
  if (cctx == nullptr) return absl::ResourceExhaustedError("cannot create a zstd context");
  const size_t written = ZSTD_compressCCtx(cctx, out.data() + kDepthHeaderSize, bound,
                                           residuals.data(), raw_size, options.level);
  if (ZSTD_isError(written)) {
    return absl::InternalError(absl::StrCat("zstd: ", ZSTD_getErrorName(written)));
  }
  out.resize(kDepthHeaderSize + written);
  return out;
}

absl::Status DecodeZstdDelta(std::string_view bytes, int width, int height, uint16_t* out) {
  uint8_t param = 0;
  std::string_view payload;
  if (auto status =
          ParseDepthHeader(bytes, DepthCodec::kZstdDelta, width, height, &param, &payload);
      !status.ok()) {
    return status;
  }
  const uint8_t predictor_id = param & 0x0f, layout_id = param >> 4;
  if (predictor_id > static_cast<uint8_t>(Predictor::kMed) ||
      layout_id > static_cast<uint8_t>(ResidualLayout::kInterleaved)) {
    return absl::DataLossError(
        absl::StrCat("zstd-delta payload names an unknown predictor/layout ", int{param}));
  }
  const size_t raw_size = static_cast<size_t>(width) * height * 2;
  // zstd frames end with a block header (>= 3 bytes); this also rejects an empty body.
  const unsigned long long declared = ZSTD_getFrameContentSize(payload.data(), payload.size());
  if (declared == ZSTD_CONTENTSIZE_ERROR) {
    return absl::DataLossError("zstd-delta payload body is not a zstd frame");
  }
  if (declared == ZSTD_CONTENTSIZE_UNKNOWN || declared != raw_size) {
    return absl::DataLossError(absl::StrCat("zstd-delta frame declares ",
                                            declared == ZSTD_CONTENTSIZE_UNKNOWN
                                                ? std::string("no")
                                                : absl::StrCat(declared),
                                            " content bytes, expected ", raw_size));
  }
  const size_t frame_size = ZSTD_findFrameCompressedSize(payload.data(), payload.size());
  if (ZSTD_isError(frame_size)) {
    return absl::DataLossError(
        absl::StrCat("zstd-delta payload is truncated or corrupt: ", ZSTD_getErrorName(frame_size)));
  }
  if (frame_size != payload.size()) {
    return absl::DataLossError("zstd-delta payload has data after its zstd frame");
  }
  thread_local std::vector<unsigned char> residuals;
  residuals.resize(raw_size);
  ZSTD_DCtx* dctx = ThreadDctx();
  if (dctx == nullptr) return absl::ResourceExhaustedError("cannot create a zstd context");
  const size_t got =
      ZSTD_decompressDCtx(dctx, residuals.data(), raw_size, payload.data(), payload.size());
  if (ZSTD_isError(got)) {
    return absl::DataLossError(
        absl::StrCat("zstd-delta payload is corrupt: ", ZSTD_getErrorName(got)));
  }
  if (got != raw_size) {
    return absl::DataLossError(
        absl::StrCat("zstd-delta payload decodes to ", got, " bytes, expected ", raw_size));
  }
  ReconstructFor(static_cast<Predictor>(predictor_id), residuals.data(), width, height,
                 static_cast<ResidualLayout>(layout_id), out);
  return absl::OkStatus();
}

}  // namespace rgbd::codec::internal
