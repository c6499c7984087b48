// phone_capture_tool: writes a dataset as a phone would capture it, in Stray Scanner's layout
// (dataset.h, `stray`): the colour undistorted (a phone's frames are), the depth resampled onto
// a grid `--depth-scale` times the colour's size in millimetres, every pixel at confidence 2,
// camera_matrix.csv the undistorted colour camera, odometry.csv the frames' colour timestamps
// (the poses are written as identity: the reader does not use them). A development tool for
// measuring the phone path on real data with ground truth (docs/calibration.md, issue 25 item 2),
// not one of the contract's programs. Needs a dataset whose depth is registered to its colour.
//
//   phone_capture_tool DATASET OUT [--depth-scale 0.25] [--max-frames N]
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>

#include "common/dataset/dataset.h"

namespace {

int Fail(const std::string& message) {
  std::cerr << "phone_capture_tool: " << message << "\n";
  return 1;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 3) return Fail("usage: phone_capture_tool DATASET OUT [--depth-scale S] [--max-frames N]");
  const std::string input = argv[1], output = argv[2];
  double scale = 0.25;
  rgbd::DatasetOptions options;
  for (int i = 3; i + 1 < argc; i += 2) {
    const std::string flag = argv[i];
    if (flag == "--depth-scale") {
      scale = std::stod(argv[i + 1]);
    } else if (flag == "--max-frames") {
      options.max_frames = std::stoi(argv[i + 1]);
    } else {
      return Fail("unknown flag " + flag);
    }
  }
  if (!(scale > 0.05 && scale <= 1.0)) return Fail("--depth-scale must be in (0.05, 1]");
  const auto dataset = rgbd::Dataset::Open(input, options);
  if (!dataset.ok()) return Fail(std::string(dataset.status().message()));
  const rgbd::RgbdCalibration& calibration = dataset->calibration();
  if (!calibration.depth_registered_to_color) return Fail("the dataset's depth is not registered to its colour");
  const rgbd::PinholeCamera& c = calibration.color;
  const cv::Matx33d k(c.fx, 0, c.cx, 0, c.fy, c.cy, 0, 0, 1);
  const std::vector<double> distortion(c.distortion.begin(), c.distortion.end());
  cv::Mat map_x, map_y;  // undistorted pixel -> raw pixel
  cv::initUndistortRectifyMap(k, distortion, cv::noArray(), k, cv::Size(c.width, c.height), CV_32FC1, map_x, map_y);
  const int depth_width = static_cast<int>(std::lround(c.width * scale));
  const int depth_height = static_cast<int>(std::lround(c.height * scale));
  namespace fs = std::filesystem;
  for (const char* folder : {"rgb", "depth", "confidence"}) fs::create_directories(fs::path(output) / folder);
  std::ofstream(fs::path(output) / "camera_matrix.csv")
      << c.fx << ",0," << c.cx << "\n0," << c.fy << "," << c.cy << "\n0,0,1\n";
  std::ofstream odometry(fs::path(output) / "odometry.csv");
  odometry << "timestamp, frame, x, y, z, qx, qy, qz, qw\n";
  odometry.precision(17);
  const double units_to_mm = 1000.0 / calibration.depth_units_per_metre;
  for (size_t i = 0; i < dataset->size(); ++i) {
    const auto frame = dataset->LoadFrame(i);
    if (!frame.ok()) return Fail(std::string(frame.status().message()));
    char stem[32];
    std::snprintf(stem, sizeof(stem), "%06zu", i);
    cv::Mat color;
    cv::remap(frame->color, color, map_x, map_y, cv::INTER_LINEAR);
    cv::imwrite((fs::path(output) / "rgb" / (std::string(stem) + ".jpg")).string(), color,
                {cv::IMWRITE_JPEG_QUALITY, 95});
    // Each depth pixel takes the undistorted colour grid's depth at its centre, ((u + 0.5) / s -
    // 0.5) (nearest: no depth is invented across edges).
    cv::Mat depth(depth_height, depth_width, CV_16UC1, cv::Scalar(0));
    for (int v = 0; v < depth_height; ++v) {
      for (int u = 0; u < depth_width; ++u) {
        const double x = (u + 0.5) / scale - 0.5, y = (v + 0.5) / scale - 0.5;
        const int xu = static_cast<int>(std::lround(x)), yu = static_cast<int>(std::lround(y));
        const float rx = map_x.at<float>(yu, xu), ry = map_y.at<float>(yu, xu);
        const int sx = static_cast<int>(std::lround(rx)), sy = static_cast<int>(std::lround(ry));
        if (sx < 0 || sy < 0 || sx >= frame->depth.cols || sy >= frame->depth.rows) continue;
        const double mm = frame->depth.at<uint16_t>(sy, sx) * units_to_mm;
        depth.at<uint16_t>(v, u) = static_cast<uint16_t>(std::min(65535.0, std::round(mm)));
      }
    }
    cv::imwrite((fs::path(output) / "depth" / (std::string(stem) + ".png")).string(), depth);
    cv::imwrite((fs::path(output) / "confidence" / (std::string(stem) + ".png")).string(),
                cv::Mat(depth_height, depth_width, CV_8UC1, cv::Scalar(2)));
    odometry << frame->color_timestamp << ", " << i << ", 0, 0, 0, 0, 0, 0, 1\n";
  }
  std::cout << "wrote " << dataset->size() << " frames to " << output << " (depth " << depth_width << "x"
            << depth_height << ")\n";
  return 0;
}
