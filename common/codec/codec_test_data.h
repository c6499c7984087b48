// Test and benchmark helper: the real TUM fr1/rpy frames of ../shared/data, read with OpenCV.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace rgbd::codec::testdata {

struct DepthImage {
  std::string name;  // file name
  int width = 0;
  int height = 0;
  std::vector<uint16_t> pixels;  // row-major
};

// The TUM fr1/rpy folder (…/shared/data/tum/rgbd_dataset_freiburg1_rpy), looked up from
// ../shared/data relative to the working directory, then from $RGBD_SOURCE_DIR/../shared/data;
// empty when neither exists.
std::string TumSequenceDir();

// Reads up to max_frames (0 = all) depth PNGs in name order, every `every`-th one.
std::vector<DepthImage> LoadTumDepth(int max_frames = 0, int every = 1);
// Paths of the colour PNGs in name order.
std::vector<std::string> TumColorPaths();

}  // namespace rgbd::codec::testdata
