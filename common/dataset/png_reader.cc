#include "common/dataset/png_reader.h"

#include <libdeflate.h>

#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <opencv2/imgcodecs.hpp>
#include <vector>

namespace rgbd {
namespace {

uint32_t ReadBigEndian32(const unsigned char* p) {
  return (uint32_t{p[0]} << 24) | (uint32_t{p[1]} << 16) | (uint32_t{p[2]} << 8) | uint32_t{p[3]};
}

// PNG's Paeth predictor (PNG specification §9.4).
// Written without branches on the data (selects), which the compiler turns into
// cmovs.
inline unsigned char Paeth(int a, int b, int c) {
  const int pa = std::abs(b - c), pb = std::abs(a - c), pc = std::abs(a + b - 2 * c);
  const int b_or_c = pb <= pc ? b : c;
  return static_cast<unsigned char>(pa <= pb && pa <= pc ? a : b_or_c);
}

// Reverses the per-row filter of one scan line in place (`previous` is the
// already reconstructed line above, or null for the first). Returns false on an
// unknown filter type.
bool Unfilter(int type, unsigned char* row, const unsigned char* previous, size_t length, size_t bpp) {
  switch (type) {
    case 0:
      return true;
    case 1:
      for (size_t i = bpp; i < length; ++i) row[i] = static_cast<unsigned char>(row[i] + row[i - bpp]);
      return true;
    case 2:
      if (previous == nullptr) return true;
      for (size_t i = 0; i < length; ++i) row[i] = static_cast<unsigned char>(row[i] + previous[i]);
      return true;
    case 3:
      for (size_t i = 0; i < length; ++i) {
        const int left = i >= bpp ? row[i - bpp] : 0;
        const int up = previous != nullptr ? previous[i] : 0;
        row[i] = static_cast<unsigned char>(row[i] + ((left + up) >> 1));
      }
      return true;
    case 4:
      if (previous == nullptr) {  // Paeth with no line above is Sub
        for (size_t i = bpp; i < length; ++i) row[i] = static_cast<unsigned char>(row[i] + row[i - bpp]);
        return true;
      }
      for (size_t i = 0; i < bpp && i < length; ++i) {
        row[i] = static_cast<unsigned char>(row[i] + previous[i]);  // Paeth(0, up, 0) = up
      }
      for (size_t i = bpp; i < length; ++i) {
        row[i] = static_cast<unsigned char>(row[i] + Paeth(row[i - bpp], previous[i], previous[i - bpp]));
      }
      return true;
    default:
      return false;
  }
}

struct DecompressorDeleter {
  void operator()(libdeflate_decompressor* d) const { libdeflate_free_decompressor(d); }
};

}  // namespace

std::optional<cv::Mat> DecodePngFast(std::string_view bytes) {
  static constexpr unsigned char kSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  const auto* data = reinterpret_cast<const unsigned char*>(bytes.data());
  const size_t size = bytes.size();
  if (size < 8 + 25 || std::memcmp(data, kSignature, 8) != 0) return std::nullopt;

  uint32_t width = 0, height = 0;
  int bit_depth = 0, color_type = -1;
  std::vector<unsigned char> compressed;
  bool have_header = false, have_end = false;
  for (size_t at = 8; at + 12 <= size;) {
    const uint32_t length = ReadBigEndian32(data + at);
    const unsigned char* type = data + at + 4;
    if (length > size - at - 12) return std::nullopt;  // truncated chunk
    const unsigned char* body = data + at + 8;
    if (std::memcmp(type, "IHDR", 4) == 0) {
      if (length != 13) return std::nullopt;
      width = ReadBigEndian32(body);
      height = ReadBigEndian32(body + 4);
      bit_depth = body[8];
      color_type = body[9];
      // compression 0, filter method 0, no interlace: the only layouts handled
      // here.
      if (body[10] != 0 || body[11] != 0 || body[12] != 0) return std::nullopt;
      have_header = true;
    } else if (std::memcmp(type, "IDAT", 4) == 0) {
      compressed.insert(compressed.end(), body, body + length);
    } else if (std::memcmp(type, "PLTE", 4) == 0 || std::memcmp(type, "tRNS", 4) == 0) {
      return std::nullopt;  // palette or transparency: leave it to libpng
    } else if (std::memcmp(type, "IEND", 4) == 0) {
      have_end = true;
      break;
    }
    at += size_t{length} + 12;
  }
  if (!have_header || !have_end || compressed.empty()) return std::nullopt;
  int channels = 0;
  if (color_type == 2 && bit_depth == 8) {
    channels = 3;
  } else if (color_type == 0 && (bit_depth == 8 || bit_depth == 16)) {
    channels = 1;
  } else {
    return std::nullopt;
  }
  if (width == 0 || height == 0 || width > (1u << 16) || height > (1u << 16)) return std::nullopt;
  const size_t bytes_per_sample = static_cast<size_t>(bit_depth / 8);
  const size_t bpp = channels * bytes_per_sample;
  const size_t row_bytes = size_t{width} * bpp;
  const size_t raw_size = size_t{height} * (row_bytes + 1);

  thread_local std::unique_ptr<libdeflate_decompressor, DecompressorDeleter> decompressor(
      libdeflate_alloc_decompressor());
  if (!decompressor) return std::nullopt;
  thread_local std::vector<unsigned char> raw;
  raw.resize(raw_size);
  size_t produced = 0;
  if (libdeflate_zlib_decompress(decompressor.get(), compressed.data(), compressed.size(), raw.data(), raw_size,
                                 &produced) != LIBDEFLATE_SUCCESS ||
      produced != raw_size) {
    return std::nullopt;
  }

  cv::Mat image(static_cast<int>(height), static_cast<int>(width),
                channels == 3 ? CV_8UC3 : (bit_depth == 16 ? CV_16UC1 : CV_8UC1));
  const unsigned char* previous = nullptr;
  for (uint32_t y = 0; y < height; ++y) {
    unsigned char* line = raw.data() + size_t{y} * (row_bytes + 1);
    if (!Unfilter(line[0], line + 1, previous, row_bytes, bpp)) return std::nullopt;
    previous = line + 1;
    unsigned char* out = image.ptr<unsigned char>(static_cast<int>(y));
    if (channels == 3) {
      for (uint32_t x = 0; x < width; ++x) {  // RGB -> BGR
        out[3 * x] = line[1 + 3 * x + 2];
        out[3 * x + 1] = line[1 + 3 * x + 1];
        out[3 * x + 2] = line[1 + 3 * x];
      }
    } else if (bit_depth == 16) {
      auto* out16 = reinterpret_cast<uint16_t*>(out);
      for (uint32_t x = 0; x < width; ++x) {  // PNG samples are big-endian
        out16[x] = static_cast<uint16_t>((line[1 + 2 * x] << 8) | line[2 + 2 * x]);
      }
    } else {
      std::memcpy(out, line + 1, row_bytes);
    }
  }
  return image;
}

cv::Mat ReadPng(const std::string& path, int flags) {
  // Only a regular file is read here: an ifstream opens a directory too, and its tellg() is
  // then a huge number (a std::bad_alloc; found by server/fuzz/dataset_lists_fuzzer with a list
  // entry naming a folder). Anything else goes to cv::imread, which refuses it.
  std::error_code ec;
  std::ifstream file;
  if (std::filesystem::is_regular_file(path, ec)) file.open(path, std::ios::binary | std::ios::ate);
  if (file) {
    const std::streamsize size = file.tellg();
    std::string bytes(static_cast<size_t>(std::max<std::streamsize>(size, 0)), '\0');
    file.seekg(0);
    if (size > 0 && file.read(bytes.data(), size)) {
      std::optional<cv::Mat> image = DecodePngFast(bytes);
      const bool wants_colour = flags == cv::IMREAD_COLOR;
      if (image && (image->channels() == 3) == wants_colour) return *std::move(image);
    }
  }
  // OpenCV throws on some files (a header past its pixel limit); this reader reports failure
  // like imread does, with an empty Mat.
  try {
    return cv::imread(path, flags);
  } catch (const cv::Exception&) {
    return cv::Mat();
  }
}

}  // namespace rgbd
