#include "common/dataset/calibration_io.h"

#include <cctype>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <opencv2/core.hpp>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/dataset/document.h"
#include "common/util/status_macros.h"

namespace rgbd {
namespace {

// Reads an integer that must be a whole number in [minimum, maximum].
absl::StatusOr<int> ReadInteger(const DocumentNode& node, const std::string& what, int minimum, int maximum) {
  absl::StatusOr<double> value = DocumentNumber(node, what);
  if (!value.ok()) return value.status();
  if (*value != std::floor(*value) || *value < minimum || *value > maximum) {
    const std::string range = absl::StrCat("[", minimum, ", ", maximum, "]");
    return absl::InvalidArgumentError(absl::StrCat(what, ": ", *value, " is not a whole number in ", range));
  }
  return static_cast<int>(*value);
}

absl::Status ReadCamera(const DocumentNode& node, const std::string& name, PinholeCamera* camera) {
  if (!node.IsMap()) return absl::InvalidArgumentError(absl::StrCat("'", name, "' is not a map of camera parameters"));
  auto field = [&](const char* key) -> absl::StatusOr<const DocumentNode*> {
    const DocumentNode* value = node.Find(key);
    if (value == nullptr) return absl::InvalidArgumentError(absl::StrCat("'", name, "' has no '", key, "'"));
    return value;
  };
  constexpr int kMaxImageSide = 1 << 16;
  for (auto [key, out] : {std::pair{"width", &camera->width}, std::pair{"height", &camera->height}}) {
    ASSIGN_OR_RETURN(const DocumentNode* value, field(key));
    ASSIGN_OR_RETURN(*out, ReadInteger(*value, absl::StrCat(name, ".", key), 1, kMaxImageSide));
  }
  for (auto [key, out] : {std::pair{"fx", &camera->fx}, std::pair{"fy", &camera->fy}, std::pair{"cx", &camera->cx},
                          std::pair{"cy", &camera->cy}}) {
    ASSIGN_OR_RETURN(const DocumentNode* value, field(key));
    ASSIGN_OR_RETURN(*out, DocumentNumber(*value, absl::StrCat(name, ".", key)));
  }
  if (!(camera->fx > 0) || !(camera->fy > 0)) {
    return absl::InvalidArgumentError(absl::StrCat("'", name, "': focal lengths must be positive"));
  }
  camera->distortion = {};
  if (const DocumentNode* dist = node.Find("dist"); dist != nullptr) {
    ASSIGN_OR_RETURN(std::vector<double> values, DocumentNumbers(*dist, absl::StrCat(name, ".dist")));
    if (values.size() > kDistortionCoefficients) {  // OpenCV's thin-prism terms would be silently dropped
      return absl::InvalidArgumentError(
          absl::StrCat("'", name, ".dist' has ", values.size(), " coefficients; at most 8 (k1 k2 p1 p2 k3 k4 k5 k6)"));
    }
    for (size_t i = 0; i < values.size(); ++i) camera->distortion[i] = values[i];
  }
  return absl::OkStatus();
}

void WriteCamera(cv::FileStorage& fs, const std::string& name, const PinholeCamera& camera) {
  fs << name << "{";
  fs << "width" << camera.width << "height" << camera.height;
  fs << "fx" << camera.fx << "fy" << camera.fy << "cx" << camera.cx << "cy" << camera.cy;
  fs << "dist" << std::vector<double>(camera.distortion.begin(), camera.distortion.end());
  fs << "}";
}

absl::StatusOr<RgbdCalibration> ParseCalibration(const DocumentNode& root) {
  if (!root.IsMap()) return absl::InvalidArgumentError("not a map of calibration keys");
  RgbdCalibration calibration;
  const DocumentNode* color = root.Find("color");
  if (color == nullptr) {
    return absl::InvalidArgumentError("missing 'color' camera (width, height, fx, fy, cx, cy)");
  }
  RETURN_IF_ERROR(ReadCamera(*color, "color", &calibration.color));
  calibration.depth = calibration.color;
  if (const DocumentNode* depth = root.Find("depth"); depth != nullptr) {
    RETURN_IF_ERROR(ReadCamera(*depth, "depth", &calibration.depth));
  }
  if (const DocumentNode* relation = root.Find("color_from_depth"); relation != nullptr) {
    const DocumentNode* rotation_node = relation->Find("rotation");
    const DocumentNode* translation_node = relation->Find("translation");
    if (rotation_node == nullptr || translation_node == nullptr) {
      return absl::InvalidArgumentError("color_from_depth needs 'rotation' and 'translation'");
    }
    ASSIGN_OR_RETURN(std::vector<double> rotation, DocumentNumbers(*rotation_node, "color_from_depth.rotation"));
    ASSIGN_OR_RETURN(std::vector<double> translation,
                     DocumentNumbers(*translation_node, "color_from_depth.translation"));
    if (rotation.size() != 9 || translation.size() != 3) {
      return absl::InvalidArgumentError("color_from_depth needs 9 rotation and 3 translation values");
    }
    calibration.color_from_depth.linear() = Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(rotation.data());
    calibration.color_from_depth.translation() = Eigen::Vector3d(translation[0], translation[1], translation[2]);
  }
  if (const DocumentNode* units = root.Find("depth_units_per_metre"); units != nullptr) {
    ASSIGN_OR_RETURN(calibration.depth_units_per_metre, DocumentNumber(*units, "depth_units_per_metre"));
    if (!(calibration.depth_units_per_metre > 0)) {
      return absl::InvalidArgumentError("depth_units_per_metre must be positive");
    }
  }
  if (const DocumentNode* registered = root.Find("depth_registered_to_color"); registered != nullptr) {
    ASSIGN_OR_RETURN(const int value, ReadInteger(*registered, "depth_registered_to_color", 0, 1));
    calibration.depth_registered_to_color = value != 0;
  }
  if (const DocumentNode* affine_node = root.Find("depth_to_color_affine"); affine_node != nullptr) {
    ASSIGN_OR_RETURN(std::vector<double> affine, DocumentNumbers(*affine_node, "depth_to_color_affine"));
    if (affine.size() != 6) return absl::InvalidArgumentError("depth_to_color_affine needs 6 values");
    for (int i = 0; i < 6; ++i) calibration.depth_to_color_affine[i] = affine[i];
  }
  return calibration;
}

}  // namespace

absl::StatusOr<RgbdCalibration> ReadCalibration(const std::string& path) {
  std::error_code error;
  if (!std::filesystem::exists(path, error)) {
    return absl::NotFoundError(absl::StrCat("calibration file not found: ", path));
  }
  const auto size = std::filesystem::file_size(path, error);
  if (error || size > kMaxDocumentBytes) {
    return absl::InvalidArgumentError(
        absl::StrCat("calibration file ", path, " is not a readable file of at most ", kMaxDocumentBytes, " bytes"));
  }
  std::ifstream file(path, std::ios::binary);
  if (!file) return absl::InvalidArgumentError(absl::StrCat("cannot read calibration file: ", path));
  const std::string text((std::istreambuf_iterator<char>(file)), std::istreambuf_iterator<char>());
  // JSON by extension or by content (OpenCV's FileStorage guesses the same way); YAML otherwise.
  const std::string extension = std::filesystem::path(path).extension().string();
  const size_t first = text.find_first_not_of(" \t\r\n");
  const bool json = extension == ".json" ||
                    (extension != ".yaml" && extension != ".yml" && first != std::string::npos && text[first] == '{');
  absl::StatusOr<DocumentNode> document = json ? ParseJsonDocument(text) : ParseYamlDocument(text);
  if (!document.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat("cannot parse calibration file ", path, ": ", document.status().message()));
  }
  absl::StatusOr<RgbdCalibration> calibration = ParseCalibration(*document);
  if (!calibration.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("calibration file ", path, ": ", calibration.status().message()));
  }
  return calibration;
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
