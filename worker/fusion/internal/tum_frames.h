// Internal benchmark helper: loads the first frames of the TUM fr1/rpy sequence (depth in metres,
// colour, ground-truth world_from_camera) without the dataset library, so the fusion benchmarks
// depend on nothing but OpenCV. Looks for the data in $RGBD_DATA_DIR, ../shared/data (relative to
// the working directory), $RGBD_SOURCE_DIR/../shared/data and /work/shared/data.
#pragma once

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <Eigen/Geometry>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "common/geometry/camera.h"
#include "common/geometry/rigid3.h"

namespace rgbd::internal {

struct TumFrame {
  double timestamp = 0.0;
  cv::Mat depth_m;    // CV_32FC1 metres, 0 = none
  cv::Mat color_bgr;  // CV_8UC3 (the nearest colour image; TUM registers depth to colour)
  Rigid3d world_from_camera = Rigid3d::Identity();
};

inline PinholeCamera Freiburg1Camera() {
  PinholeCamera camera;
  camera.width = 640;
  camera.height = 480;
  camera.fx = 517.3;
  camera.fy = 516.5;
  camera.cx = 318.6;
  camera.cy = 255.3;
  return camera;
}

inline std::string FindTumRpy() {
  std::vector<std::string> roots;
  if (const char* dir = std::getenv("RGBD_DATA_DIR")) roots.push_back(dir);
  roots.push_back("../shared/data");
  if (const char* dir = std::getenv("RGBD_SOURCE_DIR")) roots.push_back(std::string(dir) + "/../shared/data");
  roots.push_back("/work/shared/data");
  for (const std::string& root : roots) {
    const std::string path = root + "/tum/rgbd_dataset_freiburg1_rpy";
    if (std::filesystem::exists(path + "/depth.txt")) return path;
  }
  return "";
}

struct StampedName {
  double timestamp;
  std::string name;
};

inline std::vector<std::vector<std::string>> ReadTumTable(const std::string& path) {
  std::vector<std::vector<std::string>> rows;
  std::ifstream file(path);
  std::string line;
  while (std::getline(file, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::istringstream stream(line);
    std::vector<std::string> fields;
    std::string field;
    while (stream >> field) fields.push_back(field);
    if (!fields.empty()) rows.push_back(fields);
  }
  return rows;
}

// Loads every `every`-th of the first frames, at most max_frames; empty when the data is missing.
inline std::vector<TumFrame> LoadTumRpy(int max_frames, int every = 1) {
  std::vector<TumFrame> frames;
  const std::string root = FindTumRpy();
  if (root.empty()) return frames;
  const auto depth_rows = ReadTumTable(root + "/depth.txt");
  const auto color_rows = ReadTumTable(root + "/rgb.txt");
  const auto truth_rows = ReadTumTable(root + "/groundtruth.txt");
  auto nearest = [](const std::vector<std::vector<std::string>>& rows, double t) {
    size_t best = 0;
    double best_dt = 1e9;
    for (size_t i = 0; i < rows.size(); ++i) {
      const double dt = std::abs(std::stod(rows[i][0]) - t);
      if (dt < best_dt) {
        best_dt = dt;
        best = i;
      }
    }
    return best;
  };
  for (size_t i = 0; i < depth_rows.size() && static_cast<int>(frames.size()) < max_frames; i += every) {
    TumFrame frame;
    frame.timestamp = std::stod(depth_rows[i][0]);
    const cv::Mat raw = cv::imread(root + "/" + depth_rows[i][1], cv::IMREAD_ANYDEPTH);
    if (raw.empty()) continue;
    raw.convertTo(frame.depth_m, CV_32FC1, 1.0 / 5000.0);
    if (!color_rows.empty()) {
      frame.color_bgr = cv::imread(root + "/" + color_rows[nearest(color_rows, frame.timestamp)][1]);
    }
    if (!truth_rows.empty()) {
      const auto& row = truth_rows[nearest(truth_rows, frame.timestamp)];
      const Eigen::Quaterniond rotation(std::stod(row[7]), std::stod(row[4]), std::stod(row[5]),
                                        std::stod(row[6]));
      frame.world_from_camera.linear() = rotation.normalized().toRotationMatrix();
      frame.world_from_camera.translation() =
          Eigen::Vector3d(std::stod(row[1]), std::stod(row[2]), std::stod(row[3]));
    }
    frames.push_back(std::move(frame));
  }
  return frames;
}

}  // namespace rgbd::internal
