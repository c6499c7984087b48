// One RGB-D frame as the pipeline sees it, whatever layout or transport it came from.
#pragma once

#include <string>

#include <opencv2/core.hpp>

namespace rgbd {

struct RgbdFrame {
  int index = 0;                 // position in the (subsampled) sequence, from 0
  double color_timestamp = 0.0;  // seconds, the colour image's capture time
  double depth_timestamp = 0.0;  // seconds, the depth image's capture time
  cv::Mat color;                 // CV_8UC3, BGR order, as OpenCV decodes it
  cv::Mat depth;                 // CV_16UC1, raw units (RgbdCalibration::depth_units_per_metre), 0 = none
};

}  // namespace rgbd
