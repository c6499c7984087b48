#include "common/codec/codec_test_data.h"

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

namespace rgbd::codec::testdata {
namespace {

constexpr char kSequence[] = "tum/rgbd_dataset_freiburg1_rpy";

std::vector<std::string> SortedPngs(const std::string& dir) {
  std::vector<std::string> paths;
  std::error_code error;
  for (const auto& entry : std::filesystem::directory_iterator(dir, error)) {
    if (entry.path().extension() == ".png") paths.push_back(entry.path().string());
  }
  std::sort(paths.begin(), paths.end());
  return paths;
}

}  // namespace

std::string TumSequenceDir() {
  std::vector<std::filesystem::path> roots = {"../shared/data"};
  if (const char* source = std::getenv("RGBD_SOURCE_DIR")) {
    roots.push_back(std::filesystem::path(source) / ".." / "shared" / "data");
  }
  for (const auto& root : roots) {
    const auto dir = root / kSequence;
    std::error_code error;
    if (std::filesystem::is_directory(dir / "depth", error)) return dir.string();
  }
  return "";
}

std::vector<DepthImage> LoadTumDepth(int max_frames, int every) {
  std::vector<DepthImage> images;
  const std::string dir = TumSequenceDir();
  if (dir.empty()) return images;
  const auto paths = SortedPngs(dir + "/depth");
  for (size_t i = 0; i < paths.size(); i += std::max(every, 1)) {
    if (max_frames > 0 && static_cast<int>(images.size()) >= max_frames) break;
    cv::Mat mat = cv::imread(paths[i], cv::IMREAD_UNCHANGED);
    if (mat.empty() || mat.type() != CV_16UC1) continue;
    DepthImage image;
    image.name = std::filesystem::path(paths[i]).filename().string();
    image.width = mat.cols;
    image.height = mat.rows;
    image.pixels.assign(mat.ptr<uint16_t>(), mat.ptr<uint16_t>() + mat.total());
    images.push_back(std::move(image));
  }
  return images;
}

std::vector<std::string> TumColorPaths() {
  const std::string dir = TumSequenceDir();
  if (dir.empty()) return {};
  return SortedPngs(dir + "/rgb");
}

}  // namespace rgbd::codec::testdata
