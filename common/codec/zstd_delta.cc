// kZstdDelta: zstd over the zig-zag residual of a causal per-pixel predictor.
//
// Parameter byte of the header: bits 0-3 the Predictor, bit 4 the ResidualLayout, bit 5 the
// palette; bits 6-7 are zero. The zstd frame must declare its content size, which must be the
// exact size implied by the image size (and the palette size); it is decompressed into a buffer
// of at most the largest size a valid payload of that image size can have, so a payload never
// expands beyond the image (no decompression bomb).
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

// Small loops kept in their own functions so that the compiler keeps their state in registers.
uint16_t MaxOf(const uint16_t* values, size_t count) {
  uint16_t result = 0;
  for (size_t i = 0; i < count; ++i) result = values[i] > result ? values[i] : result;
  return result;
}
void MapThrough(const uint16_t* table, uint16_t* values, size_t count) {
  for (size_t i = 0; i < count; ++i) values[i] = table[values[i]];
}
void MapThrough(const uint16_t* table, const uint16_t* in, uint16_t* out, size_t count) {
  for (size_t i = 0; i < count; ++i) out[i] = table[in[i]];
}
void MarkUsed(const uint16_t* values, size_t count, uint16_t* table) {
  for (size_t i = 0; i < count; ++i) table[values[i]] = 1;
}

constexpr uint8_t kPaletteBit = 1u << 5;
constexpr size_t kPaletteCountBytes = 4;

// Replaces each pixel by its index in the sorted list of the image's distinct values; appends
// the palette's count and value differences to *content. Returns the index image.
const uint16_t* ToPaletteIndices(const uint16_t* depth, size_t count, std::vector<uint16_t>* lut,
                                 std::vector<uint16_t>* indices, std::vector<unsigned char>* content) {
  lut->assign(65536, 0);
  uint16_t* table = lut->data();
  MarkUsed(depth, count, table);
  std::vector<uint16_t> deltas;
  deltas.reserve(1024);
  uint32_t next = 0;
  int previous = 0;
  for (int value = 0; value < 65536; ++value) {
    if (table[value] == 0) continue;
    table[value] = static_cast<uint16_t>(next++);
    deltas.push_back(static_cast<uint16_t>(value - previous));
    previous = value;
  }
  const size_t k = deltas.size();
  content->resize(kPaletteCountBytes + 2 * k);
  unsigned char* p = content->data();
  for (int i = 0; i < 4; ++i) p[i] = static_cast<unsigned char>(k >> (8 * i));
  for (size_t i = 0; i < k; ++i) {
    p[kPaletteCountBytes + i] = static_cast<unsigned char>(deltas[i]);
    p[kPaletteCountBytes + k + i] = static_cast<unsigned char>(deltas[i] >> 8);
  }
  indices->resize(count);
  MapThrough(table, depth, indices->data(), count);
  return indices->data();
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
  const size_t count = static_cast<size_t>(width) * height;
  thread_local std::vector<unsigned char> content;
  thread_local std::vector<uint16_t> lut, indices;
  content.clear();
  const uint16_t* image = depth;
  if (options.palette) image = ToPaletteIndices(depth, count, &lut, &indices, &content);
  const size_t prefix = content.size();
  content.resize(prefix + 2 * count);
  ResidualsFor(options.predictor, image, width, height, options.layout, content.data() + prefix);

  const uint8_t param = static_cast<uint8_t>(static_cast<uint8_t>(options.predictor) |
                                             (static_cast<uint8_t>(options.layout) << 4) |
                                             (options.palette ? kPaletteBit : 0));
  std::string out;
  AppendDepthHeader({DepthCodec::kZstdDelta, param, static_cast<uint32_t>(width),
                     static_cast<uint32_t>(height)},
                    &out);
  const size_t bound = ZSTD_compressBound(content.size());
  out.resize(kDepthHeaderSize + bound);
  ZSTD_CCtx* cctx = ThreadCctx();
  if (cctx == nullptr) return absl::ResourceExhaustedError("cannot create a zstd context");
  // The frame carries zstd's content checksum (XXH64 of the content, 4 bytes), so a corrupt
  // body is detected even where it still decompresses.
  ZSTD_CCtx_reset(cctx, ZSTD_reset_session_and_parameters);
  ZSTD_CCtx_setParameter(cctx, ZSTD_c_compressionLevel, options.level);
  ZSTD_CCtx_setParameter(cctx, ZSTD_c_checksumFlag, 1);
  ZSTD_CCtx_setPledgedSrcSize(cctx, content.size());
  const size_t written = ZSTD_compress2(cctx, out.data() + kDepthHeaderSize, bound,
                                        content.data(), content.size());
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
  const uint8_t predictor_id = param & 0x0f, layout_id = (param >> 4) & 1;
  const bool palette = (param & kPaletteBit) != 0;
  if (predictor_id > static_cast<uint8_t>(Predictor::kMed) || (param >> 6) != 0) {
    return absl::DataLossError(
        absl::StrCat("zstd-delta payload has an unknown parameter byte ", int{param}));
  }
  const size_t count = static_cast<size_t>(width) * height;
  const size_t max_palette = std::min<size_t>(count, 65536);
  const size_t max_content =
      2 * count + (palette ? kPaletteCountBytes + 2 * max_palette : 0);
  const unsigned long long declared = ZSTD_getFrameContentSize(payload.data(), payload.size());
  if (declared == ZSTD_CONTENTSIZE_ERROR) {
    return absl::DataLossError("zstd-delta payload body is not a zstd frame");
  }
  if (declared == ZSTD_CONTENTSIZE_UNKNOWN || declared > max_content ||
      (!palette && declared != max_content)) {
    return absl::DataLossError(absl::StrCat(
        "zstd-delta frame declares ",
        declared == ZSTD_CONTENTSIZE_UNKNOWN ? std::string("no") : absl::StrCat(declared),
        " content bytes, expected ", palette ? "at most " : "", max_content));
  }
  const size_t frame_size = ZSTD_findFrameCompressedSize(payload.data(), payload.size());
  if (ZSTD_isError(frame_size)) {
    return absl::DataLossError(absl::StrCat("zstd-delta payload is truncated or corrupt: ",
                                            ZSTD_getErrorName(frame_size)));
  }
  if (frame_size != payload.size()) {
    return absl::DataLossError("zstd-delta payload has data after its zstd frame");
  }
  thread_local std::vector<unsigned char> content;
  content.resize(declared);
  ZSTD_DCtx* dctx = ThreadDctx();
  if (dctx == nullptr) return absl::ResourceExhaustedError("cannot create a zstd context");
  const size_t got =
      ZSTD_decompressDCtx(dctx, content.data(), content.size(), payload.data(), payload.size());
  if (ZSTD_isError(got)) {
    return absl::DataLossError(
        absl::StrCat("zstd-delta payload is corrupt: ", ZSTD_getErrorName(got)));
  }
  if (got != declared) {
    return absl::DataLossError(
        absl::StrCat("zstd-delta payload decodes to ", got, " bytes, expected ", declared));
  }
  const auto predictor = static_cast<Predictor>(predictor_id);
  const auto layout = static_cast<ResidualLayout>(layout_id);
  if (!palette) {
    ReconstructFor(predictor, content.data(), width, height, layout, out);
    return absl::OkStatus();
  }
  if (got < kPaletteCountBytes) return absl::DataLossError("zstd-delta palette is truncated");
  size_t k = 0;
  for (int i = 0; i < 4; ++i) k |= size_t{content[i]} << (8 * i);
  if (k == 0 || k > max_palette || got != kPaletteCountBytes + 2 * k + 2 * count) {
    return absl::DataLossError(absl::StrCat("zstd-delta payload has a palette of ", k,
                                            " values and ", got, " content bytes"));
  }
  // All 65536 entries, zero past the palette, so a corrupt index reads inside the table; the
  // payload is then rejected.
  thread_local std::vector<uint16_t> palette_values;
  palette_values.assign(65536, 0);
  uint16_t* values = palette_values.data();
  const unsigned char* deltas = content.data() + kPaletteCountBytes;
  uint32_t value = 0;
  for (size_t i = 0; i < k; ++i) {
    const uint32_t delta = deltas[i] | (uint32_t{deltas[k + i]} << 8);
    if (i > 0 && delta == 0) return absl::DataLossError("zstd-delta palette is not increasing");
    value += delta;
    if (value > UINT16_MAX) return absl::DataLossError("zstd-delta palette exceeds 16 bits");
    values[i] = static_cast<uint16_t>(value);
  }
  ReconstructFor(predictor, content.data() + kPaletteCountBytes + 2 * k, width, height, layout,
                 out);
  if (MaxOf(out, count) >= k) {
    return absl::DataLossError("zstd-delta payload has a pixel outside its palette");
  }
  MapThrough(values, out, count);
  return absl::OkStatus();
}

}  // namespace rgbd::codec::internal
