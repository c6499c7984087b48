// kZstdDelta: the zig-zag residual of a causal per-pixel predictor, entropy
// coded by zstd or, in the kPacked layout (the default), packed into 2-bit
// symbols plus escape bytes.
//
// internal/codecs.h documents the parameter byte and the content. A zstd frame
// must declare its content size, which must be the exact size implied by the
// image size (and the palette and escape sizes); it is decompressed into a
// buffer of at most the largest size a valid payload of that image size can
// have, so a payload never expands beyond the image (no decompression bomb). A
// raw kPacked body is bounded the same way before anything is read.
#include <zstd.h>

#include <algorithm>
#include <cstring>
#include <memory>
#include <optional>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/codec/internal/codecs.h"
#include "xxhash.h"

namespace rgbd::codec::internal {
namespace {

struct CctxDeleter {
  void operator()(ZSTD_CCtx* c) const { ZSTD_freeCCtx(c); }
};
struct DctxDeleter {
  void operator()(ZSTD_DCtx* d) const { ZSTD_freeDCtx(d); }
};

// One context per thread: creating one costs more than compressing a small
// frame.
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

// Prediction of an interior pixel (x >= 1, y >= 1) at index i from its left, up
// and up-left neighbours; the first row predicts from the left, the first
// column from above.
template <Predictor kPredictor>
inline uint16_t PredictInterior(const uint16_t* img, size_t i, int width) {
  const uint16_t a = img[i - 1], b = img[i - width];
  switch (kPredictor) {
    case Predictor::kLeft:
      return a;
    case Predictor::kUp:
      return b;
    case Predictor::kAverage:
      return static_cast<uint16_t>((uint32_t{a} + b) >> 1);
    case Predictor::kMed:
      return Med(a, b, img[i - width - 1]);
  }
  return a;
}

// Calls visit(i, prediction) for every pixel in scan order; `img` must hold the
// true values of all pixels before i when visit(i, ...) is called (true when
// encoding, and when decoding as long as visit stores pixel i).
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

// Writes the residual of every pixel: planes (low bytes, then high bytes) or
// interleaved LE.
template <Predictor kPredictor>
void Residuals(const uint16_t* img, int width, int height, ResidualLayout layout, unsigned char* out) {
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
void Reconstruct(const unsigned char* residuals, int width, int height, ResidualLayout layout, uint16_t* img) {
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

void ResidualsFor(Predictor predictor, const uint16_t* img, int width, int height, ResidualLayout layout,
                  unsigned char* out) {
  switch (predictor) {
    case Predictor::kLeft:
      return Residuals<Predictor::kLeft>(img, width, height, layout, out);
    case Predictor::kUp:
      return Residuals<Predictor::kUp>(img, width, height, layout, out);
    case Predictor::kAverage:
      return Residuals<Predictor::kAverage>(img, width, height, layout, out);
    case Predictor::kMed:
      return Residuals<Predictor::kMed>(img, width, height, layout, out);
  }
}

void ReconstructFor(Predictor predictor, const unsigned char* residuals, int width, int height, ResidualLayout layout,
                    uint16_t* img) {
  switch (predictor) {
    case Predictor::kLeft:
      return Reconstruct<Predictor::kLeft>(residuals, width, height, layout, img);
    case Predictor::kUp:
      return Reconstruct<Predictor::kUp>(residuals, width, height, layout, img);
    case Predictor::kAverage:
      return Reconstruct<Predictor::kAverage>(residuals, width, height, layout, img);
    case Predictor::kMed:
      return Reconstruct<Predictor::kMed>(residuals, width, height, layout, img);
  }
}

// Small loops kept in their own functions so that the compiler keeps their
// state in registers.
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
// The first pass over a frame, which is usually not in cache: bound by memory,
// so it prefetches ahead of the stores.
void MarkUsed(const uint16_t* values, size_t count, unsigned char* used) {
  constexpr size_t kAhead = 1024;  // pixels (2 KiB) ahead
  size_t i = 0;
  for (; i + kAhead + 32 <= count; i += 32) {
    __builtin_prefetch(values + i + kAhead);
    __builtin_prefetch(values + i + kAhead + 16);
    for (size_t j = 0; j < 32; ++j) used[values[i + j]] = 1;
  }
  for (; i < count; ++i) used[values[i]] = 1;
}

constexpr uint8_t kPaletteBit = 1u << 5;
constexpr size_t kPaletteCountBytes = 4;

// Lists the image's distinct values in increasing order: sets table[value] to
// the value's index for every value present (other entries are left unset) and
// appends the palette's count and value differences to *content. The 64 KiB
// presence map is scanned 8 bytes at a time (a frame uses a few hundred of the
// 65536 values).
const uint16_t* BuildPalette(const uint16_t* depth, size_t count, std::vector<uint16_t>* lut,
                             std::vector<unsigned char>* content) {
  thread_local std::vector<unsigned char> used;
  used.assign(65536, 0);
  MarkUsed(depth, count, used.data());
  lut->resize(65536);
  uint16_t* table = lut->data();
  thread_local std::vector<uint16_t> deltas;
  deltas.clear();
  uint32_t next = 0;
  int previous = 0;
  for (int base = 0; base < 65536; base += 8) {
    uint64_t word;
    std::memcpy(&word, used.data() + base, 8);
    if (word == 0) continue;
    for (int value = base; value < base + 8; ++value) {
      if (used[value] == 0) continue;
      table[value] = static_cast<uint16_t>(next++);
      deltas.push_back(static_cast<uint16_t>(value - previous));
      previous = value;
    }
  }
  const size_t k = deltas.size();
  const size_t prefix = content->size();
  content->resize(prefix + kPaletteCountBytes + 2 * k);
  unsigned char* p = content->data() + prefix;
  for (int i = 0; i < 4; ++i) p[i] = static_cast<unsigned char>(k >> (8 * i));
  for (size_t i = 0; i < k; ++i) {
    p[kPaletteCountBytes + i] = static_cast<unsigned char>(deltas[i]);
    p[kPaletteCountBytes + k + i] = static_cast<unsigned char>(deltas[i] >> 8);
  }
  return table;
}

// Replaces each pixel by its index in the sorted list of the image's distinct
// values; appends the palette's count and value differences to *content.
// Returns the index image.
const uint16_t* ToPaletteIndices(const uint16_t* depth, size_t count, std::vector<uint16_t>* lut,
                                 std::vector<uint16_t>* indices, std::vector<unsigned char>* content) {
  const uint16_t* table = BuildPalette(depth, count, lut, content);
  indices->resize(count);
  MapThrough(table, depth, indices->data(), count);
  return indices->data();
}

// Reads the palette at the start of `content` (of `size` bytes) into
// values[0..65536) (zero past the palette, so that a corrupt index reads inside
// the table and is rejected afterwards). Returns the palette size K and sets
// *used to the bytes it occupies. With `exact_rest`, the content must be
// exactly the palette and exact_rest more bytes.
absl::StatusOr<size_t> ParsePalette(const unsigned char* content, size_t size, size_t max_palette,
                                    std::optional<size_t> exact_rest, uint16_t* values, size_t* used) {
  if (size < kPaletteCountBytes) return absl::DataLossError("zstd-delta palette is truncated");
  size_t k = 0;
  for (int i = 0; i < 4; ++i) k |= size_t{content[i]} << (8 * i);
  if (k == 0 || k > max_palette || size < kPaletteCountBytes + 2 * k ||
      (exact_rest && size != kPaletteCountBytes + 2 * k + *exact_rest)) {
    return absl::DataLossError(
        absl::StrCat("zstd-delta payload has a palette of ", k, " values and ", size, " content bytes"));
  }
  std::fill(values, values + 65536, 0);
  const unsigned char* deltas = content + kPaletteCountBytes;
  uint32_t value = 0;
  for (size_t i = 0; i < k; ++i) {
    const uint32_t delta = deltas[i] | (uint32_t{deltas[k + i]} << 8);
    if (i > 0 && delta == 0) return absl::DataLossError("zstd-delta palette is not increasing");
    value += delta;
    if (value > UINT16_MAX) return absl::DataLossError("zstd-delta palette exceeds 16 bits");
    values[i] = static_cast<uint16_t>(value);
  }
  *used = kPaletteCountBytes + 2 * k;
  return k;
}

// ---- kPacked
// -------------------------------------------------------------------------------

constexpr uint8_t kLayoutLowBit = 1u << 4;
constexpr uint8_t kLayoutHighBit = 1u << 6;
constexpr uint8_t kRawPackedBit = 1u << 7;
constexpr size_t kEscapeCountBytes = 4;
constexpr size_t kChecksumBytes = 8;
constexpr uint16_t kEscapeSymbol = 3;
constexpr uint16_t kLongEscape = 255;                             // escape byte announcing a uint16 code
constexpr uint16_t kLongEscapeMin = kEscapeSymbol + kLongEscape;  // smallest code sent long

// Zig-zag codes (uint16) of every pixel's residual, in scan order, for any
// predictor.
template <Predictor kPredictor>
void Codes(const uint16_t* img, int width, int height, uint16_t* codes) {
  ForEachPrediction<kPredictor>(img, width, height,
                                [&](size_t i, uint16_t prediction) { codes[i] = ZigZag(img[i], prediction); });
}

void CodesFor(Predictor predictor, const uint16_t* img, int width, int height, uint16_t* codes) {
  switch (predictor) {
    case Predictor::kLeft:
      return Codes<Predictor::kLeft>(img, width, height, codes);
    case Predictor::kUp:
      return Codes<Predictor::kUp>(img, width, height, codes);
    case Predictor::kAverage:
      return Codes<Predictor::kAverage>(img, width, height, codes);
    case Predictor::kMed:
      return Codes<Predictor::kMed>(img, width, height, codes);
  }
}

inline uint8_t Symbol(uint16_t code) { return static_cast<uint8_t>(code < kEscapeSymbol ? code : kEscapeSymbol); }

// Four symbols per byte; `codes` holds 4 * groups codes. Vectorises (no
// branches).
__attribute__((target_clones("avx2", "default"))) void PackSymbols(const uint16_t* __restrict codes, size_t groups,
                                                                   unsigned char* __restrict out) {
  for (size_t g = 0; g < groups; ++g) {
    const uint16_t* c = codes + 4 * g;
    out[g] = static_cast<unsigned char>(Symbol(c[0]) | (Symbol(c[1]) << 2) | (Symbol(c[2]) << 4) | (Symbol(c[3]) << 6));
  }
}

inline unsigned char* PutEscape(uint16_t code, unsigned char* e) {
  const uint16_t rest = static_cast<uint16_t>(code - kEscapeSymbol);
  if (rest < kLongEscape) {
    *e++ = static_cast<unsigned char>(rest);
  } else {
    *e++ = static_cast<unsigned char>(kLongEscape);
    *e++ = static_cast<unsigned char>(code);
    *e++ = static_cast<unsigned char>(code >> 8);
  }
  return e;
}

// Packs codes[0..4*groups) into packed[0..groups) and writes their escapes from
// `e` on; returns the end of the escapes. The escapes are found from the packed
// bytes: a symbol 3 has both of its bits set, so x & (x >> 1) & 0x55..55 marks
// them, 32 pixels per 64-bit word, and only the ~4 % escaped pixels are
// visited.
unsigned char* PackRun(const uint16_t* codes, size_t groups, unsigned char* packed, unsigned char* e) {
  PackSymbols(codes, groups, packed);
  size_t g = 0;
  for (; g + 8 <= groups; g += 8) {
    uint64_t word;
    std::memcpy(&word, packed + g, 8);
    uint64_t marks = word & (word >> 1) & 0x5555555555555555ull;
    while (marks != 0) {
      const int bit = __builtin_ctzll(marks);
      marks &= marks - 1;
      // Little-endian load: byte j of the word is group g + j, its bits
      // 2k..2k+1 pixel k.
      e = PutEscape(codes[4 * g + static_cast<size_t>(bit) / 2], e);
    }
  }
  for (size_t i = 4 * g; i < 4 * groups; ++i) {
    if (codes[i] >= kEscapeSymbol) e = PutEscape(codes[i], e);
  }
  return e;
}

// Scratch buffers that only grow, so that no frame pays for zero-filling them.
unsigned char* Scratch(std::vector<unsigned char>* buffer, size_t size) {
  if (buffer->size() < size) buffer->resize(size);
  return buffer->data();
}

// The packed symbols (`groups` bytes) and escapes of a frame, in thread-local
// scratch buffers.
struct PackedPixels {
  const unsigned char* symbols = nullptr;
  size_t groups = 0;
  const unsigned char* escapes = nullptr;
  size_t escape_bytes = 0;
};

// Packs codes[0..count) (any count: the last group is padded with symbol 0).
PackedPixels PackCodes(const uint16_t* codes, size_t count) {
  thread_local std::vector<unsigned char> symbols, escapes;
  PackedPixels result;
  result.groups = (count + 3) / 4;
  unsigned char* packed = Scratch(&symbols, result.groups);
  unsigned char* const first = Scratch(&escapes, 3 * count);
  unsigned char* e = PackRun(codes, count / 4, packed, first);
  if (count % 4 != 0) {
    uint16_t tail[4] = {0, 0, 0, 0};
    for (size_t i = 0; i < count % 4; ++i) tail[i] = codes[count / 4 * 4 + i];
    e = PackRun(tail, 1, packed + count / 4, e);
  }
  result.symbols = packed;
  result.escapes = first;
  result.escape_bytes = static_cast<size_t>(e - first);
  return result;
}

// The default path fused in one pass after the palette is known (width a
// multiple of 4): each row is mapped to palette indices into a two-row ring,
// differenced against the row above (the up predictor; the first row predicts
// from the left, the first pixel from 0) and packed, all in L1. The row loops
// have no loop-carried dependency, so they vectorise except for the table
// look-up.
// One row of the fused pass: palette indices of the row into `cur`, their zig-zag residuals
// against the row above (`up`) into `out`.
__attribute__((target_clones("avx2", "default"))) void MapAndDiffRow(const uint16_t* __restrict in,
                                                                     const uint16_t* __restrict table,
                                                                     const uint16_t* __restrict up,
                                                                     uint16_t* __restrict cur, uint16_t* __restrict out,
                                                                     size_t w) {
  for (size_t x = 0; x < w; ++x) cur[x] = table[in[x]];
  for (size_t x = 0; x < w; ++x) out[x] = ZigZag(cur[x], up[x]);
}

PackedPixels UpPalettePacked(const uint16_t* depth, const uint16_t* table, int width, int height) {
  thread_local std::vector<uint16_t> rows;
  thread_local std::vector<unsigned char> symbols, escapes;
  const size_t w = static_cast<size_t>(width), count = w * height;
  rows.resize(3 * w);
  uint16_t* previous = rows.data();
  uint16_t* current = rows.data() + w;
  uint16_t* codes = rows.data() + 2 * w;
  PackedPixels result;
  result.groups = count / 4;
  unsigned char* packed = Scratch(&symbols, result.groups);
  unsigned char* const first = Scratch(&escapes, 3 * count);
  unsigned char* e = first;
  for (size_t x = 0; x < w; ++x) previous[x] = table[depth[x]];
  codes[0] = ZigZag(previous[0], 0);
  for (size_t x = 1; x < w; ++x) codes[x] = ZigZag(previous[x], previous[x - 1]);
  e = PackRun(codes, w / 4, packed, e);
  for (int y = 1; y < height; ++y) {
    const size_t row = static_cast<size_t>(y) * w;
    MapAndDiffRow(depth + row, table, previous, current, codes, w);
    e = PackRun(codes, w / 4, packed + row / 4, e);
    std::swap(previous, current);
  }
  result.symbols = packed;
  result.escapes = first;
  result.escape_bytes = static_cast<size_t>(e - first);
  return result;
}

// Symbol byte -> its four codes (as four uint16 in a uint64, pixel 0 lowest)
// and whether any is an escape.
struct UnpackTable {
  uint64_t codes[256];
  bool escaped[256];
  UnpackTable() {
    for (int b = 0; b < 256; ++b) {
      codes[b] = 0;
      escaped[b] = false;
      for (int k = 0; k < 4; ++k) {
        const uint64_t symbol = (b >> (2 * k)) & 3;
        codes[b] |= symbol << (16 * k);
        escaped[b] = escaped[b] || symbol == kEscapeSymbol;
      }
    }
  }
};

// Reads the packed symbols and escapes (sizes already checked) into
// codes[0..count).
absl::Status UnpackCodes(const unsigned char* packed, size_t count, const unsigned char* escapes, size_t escape_bytes,
                         uint16_t* codes) {
  static const UnpackTable kTable;
  const size_t groups = (count + 3) / 4;
  const unsigned char* e = escapes;
  const unsigned char* const end = escapes + escape_bytes;
  thread_local std::vector<uint16_t> tail;
  for (size_t g = 0; g < groups; ++g) {
    const unsigned char byte = packed[g];
    uint16_t* out = codes + 4 * g;
    uint16_t four[4];
    std::memcpy(four, &kTable.codes[byte],
                8);  // little-endian: pixel k in bits 16k..16k+15
    if (kTable.escaped[byte]) {
      for (int k = 0; k < 4; ++k) {
        if (four[k] != kEscapeSymbol) continue;
        if (e >= end) return absl::DataLossError("zstd-delta packed payload lacks escapes");
        if (*e < kLongEscape) {
          four[k] = static_cast<uint16_t>(kEscapeSymbol + *e++);
        } else {
          if (end - e < 3) return absl::DataLossError("zstd-delta packed escape is truncated");
          four[k] = static_cast<uint16_t>(e[1] | (e[2] << 8));
          e += 3;
          if (four[k] < kLongEscapeMin) {
            return absl::DataLossError("zstd-delta packed escape is not canonical");
          }
        }
      }
    }
    if (4 * g + 4 <= count) {
      std::memcpy(out, four, 8);
    } else {
      for (size_t k = 0; k < 4; ++k) {
        if (4 * g + k < count) {
          out[k] = four[k];
        } else if (four[k] != 0) {
          return absl::DataLossError("zstd-delta packed payload has non-zero padding");
        }
      }
    }
  }
  if (e != end) return absl::DataLossError("zstd-delta packed payload has unused escape bytes");
  return absl::OkStatus();
}

template <Predictor kPredictor>
void ReconstructCodes(const uint16_t* codes, int width, int height, uint16_t* img) {
  ForEachPrediction<kPredictor>(img, width, height,
                                [&](size_t i, uint16_t prediction) { img[i] = UnZigZag(codes[i], prediction); });
}

// The up predictor's reconstruction row by row: each row depends only on the
// one above, so the inner loop vectorises.
template <>
void ReconstructCodes<Predictor::kUp>(const uint16_t* codes, int width, int height, uint16_t* img) {
  img[0] = UnZigZag(codes[0], 0);
  for (int x = 1; x < width; ++x) img[x] = UnZigZag(codes[x], img[x - 1]);
  for (int y = 1; y < height; ++y) {
    const size_t row = static_cast<size_t>(y) * width;
    const uint16_t* __restrict up = img + row - width;
    uint16_t* __restrict cur = img + row;
    const uint16_t* __restrict in = codes + row;
    for (int x = 0; x < width; ++x) cur[x] = UnZigZag(in[x], up[x]);
  }
}

void ReconstructCodesFor(Predictor predictor, const uint16_t* codes, int width, int height, uint16_t* img) {
  switch (predictor) {
    case Predictor::kLeft:
      return ReconstructCodes<Predictor::kLeft>(codes, width, height, img);
    case Predictor::kUp:
      return ReconstructCodes<Predictor::kUp>(codes, width, height, img);
    case Predictor::kAverage:
      return ReconstructCodes<Predictor::kAverage>(codes, width, height, img);
    case Predictor::kMed:
      return ReconstructCodes<Predictor::kMed>(codes, width, height, img);
  }
}

inline void PutU64(uint64_t v, unsigned char* p) {
  for (int i = 0; i < 8; ++i) p[i] = static_cast<unsigned char>(v >> (8 * i));
}
inline uint64_t GetU64(const unsigned char* p) {
  uint64_t v = 0;
  for (int i = 0; i < 8; ++i) v |= uint64_t{p[i]} << (8 * i);
  return v;
}
}  // namespace

ZstdDeltaOptions DefaultZstdDeltaOptions() { return ZstdDeltaOptions{}; }

absl::StatusOr<std::string> EncodeZstdDelta(const uint16_t* depth, int width, int height,
                                            const ZstdDeltaOptions& options) {
  if (static_cast<uint8_t>(options.predictor) > static_cast<uint8_t>(Predictor::kMed) ||
      static_cast<uint8_t>(options.layout) > static_cast<uint8_t>(ResidualLayout::kPacked)) {
    return absl::InvalidArgumentError("unknown zstd-delta predictor or layout");
  }
  const bool packed = options.layout == ResidualLayout::kPacked;
  const bool use_zstd = !packed || options.packed_zstd;
  if (use_zstd && (options.level < ZSTD_minCLevel() || options.level > ZSTD_maxCLevel())) {
    return absl::InvalidArgumentError(absl::StrCat("zstd level ", options.level, " out of range"));
  }
  const size_t count = static_cast<size_t>(width) * height;
  thread_local std::vector<unsigned char> content;
  thread_local std::vector<uint16_t> lut, indices, codes;
  content.clear();
  PackedPixels pixels;
  if (packed) {
    if (options.palette && options.predictor == Predictor::kUp && width % 4 == 0) {
      // The default: palette, then the fused index/residual/packing pass.
      const uint16_t* table = BuildPalette(depth, count, &lut, &content);
      pixels = UpPalettePacked(depth, table, width, height);
    } else {
      const uint16_t* image = depth;
      if (options.palette) image = ToPaletteIndices(depth, count, &lut, &indices, &content);
      codes.resize(count);
      CodesFor(options.predictor, image, width, height, codes.data());
      pixels = PackCodes(codes.data(), count);
    }
    // The escape count; the symbols and escapes follow (appended below or
    // copied into the body).
    const size_t e = pixels.escape_bytes;
    for (int i = 0; i < 4; ++i) content.push_back(static_cast<unsigned char>(e >> (8 * i)));
    if (options.packed_zstd) {
      content.insert(content.end(), pixels.symbols, pixels.symbols + pixels.groups);
      content.insert(content.end(), pixels.escapes, pixels.escapes + e);
    }
  } else {
    const uint16_t* image = depth;
    if (options.palette) image = ToPaletteIndices(depth, count, &lut, &indices, &content);
    const size_t prefix = content.size();
    content.resize(prefix + 2 * count);
    ResidualsFor(options.predictor, image, width, height, options.layout, content.data() + prefix);
  }

  const uint8_t layout = static_cast<uint8_t>(options.layout);
  const uint8_t param = static_cast<uint8_t>(static_cast<uint8_t>(options.predictor) |
                                             ((layout & 1) ? kLayoutLowBit : 0) | ((layout >> 1) ? kLayoutHighBit : 0) |
                                             (options.palette ? kPaletteBit : 0) | (use_zstd ? 0 : kRawPackedBit));
  std::string out;
  AppendDepthHeader({DepthCodec::kZstdDelta, param, static_cast<uint32_t>(width), static_cast<uint32_t>(height)}, &out);
  if (!use_zstd) {
    // Header, palette and escape count, symbols, escapes, XXH3-64 of all but
    // the header.
    const size_t size = content.size() + pixels.groups + pixels.escape_bytes;
    out.resize(kDepthHeaderSize + size + kChecksumBytes);
    unsigned char* body = reinterpret_cast<unsigned char*>(out.data()) + kDepthHeaderSize;
    std::memcpy(body, content.data(), content.size());
    std::memcpy(body + content.size(), pixels.symbols, pixels.groups);
    std::memcpy(body + content.size() + pixels.groups, pixels.escapes, pixels.escape_bytes);
    PutU64(XXH3_64bits(body, size), body + size);
    return out;
  }
  const size_t bound = ZSTD_compressBound(content.size());
  out.resize(kDepthHeaderSize + bound);
  ZSTD_CCtx* cctx = ThreadCctx();
  if (cctx == nullptr) return absl::ResourceExhaustedError("cannot create a zstd context");
  // The frame carries zstd's content checksum (XXH64 of the content, 4 bytes),
  // so a corrupt body is detected even where it still decompresses.
  ZSTD_CCtx_reset(cctx, ZSTD_reset_session_and_parameters);
  ZSTD_CCtx_setParameter(cctx, ZSTD_c_compressionLevel, options.level);
  ZSTD_CCtx_setParameter(cctx, ZSTD_c_checksumFlag, 1);
  ZSTD_CCtx_setPledgedSrcSize(cctx, content.size());
  const size_t written = ZSTD_compress2(cctx, out.data() + kDepthHeaderSize, bound, content.data(), content.size());
  if (ZSTD_isError(written)) {
    return absl::InternalError(absl::StrCat("zstd: ", ZSTD_getErrorName(written)));
  }
  out.resize(kDepthHeaderSize + written);
  return out;
}

absl::Status DecodeZstdDelta(std::string_view bytes, int width, int height, uint16_t* out) {
  uint8_t param = 0;
  std::string_view payload;
  if (auto status = ParseDepthHeader(bytes, DepthCodec::kZstdDelta, width, height, &param, &payload); !status.ok()) {
    return status;
  }
  const uint8_t predictor_id = param & 0x0f;
  const uint8_t layout_id =
      static_cast<uint8_t>(((param & kLayoutLowBit) ? 1 : 0) | ((param & kLayoutHighBit) ? 2 : 0));
  const bool palette = (param & kPaletteBit) != 0;
  const bool raw = (param & kRawPackedBit) != 0;
  const bool packed = layout_id == static_cast<uint8_t>(ResidualLayout::kPacked);
  if (predictor_id > static_cast<uint8_t>(Predictor::kMed) ||
      layout_id > static_cast<uint8_t>(ResidualLayout::kPacked) || (raw && !packed)) {
    return absl::DataLossError(absl::StrCat("zstd-delta payload has an unknown parameter byte ", int{param}));
  }
  const size_t count = static_cast<size_t>(width) * height;
  const size_t groups = (count + 3) / 4;
  const size_t max_palette = std::min<size_t>(count, 65536);
  const size_t palette_bytes = palette ? kPaletteCountBytes + 2 * max_palette : 0;
  const size_t max_content = palette_bytes + (packed ? kEscapeCountBytes + groups + 3 * count : 2 * count);

  // The content: either the raw body (checksum verified) or the decompressed
  // zstd frame.
  thread_local std::vector<unsigned char> decompressed;
  const unsigned char* content = nullptr;
  size_t got = 0;
  if (raw) {
    if (payload.size() < kChecksumBytes || payload.size() - kChecksumBytes > max_content) {
      return absl::DataLossError(absl::StrCat("zstd-delta packed body of ", payload.size(), " bytes, expected at most ",
                                              max_content + kChecksumBytes));
    }
    content = reinterpret_cast<const unsigned char*>(payload.data());
    got = payload.size() - kChecksumBytes;
    if (XXH3_64bits(content, got) != GetU64(content + got)) {
      return absl::DataLossError("zstd-delta packed body fails its checksum");
    }
  } else {
    const unsigned long long declared = ZSTD_getFrameContentSize(payload.data(), payload.size());
    if (declared == ZSTD_CONTENTSIZE_ERROR) {
      return absl::DataLossError("zstd-delta payload body is not a zstd frame");
    }
    if (declared == ZSTD_CONTENTSIZE_UNKNOWN || declared > max_content ||
        (!palette && !packed && declared != max_content)) {
      return absl::DataLossError(
          absl::StrCat("zstd-delta frame declares ",
                       declared == ZSTD_CONTENTSIZE_UNKNOWN ? std::string("no") : absl::StrCat(declared),
                       " content bytes, expected ", palette || packed ? "at most " : "", max_content));
    }
    const size_t frame_size = ZSTD_findFrameCompressedSize(payload.data(), payload.size());
    if (ZSTD_isError(frame_size)) {
      return absl::DataLossError(
          absl::StrCat("zstd-delta payload is truncated or corrupt: ", ZSTD_getErrorName(frame_size)));
    }
    if (frame_size != payload.size()) {
      return absl::DataLossError("zstd-delta payload has data after its zstd frame");
    }
    decompressed.resize(declared);
    ZSTD_DCtx* dctx = ThreadDctx();
    if (dctx == nullptr) return absl::ResourceExhaustedError("cannot create a zstd context");
    got = ZSTD_decompressDCtx(dctx, decompressed.data(), decompressed.size(), payload.data(), payload.size());
    if (ZSTD_isError(got)) {
      return absl::DataLossError(absl::StrCat("zstd-delta payload is corrupt: ", ZSTD_getErrorName(got)));
    }
    if (got != declared) {
      return absl::DataLossError(absl::StrCat("zstd-delta payload decodes to ", got, " bytes, expected ", declared));
    }
    content = decompressed.data();
  }

  // All 65536 entries, zero past the palette, so a corrupt index reads inside
  // the table; the payload is then rejected.
  thread_local std::vector<uint16_t> palette_values;
  size_t k = 0, offset = 0;
  if (palette) {
    palette_values.resize(65536);
    auto parsed = ParsePalette(content, got, max_palette, packed ? std::nullopt : std::optional<size_t>(2 * count),
                               palette_values.data(), &offset);
    if (!parsed.ok()) return parsed.status();
    k = *parsed;
  }
  const auto predictor = static_cast<Predictor>(predictor_id);
  if (packed) {
    if (got - offset < kEscapeCountBytes + groups) {
      return absl::DataLossError(
          absl::StrCat("zstd-delta packed content of ", got, " bytes is too short for ", count, " pixels"));
    }
    size_t escape_bytes = 0;
    for (int i = 0; i < 4; ++i) escape_bytes |= size_t{content[offset + i]} << (8 * i);
    if (got - offset - kEscapeCountBytes - groups != escape_bytes) {
      return absl::DataLossError(absl::StrCat("zstd-delta packed content has ", got, " bytes, its escape count says ",
                                              offset + kEscapeCountBytes + groups + escape_bytes));
    }
    const unsigned char* symbols = content + offset + kEscapeCountBytes;
    thread_local std::vector<uint16_t> codes;
    codes.resize(4 * groups);
    if (auto status = UnpackCodes(symbols, count, symbols + groups, escape_bytes, codes.data()); !status.ok()) {
      return status;
    }
    ReconstructCodesFor(predictor, codes.data(), width, height, out);
  } else {
    ReconstructFor(predictor, content + offset, width, height, static_cast<ResidualLayout>(layout_id), out);
  }
  if (!palette) return absl::OkStatus();
  if (MaxOf(out, count) >= k) {
    return absl::DataLossError("zstd-delta payload has a pixel outside its palette");
  }
  MapThrough(palette_values.data(), out, count);
  return absl::OkStatus();
}

}  // namespace rgbd::codec::internal
