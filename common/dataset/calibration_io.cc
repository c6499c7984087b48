#include "common/dataset/calibration_io.h"

#include <cctype>
#include <filesystem>
#include <fstream>
#include <opencv2/core.hpp>
#include <vector>

#include "absl/strings/str_cat.h"

namespace rgbd {
namespace {

bool ReadCamera(const cv::FileNode& node, PinholeCamera* camera) {
  if (node.empty() || !node.isMap()) return false;
  camera->width = static_cast<int>(node["width"]);
  camera->height = static_cast<int>(node["height"]);
  camera->fx = static_cast<double>(node["fx"]);
  camera->fy = static_cast<double>(node["fy"]);
  camera->cx = static_cast<double>(node["cx"]);
  camera->cy = static_cast<double>(node["cy"]);
  std::vector<double> dist;
  if (!node["dist"].empty()) node["dist"] >> dist;
  camera->distortion = {0, 0, 0, 0, 0};
  for (size_t i = 0; i < dist.size() && i < 5; ++i) camera->distortion[i] = dist[i];
  return camera->width > 0 && camera->height > 0 && camera->fx > 0 && camera->fy > 0;
}

void WriteCamera(cv::FileStorage& fs, const std::string& name, const PinholeCamera& camera) {
  fs << name << "{";
  fs << "width" << camera.width << "height" << camera.height;
  fs << "fx" << camera.fx << "fy" << camera.fy << "cx" << camera.cx << "cy" << camera.cy;
  fs << "dist" << std::vector<double>(camera.distortion.begin(), camera.distortion.end());
  fs << "}";
}

// The parse proper; OpenCV's FileNode accessors throw cv::Exception (and the standard library
// std::length_error and friends) on malformed nodes, which the caller turns into a status.
absl::StatusOr<RgbdCalibration> ParseCalibration(const cv::FileStorage& fs, const std::string& path) {
  RgbdCalibration calibration;
  if (!ReadCamera(fs["color"], &calibration.color)) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, ": missing or invalid 'color' camera (width, height, fx, fy, cx, cy)"));
  }
  calibration.depth = calibration.color;
  if (!fs["depth"].empty() && !ReadCamera(fs["depth"], &calibration.depth)) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": invalid 'depth' camera"));
  }
  const cv::FileNode relation = fs["color_from_depth"];
  if (!relation.empty()) {
    std::vector<double> rotation, translation;
    relation["rotation"] >> rotation;
    relation["translation"] >> translation;
    if (rotation.size() != 9 || translation.size() != 3) {
      return absl::InvalidArgumentError(
          absl::StrCat(path, ": color_from_depth needs 9 rotation and 3 translation values"));
    }
    calibration.color_from_depth.linear() = Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(rotation.data());
    calibration.color_from_depth.translation() = Eigen::Vector3d(translation[0], translation[1], translation[2]);
  }
  if (!fs["depth_units_per_metre"].empty()) {
    calibration.depth_units_per_metre = static_cast<double>(fs["depth_units_per_metre"]);
  }
  if (!fs["depth_registered_to_color"].empty()) {
    calibration.depth_registered_to_color = static_cast<int>(fs["depth_registered_to_color"]) != 0;
  }
  if (!fs["depth_to_color_affine"].empty()) {
    std::vector<double> affine;
    fs["depth_to_color_affine"] >> affine;
    if (affine.size() != 6) {
      return absl::InvalidArgumentError(absl::StrCat(path, ": depth_to_color_affine needs 6 values"));
    }
    for (int i = 0; i < 6; ++i) calibration.depth_to_color_affine[i] = affine[i];
  }
  return calibration;
}

}  // namespace

namespace {

// A calibration file is YAML or JSON text. OpenCV's parser never returns on some inputs with NUL
// or other control bytes (server/fuzz/findings/calibration/timeout-opencv-yaml-hang), so anything
// that is not text is refused before it gets there.
absl::Status CheckIsText(const std::string& path) {
  std::ifstream file(path, std::ios::binary);
  if (!file) return absl::InvalidArgumentError(absl::StrCat("cannot read calibration file: ", path));
  char c;
  size_t offset = 0;
  while (file.get(c)) {
    const auto byte = static_cast<unsigned char>(c);
    if ((byte < 0x20 && c != '\n' && c != '\r' && c != '\t') || byte == 0x7f) {
      return absl::InvalidArgumentError(
          absl::StrCat("calibration file ", path, " is not text (control byte ", byte, " at offset ", offset, ")"));
    }
    ++offset;
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<RgbdCalibration> ReadCalibration(const std::string& path) {
  if (!std::filesystem::exists(path)) {
    return absl::NotFoundError(absl::StrCat("calibration file not found: ", path));
  }
  if (absl::Status text = CheckIsText(path); !text.ok()) return text;
  cv::FileStorage fs;
  try {
    if (!fs.open(path, cv::FileStorage::READ)) {
      return absl::InvalidArgumentError(absl::StrCat("cannot parse calibration file: ", path));
    }
  } catch (const std::exception& e) {  // cv::Exception, or std::length_error from its parser
    return absl::InvalidArgumentError(absl::StrCat("cannot parse calibration file ", path, ": ", e.what()));
  }
  try {
    return ParseCalibration(fs, path);
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat("malformed calibration file ", path, ": ", e.what()));
  } catch (const std::exception& e) {
    return absl::InvalidArgumentError(absl::StrCat("malformed calibration file ", path, ": ", e.what()));
  }
}

absl::Status WriteCalibration(const std::string& path, const RgbdCalibration& calibration) {
  return WriteCalibration(path, calibration, {});
}

absl::Status WriteCalibration(const std::string& path, const RgbdCalibration& calibration,
                              const std::vector<CalibrationExtraKey>& extra_keys) {
  static const char* const kReserved[] = {"color",
                                          "depth",
                                          "color_from_depth",
                                          "depth_units_per_metre",
                                          "depth_registered_to_color",
                                          "depth_to_color_affine"};
  for (const CalibrationExtraKey& key : extra_keys) {
    bool valid = !key.name.empty() && !std::isdigit(static_cast<unsigned char>(key.name[0]));
    for (char ch : key.name) valid = valid && (std::isalnum(static_cast<unsigned char>(ch)) || ch == '_');
    for (const char* reserved : kReserved) valid = valid && key.name != reserved;
    if (!valid) return absl::InvalidArgumentError(absl::StrCat("invalid extra calibration key '", key.name, "'"));
  }
  cv::FileStorage fs;
  try {
    if (!fs.open(path, cv::FileStorage::WRITE)) {
      return absl::PermissionDeniedError(absl::StrCat("cannot write calibration file: ", path));
    }
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat("cannot write calibration file ", path, ": ", e.what()));
  }
  WriteCamera(fs, "color", calibration.color);
  WriteCamera(fs, "depth", calibration.depth);
  fs << "color_from_depth"
     << "{";
  Eigen::Matrix<double, 3, 3, Eigen::RowMajor> rotation = calibration.color_from_depth.linear();
  fs << "rotation" << std::vector<double>(rotation.data(), rotation.data() + 9);
  const Eigen::Vector3d t = calibration.color_from_depth.translation();
  fs << "translation" << std::vector<double>{t.x(), t.y(), t.z()};
  fs << "}";
  fs << "depth_units_per_metre" << calibration.depth_units_per_metre;
  fs << "depth_registered_to_color" << (calibration.depth_registered_to_color ? 1 : 0);
  fs << "depth_to_color_affine"
     << std::vector<double>(calibration.depth_to_color_affine.begin(), calibration.depth_to_color_affine.end());
  for (const CalibrationExtraKey& key : extra_keys) fs << key.name << key.values;
  fs.release();
  return absl::OkStatus();
}

}  // namespace rgbd
