#include "common/geometry/calibration_check.h"

#include <Eigen/Dense>
#include <cmath>

#include "absl/strings/str_cat.h"

namespace rgbd {
namespace {

absl::Status Invalid(const std::string& prefix, const std::string& field, const std::string& rule, double got) {
  return absl::InvalidArgumentError(absl::StrCat(prefix, field, " must be ", rule, ": got ", got));
}

}  // namespace

absl::Status CheckCamera(const PinholeCamera& camera, const std::string& prefix) {
  for (const auto& [field, side] : {std::pair<const char*, int>{"width", camera.width}, {"height", camera.height}}) {
    if (side < 1 || side > kMaxImageSide) {
      return Invalid(prefix, field, absl::StrCat("in 1..", kMaxImageSide, " pixels"), side);
    }
  }
  const int64_t pixels = int64_t{camera.width} * camera.height;
  if (pixels > kMaxImagePixels) {
    return absl::InvalidArgumentError(absl::StrCat(prefix, "width x height must be at most ", kMaxImagePixels,
                                                   " pixels: got ", camera.width, "x", camera.height));
  }
  for (const auto& [field, focal] : {std::pair<const char*, double>{"fx", camera.fx}, {"fy", camera.fy}}) {
    // Negated so that NaN fails as well.
    if (!(focal > 0.0 && focal <= kMaxFocalLengthPixels)) {
      return Invalid(prefix, field,
                     absl::StrCat("finite and in (0, ", static_cast<int64_t>(kMaxFocalLengthPixels), "]"), focal);
    }
  }
  // The principal point inside the image: outside it, the image is not of this camera.
  if (!(camera.cx >= 0.0 && camera.cx <= camera.width)) {
    return Invalid(prefix, "cx", absl::StrCat("inside the image, in [0, ", camera.width, "]"), camera.cx);
  }
  if (!(camera.cy >= 0.0 && camera.cy <= camera.height)) {
    return Invalid(prefix, "cy", absl::StrCat("inside the image, in [0, ", camera.height, "]"), camera.cy);
  }
  for (size_t i = 0; i < camera.distortion.size(); ++i) {
    if (!(std::abs(camera.distortion[i]) <= kMaxDistortionMagnitude)) {
      return Invalid(prefix, absl::StrCat("distortion[", i, "]"),
                     absl::StrCat("finite with magnitude at most ", static_cast<int64_t>(kMaxDistortionMagnitude)),
                     camera.distortion[i]);
    }
  }
  return absl::OkStatus();
}

absl::Status CheckCalibration(const RgbdCalibration& calibration, const std::string& prefix) {
  if (absl::Status color = CheckCamera(calibration.color, prefix + "color."); !color.ok()) return color;
  if (absl::Status depth = CheckCamera(calibration.depth, prefix + "depth."); !depth.ok()) return depth;
  const Eigen::Matrix3d rotation = calibration.color_from_depth.linear();
  const Eigen::Vector3d translation = calibration.color_from_depth.translation();
  if (!rotation.allFinite() || !translation.allFinite()) {
    return absl::InvalidArgumentError(absl::StrCat(prefix, "color_from_depth must be finite"));
  }
  // A unit quaternion to about 3 decimals gives this; more is not a rotation (the pipeline would
  // scale every depth point by it).
  constexpr double kRotationTolerance = 1e-3;
  if ((rotation.transpose() * rotation - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() > kRotationTolerance ||
      rotation.determinant() <= 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat(prefix, "color_from_depth must be a rotation (a unit quaternion) and a translation"));
  }
  if (!(translation.norm() <= kMaxBaselineMetres)) {
    return Invalid(prefix, "color_from_depth translation", absl::StrCat("at most ", kMaxBaselineMetres, " m long"),
                   translation.norm());
  }
  const double units = calibration.depth_units_per_metre;
  if (!(units > 0.0 && units <= kMaxDepthUnitsPerMetre)) {
    return Invalid(prefix, "depth_units_per_metre",
                   absl::StrCat("finite and in (0, ", static_cast<int64_t>(kMaxDepthUnitsPerMetre), "]"), units);
  }
  const auto& affine = calibration.depth_to_color_affine;
  for (size_t i = 0; i < affine.size(); ++i) {
    if (!std::isfinite(affine[i])) {
      return Invalid(prefix, absl::StrCat("depth_to_color_affine[", i, "]"), "finite", affine[i]);
    }
  }
  // (u_c, v_c) = A (u_d, v_d, 1): a singular 2x2 part maps the depth image onto a line.
  constexpr double kMinAffineDeterminant = 1e-6;
  const double determinant = affine[0] * affine[4] - affine[1] * affine[3];
  if (!(std::abs(determinant) >= kMinAffineDeterminant)) {
    return Invalid(prefix, "depth_to_color_affine", "invertible (the determinant of its 2x2 part not 0)", determinant);
  }
  if (calibration.depth_registered_to_color &&
      (calibration.depth.width != calibration.color.width || calibration.depth.height != calibration.color.height)) {
    return absl::InvalidArgumentError(
        absl::StrCat(prefix, "depth_registered_to_color needs the depth image size to equal the colour's: depth ",
                     calibration.depth.width, "x", calibration.depth.height, ", colour ", calibration.color.width, "x",
                     calibration.color.height));
  }
  return absl::OkStatus();
}

}  // namespace rgbd
