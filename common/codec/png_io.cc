// PNG through libpng: 16-bit greyscale depth (kPng16) and 8-bit RGB colour (kPng).
//
// libpng reports errors by calling the error callback, which must not return; the callbacks
// here longjmp back into the function that called setjmp. Those functions keep only trivially
// destructible locals, and every buffer they fill is owned by their caller.
#include <png.h>

#include <bit>
#include <csetjmp>
#include <cstdio>
#include <cstring>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/codec/internal/codecs.h"

namespace rgbd::codec::internal {
namespace {

// Ancillary chunks (text, ICC profiles) are capped so a payload cannot allocate much beyond the
// image; a PNG of the expected size needs none of this.
constexpr png_alloc_size_t kMaxChunkBytes = 1 << 20;

struct PngErrorState {
  char message[256] = {0};
  bool warned = false;
  bool mismatch = false;  // a well-formed PNG of another size, depth or type
};

void OnPngError(png_structp png, png_const_charp message) {
  auto* state = static_cast<PngErrorState*>(png_get_error_ptr(png));
  // After a size warning (below), keep its message: it says more than "Invalid IHDR data".
  if (!state->mismatch) std::snprintf(state->message, sizeof(state->message), "%s", message);
  png_longjmp(png, 1);
}

// A warning is a defect of the payload (a bad ancillary CRC, extra image data, ...): record the
// first one; the reader fails on it after decoding.
void OnPngWarning(png_structp png, png_const_charp message) {
  auto* state = static_cast<PngErrorState*>(png_get_error_ptr(png));
  // IHDR beyond png_set_user_limits (a warning, then an error): larger than expected.
  if (std::strstr(message, "exceeds user limit") != nullptr) {
    std::snprintf(state->message, sizeof(state->message), "%s (expected size exceeded)", message);
    state->mismatch = true;
  }
  if (!state->warned) {
    std::snprintf(state->message, sizeof(state->message), "%s", message);
    state->warned = true;
  }
}

struct PngSource {
  const unsigned char* data;
  size_t size;
  size_t position;
};

void ReadFromMemory(png_structp png, png_bytep out, size_t length) {
  auto* source = static_cast<PngSource*>(png_get_io_ptr(png));
  if (source->size - source->position < length) png_error(png, "payload is truncated");
  std::memcpy(out, source->data + source->position, length);
  source->position += length;
}

void WriteToString(png_structp png, png_bytep data, size_t length) {
  static_cast<std::string*>(png_get_io_ptr(png))->append(reinterpret_cast<const char*>(data), length);
}
void FlushNothing(png_structp) {}

// What the reader expects and where the rows go.
struct PngReadSpec {
  int width = 0;
  int height = 0;
  int bit_depth = 8;
  int color_type = PNG_COLOR_TYPE_RGB;
  size_t row_bytes = 0;          // width * channels * bit_depth / 8
  unsigned char* out = nullptr;  // height rows of row_bytes, or null: rows go to `scratch_row`
  unsigned char* scratch_row = nullptr;
  bool bgr = false;     // swap R and B
  bool swap16 = false;  // 16-bit samples in host (little-endian) order
};

// Returns true on success; on failure, errors->message says why.
bool ReadPngRows(PngSource* source, const PngReadSpec& spec, PngErrorState* errors) {
  png_structp png = png_create_read_struct(PNG_LIBPNG_VER_STRING, errors, OnPngError, OnPngWarning);
  if (png == nullptr) {
    std::snprintf(errors->message, sizeof(errors->message), "cannot create a libpng reader");
    return false;
  }
  png_infop info = png_create_info_struct(png);
  if (info == nullptr) {
    png_destroy_read_struct(&png, nullptr, nullptr);
    std::snprintf(errors->message, sizeof(errors->message), "cannot create a libpng reader");
    return false;
  }
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_read_struct(&png, &info, nullptr);
    return false;
  }
  png_set_read_fn(png, source, ReadFromMemory);
  png_set_user_limits(png, static_cast<png_uint_32>(spec.width), static_cast<png_uint_32>(spec.height));
  png_set_chunk_malloc_max(png, kMaxChunkBytes);
  png_set_crc_action(png, PNG_CRC_ERROR_QUIT, PNG_CRC_ERROR_QUIT);
  png_read_info(png, info);

  png_uint_32 width = 0, height = 0;
  int bit_depth = 0, color_type = 0, interlace = 0;
  png_get_IHDR(png, info, &width, &height, &bit_depth, &color_type, &interlace, nullptr, nullptr);
  if (width != static_cast<png_uint_32>(spec.width) || height != static_cast<png_uint_32>(spec.height)) {
    std::snprintf(errors->message, sizeof(errors->message), "PNG is %ux%u, expected %dx%d",
                  static_cast<unsigned>(width), static_cast<unsigned>(height), spec.width, spec.height);
    errors->mismatch = true;
    png_destroy_read_struct(&png, &info, nullptr);
    return false;
  }
  if (bit_depth != spec.bit_depth || color_type != spec.color_type) {
    std::snprintf(errors->message, sizeof(errors->message),
                  "PNG has bit depth %d and colour type %d, expected %d and %d", bit_depth, color_type, spec.bit_depth,
                  spec.color_type);
    errors->mismatch = true;
    png_destroy_read_struct(&png, &info, nullptr);
    return false;
  }
  if (interlace != PNG_INTERLACE_NONE) {
    std::snprintf(errors->message, sizeof(errors->message), "interlaced PNG is not accepted");
    errors->mismatch = true;
    png_destroy_read_struct(&png, &info, nullptr);
    return false;
  }
  if (spec.bgr) png_set_bgr(png);
  if (spec.swap16) png_set_swap(png);
  png_read_update_info(png, info);
  if (png_get_rowbytes(png, info) != spec.row_bytes) {
    std::snprintf(errors->message, sizeof(errors->message), "PNG rows have %zu bytes, expected %zu",
                  static_cast<size_t>(png_get_rowbytes(png, info)), spec.row_bytes);
    png_destroy_read_struct(&png, &info, nullptr);
    return false;
  }
  for (int y = 0; y < spec.height; ++y) {
    png_bytep row = spec.out != nullptr ? spec.out + static_cast<size_t>(y) * spec.row_bytes : spec.scratch_row;
    png_read_row(png, row, nullptr);
  }
  png_read_end(png, nullptr);
  png_destroy_read_struct(&png, &info, nullptr);
  return true;
}

absl::Status ReadPng(std::string_view bytes, const PngReadSpec& spec_in) {
  if (bytes.size() < 8 || png_sig_cmp(reinterpret_cast<png_const_bytep>(bytes.data()), 0, 8) != 0) {
    return absl::DataLossError("payload is not a PNG (bad signature)");
  }
  PngReadSpec spec = spec_in;
  std::vector<unsigned char> scratch;
  if (spec.out == nullptr) {
    scratch.resize(spec.row_bytes);
    spec.scratch_row = scratch.data();
  }
  PngSource source{reinterpret_cast<const unsigned char*>(bytes.data()), bytes.size(), 0};
  PngErrorState errors;
  if (!ReadPngRows(&source, spec, &errors)) {
    // Size, depth and type mismatches are caught before any pixel is decoded.
    const std::string message = absl::StrCat("PNG: ", errors.message);
    return errors.mismatch ? absl::InvalidArgumentError(message) : absl::DataLossError(message);
  }
  if (errors.warned) return absl::DataLossError(absl::StrCat("PNG is damaged: ", errors.message));
  if (source.position != source.size) {
    return absl::DataLossError(absl::StrCat("PNG has ", source.size - source.position, " bytes after its IEND chunk"));
  }
  return absl::OkStatus();
}

// Writes height rows of `row_bytes` each; returns false with errors->message on failure.
bool WritePngRows(const unsigned char* pixels, int width, int height, size_t row_bytes, const Png16Options& options,
                  std::string* out, PngErrorState* errors) {
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, errors, OnPngError, OnPngWarning);
  if (png == nullptr) return false;
  png_infop info = png_create_info_struct(png);
  if (info == nullptr) {
    png_destroy_write_struct(&png, nullptr);
    return false;
  }
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    return false;
  }
  png_set_write_fn(png, out, WriteToString, FlushNothing);
  png_set_IHDR(png, info, static_cast<png_uint_32>(width), static_cast<png_uint_32>(height), 16, PNG_COLOR_TYPE_GRAY,
               PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  png_set_compression_level(png, options.zlib_level);
  if (options.filter_up) png_set_filter(png, PNG_FILTER_TYPE_BASE, PNG_FILTER_UP);
  png_write_info(png, info);
  png_set_swap(png);  // our samples are little-endian, PNG's are big-endian
  for (int y = 0; y < height; ++y) {
    png_write_row(png, pixels + static_cast<size_t>(y) * row_bytes);
  }
  png_write_end(png, nullptr);
  png_destroy_write_struct(&png, &info);
  return true;
}

}  // namespace

Png16Options DefaultPng16Options() { return Png16Options{}; }

absl::StatusOr<std::string> EncodePng16(const uint16_t* depth, int width, int height, const Png16Options& options) {
  if (options.zlib_level < 0 || options.zlib_level > 9) {
    return absl::InvalidArgumentError(absl::StrCat("zlib level ", options.zlib_level, " out of range 0..9"));
  }
  static_assert(std::endian::native == std::endian::little, "PNG16 writer assumes little-endian");
  std::string out;
  PngErrorState errors;
  if (!WritePngRows(reinterpret_cast<const unsigned char*>(depth), width, height, static_cast<size_t>(width) * 2,
                    options, &out, &errors)) {
    return absl::InternalError(absl::StrCat("PNG encoder: ", errors.message));
  }
  return out;
}

absl::Status DecodePng16(std::string_view bytes, int width, int height, uint16_t* out) {
  PngReadSpec spec;
  spec.width = width;
  spec.height = height;
  spec.bit_depth = 16;
  spec.color_type = PNG_COLOR_TYPE_GRAY;
  spec.row_bytes = static_cast<size_t>(width) * 2;
  spec.out = reinterpret_cast<unsigned char*>(out);
  spec.swap16 = true;
  return ReadPng(bytes, spec);
}

absl::Status DecodePngColor(std::string_view bytes, int width, int height, uint8_t* bgr) {
  PngReadSpec spec;
  spec.width = width;
  spec.height = height;
  spec.bit_depth = 8;
  spec.color_type = PNG_COLOR_TYPE_RGB;
  spec.row_bytes = static_cast<size_t>(width) * 3;
  spec.out = bgr;
  spec.bgr = true;
  return ReadPng(bytes, spec);
}

}  // namespace rgbd::codec::internal
