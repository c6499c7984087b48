// A fast path for reading the PNG files of RGB-D datasets (TUM, Redwood,
// 7-Scenes store every colour and depth frame as PNG). Decoding them with
// libpng + zlib costs about 4.5 ms a frame pair here, a sixth of the depth
// pipeline's CPU budget for real time; libdeflate inflates about twice as fast.
// Only the layouts those datasets use are handled (non-interlaced 8-bit RGB or
// grey, 16-bit grey); anything else returns std::nullopt and the caller falls
// back to OpenCV.
#pragma once

#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <string_view>

namespace rgbd {

// Decodes a PNG held in memory. Colour (8-bit RGB) comes back as CV_8UC3 in BGR
// order, as cv::imread(IMREAD_COLOR) gives it; grey as CV_8UC1 or CV_16UC1
// (native byte order), as cv::imread(IMREAD_ANYDEPTH) gives it. std::nullopt:
// not a PNG this reader handles (interlaced, palette, alpha, 16-bit colour,
// corrupt); the caller should try OpenCV, which reports errors.
std::optional<cv::Mat> DecodePngFast(std::string_view bytes);

// Reads a PNG file with DecodePngFast, falling back to cv::imread(path, flags)
// where it declines. `flags` is cv::IMREAD_COLOR or cv::IMREAD_ANYDEPTH; a
// fast-path result of the other kind (e.g. a grey image asked for as colour)
// also falls back. Empty Mat on failure, like imread.
cv::Mat ReadPng(const std::string& path, int flags);

}  // namespace rgbd
