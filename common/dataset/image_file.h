// Reading a dataset's image files safely: the size an image's header declares is checked
// against the size the calibration expects before anything is decoded, and decoder errors
// (OpenCV throws cv::Exception on some files, e.g. a PNG whose header claims 100000x100000
// pixels) come back as a Status. Before, such a file aborted `rgbd upload` (an uncaught
// exception in a loader thread), and a header of 60000x60000 made the PNG fast path allocate
// about 10 GB before it found out.
#pragma once

#include <cstdint>
#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <string_view>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "common/dataset/dataset.h"

namespace rgbd {

// An image file larger than this is refused unread: a 16 MP frame (calibration_check.h's
// kMaxImagePixels) is 48 MiB of raw colour, so a real dataset image is far smaller.
inline constexpr int64_t kMaxImageFileBytes = int64_t{256} << 20;

// The pixel size (width, height) a PNG (IHDR) or JPEG (its first SOFn frame header) declares,
// read without decoding anything. nullopt when `bytes` is neither, or the header is damaged or
// not within `bytes` (a prefix of the file is enough for PNG and for most JPEGs).
std::optional<cv::Size> ImageHeaderSize(std::string_view bytes);

// ImageHeaderSize of a file, reading at most the first 128 KiB (a JPEG's frame header follows its
// APPn segments); nullopt when it is missing, not a regular file, or its header is not found.
std::optional<cv::Size> ImageFileSize(const std::string& path);

// Reads a PNG or JPEG file that must be `expected` pixels: checks the file's size, then the
// header's size, then decodes it (the PNG fast path of png_reader.h, else OpenCV, its exceptions
// caught) with `flags` (cv::IMREAD_COLOR or cv::IMREAD_ANYDEPTH). `what` names the image in
// messages ("colour image", "depth image"). NotFound when the file is missing; InvalidArgument,
// naming the file, for anything else.
absl::StatusOr<cv::Mat> ReadImageFile(const std::string& path, int flags, cv::Size expected, const std::string& what);

// Every frame's two image headers against the calibration's sizes, reading only the start of
// each file: what an upload checks before it creates its session, so a dataset with a bad image
// leaves no partial session behind. Images whose header it cannot find in the first bytes are
// left to LoadFrame. InvalidArgument naming the first bad file, NotFound for a missing one.
absl::Status CheckImageHeaders(const Dataset& dataset);

}  // namespace rgbd
