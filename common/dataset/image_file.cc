#include "common/dataset/image_file.h"

#include <algorithm>
#include <climits>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <new>
#include <opencv2/imgcodecs.hpp>
#include <tuple>

#include "absl/strings/str_cat.h"
#include "common/dataset/png_reader.h"

namespace rgbd {
namespace {

namespace fs = std::filesystem;

// Enough of a file for its header: PNG's IHDR is its first chunk (a few bytes do), and a JPEG's
// frame header follows its APPn segments (an EXIF thumbnail is at most one 64 KiB segment).
constexpr size_t kShortPrefixBytes = 4096;
constexpr size_t kJpegPrefixBytes = size_t{1} << 17;

uint32_t BigEndian32(const unsigned char* p) {
  return (uint32_t{p[0]} << 24) | (uint32_t{p[1]} << 16) | (uint32_t{p[2]} << 8) | uint32_t{p[3]};
}
uint32_t BigEndian16(const unsigned char* p) { return (uint32_t{p[0]} << 8) | uint32_t{p[1]}; }
int ClampToInt(uint32_t v) { return static_cast<int>(std::min<uint32_t>(v, INT_MAX)); }

bool IsPng(std::string_view bytes) {
  static constexpr unsigned char kSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  return bytes.size() >= 8 && std::memcmp(bytes.data(), kSignature, 8) == 0;
}

std::string SizeText(cv::Size size) { return absl::StrCat(size.width, "x", size.height); }

absl::Status WrongSize(const std::string& what, cv::Size got, cv::Size expected, const std::string& path) {
  return absl::InvalidArgumentError(
      absl::StrCat(what, " is ", SizeText(got), ", calibration expects ", SizeText(expected), ": ", path));
}

// Reads at most `limit` bytes of a regular file.
absl::StatusOr<std::string> ReadFilePrefix(const std::string& path, size_t limit) {
  std::error_code ec;
  if (!fs::exists(path, ec)) return absl::NotFoundError(absl::StrCat("image not found: ", path));
  // An ifstream opens a directory too (and then reports a huge size).
  if (!fs::is_regular_file(path, ec)) return absl::InvalidArgumentError(absl::StrCat("not a regular file: ", path));
  const uintmax_t size = fs::file_size(path, ec);
  if (ec) return absl::InvalidArgumentError(absl::StrCat("cannot read image: ", path, ": ", ec.message()));
  std::ifstream file(path, std::ios::binary);
  if (!file) return absl::InvalidArgumentError(absl::StrCat("cannot open image: ", path));
  std::string bytes(static_cast<size_t>(std::min<uintmax_t>(size, limit)), '\0');
  file.read(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  bytes.resize(static_cast<size_t>(std::max<std::streamsize>(file.gcount(), 0)));
  return bytes;
}

}  // namespace

std::optional<cv::Size> ImageHeaderSize(std::string_view bytes) {
  const auto* data = reinterpret_cast<const unsigned char*>(bytes.data());
  const size_t size = bytes.size();
  if (IsPng(bytes)) {
    // Signature, then the IHDR chunk: length 13, "IHDR", width, height (PNG spec §11.2.2).
    if (size < 8 + 8 + 8 || BigEndian32(data + 8) != 13 || std::memcmp(data + 12, "IHDR", 4) != 0) {
      return std::nullopt;
    }
    const uint32_t width = BigEndian32(data + 16), height = BigEndian32(data + 20);
    if (width == 0 || height == 0) return std::nullopt;
    return cv::Size(ClampToInt(width), ClampToInt(height));
  }
  if (size >= 2 && data[0] == 0xFF && data[1] == 0xD8) {
    // JPEG: walk the marker segments up to the first start-of-frame (ITU T.81 §B.2).
    size_t at = 2;
    while (at < size) {
      if (data[at] != 0xFF) return std::nullopt;
      while (at < size && data[at] == 0xFF) ++at;  // fill bytes
      if (at >= size) return std::nullopt;
      const unsigned char marker = data[at++];
      if (marker == 0x01 || marker == 0xD8 || (marker >= 0xD0 && marker <= 0xD7)) continue;  // no length
      if (marker == 0xD9 || marker == 0xDA) return std::nullopt;  // end or scan before any frame header
      if (at + 2 > size) return std::nullopt;
      const uint32_t length = BigEndian16(data + at);
      if (length < 2) return std::nullopt;
      const bool start_of_frame =
          marker >= 0xC0 && marker <= 0xCF && marker != 0xC4 && marker != 0xC8 && marker != 0xCC;
      if (start_of_frame) {
        // Length, precision, height, width.
        if (length < 7 || at + 7 > size) return std::nullopt;
        const uint32_t height = BigEndian16(data + at + 3), width = BigEndian16(data + at + 5);
        if (width == 0 || height == 0) return std::nullopt;  // height 0: defined later (DNL), not supported
        return cv::Size(static_cast<int>(width), static_cast<int>(height));
      }
      at += length;
    }
  }
  return std::nullopt;
}

std::optional<cv::Size> ImageFileSize(const std::string& path) {
  const absl::StatusOr<std::string> prefix = ReadFilePrefix(path, kJpegPrefixBytes);
  if (!prefix.ok()) return std::nullopt;
  return ImageHeaderSize(*prefix);
}

absl::StatusOr<cv::Mat> ReadImageFile(const std::string& path, int flags, cv::Size expected, const std::string& what) {
  std::error_code ec;
  if (fs::is_regular_file(path, ec) && fs::file_size(path, ec) > static_cast<uintmax_t>(kMaxImageFileBytes)) {
    return absl::InvalidArgumentError(absl::StrCat(what, " file is over ", kMaxImageFileBytes, " bytes: ", path));
  }
  auto bytes = ReadFilePrefix(path, static_cast<size_t>(kMaxImageFileBytes));
  if (!bytes.ok()) return bytes.status();
  const std::optional<cv::Size> declared = ImageHeaderSize(*bytes);
  if (!declared) {
    return absl::InvalidArgumentError(
        absl::StrCat("cannot decode image: ", path, " (not a PNG or JPEG file, or its header is damaged)"));
  }
  // Before decoding: a header claiming 100000x100000 pixels would have the decoder allocate for
  // it (OpenCV throws past its pixel limit; the fast path would allocate the rows first).
  if (*declared != expected) return WrongSize(what, *declared, expected, path);
  cv::Mat image;
  try {
    if (IsPng(*bytes)) {
      std::optional<cv::Mat> fast = DecodePngFast(*bytes);
      // A fast-path result of the other kind (a grey image asked for as colour) goes to OpenCV.
      if (fast && (fast->channels() == 3) == (flags == cv::IMREAD_COLOR)) image = *std::move(fast);
    }
    if (image.empty()) {
      const cv::Mat encoded(1, static_cast<int>(bytes->size()), CV_8UC1, bytes->data());
      image = cv::imdecode(encoded, flags);
    }
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat("cannot decode image: ", path, ": ", e.err));
  } catch (const std::bad_alloc&) {
    return absl::ResourceExhaustedError(absl::StrCat("out of memory decoding ", path));
  }
  if (image.empty()) return absl::InvalidArgumentError(absl::StrCat("cannot decode image: ", path));
  // The decoded size can still differ (a JPEG's EXIF orientation turns it by 90 degrees).
  if (image.size() != expected) return WrongSize(what, image.size(), expected, path);
  return image;
}

absl::Status CheckImageHeaders(const Dataset& dataset) {
  const cv::Size color(dataset.calibration().color.width, dataset.calibration().color.height);
  const cv::Size depth(dataset.calibration().depth.width, dataset.calibration().depth.height);
  for (const FrameRecord& record : dataset.records()) {
    for (const auto& [path, expected, what] :
         {std::tuple<const std::string&, cv::Size, const char*>{record.color_path, color, "colour image"},
          {record.depth_path, depth, "depth image"}}) {
      auto prefix = ReadFilePrefix(path, kShortPrefixBytes);
      if (!prefix.ok()) return prefix.status();
      std::optional<cv::Size> declared = ImageHeaderSize(*prefix);
      if (!declared && prefix->size() == kShortPrefixBytes && prefix->starts_with("\xff\xd8")) {
        prefix = ReadFilePrefix(path, kJpegPrefixBytes);  // a JPEG with large APPn segments
        if (!prefix.ok()) return prefix.status();
        declared = ImageHeaderSize(*prefix);
      }
      if (declared && *declared != expected) return WrongSize(what, *declared, expected, path);
    }
  }
  return absl::OkStatus();
}

}  // namespace rgbd
