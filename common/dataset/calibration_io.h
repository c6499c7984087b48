// Reading and writing calibration files (docs/calibration.md).
//
// The file is YAML (`.yaml`/`.yml`) or JSON (`.json`; other names: JSON when it starts with '{'),
// written by OpenCV's FileStorage and read by the bounded parser of common/dataset/document.h (not by
// FileStorage, whose YAML parser can hang on malformed input). Keys:
//   color: {width, height, fx, fy, cx, cy, dist: [k1, k2, p1, p2, k3]}
//   depth: {...same...}                  (optional; defaults to `color`)
//   color_from_depth: {rotation: 3x3 row-major list of 9, translation: [tx, ty, tz] metres}
//   depth_units_per_metre: 5000          (optional)
//   depth_registered_to_color: 1         (optional; 1 when depth is already in the colour frame)
//   depth_to_color_affine: [a00 a01 a02 a10 a11 a12]  (optional, §3.3.1)
// `rgbd calibrate` may add further keys (rms, standard deviations); readers ignore unknown keys.
#pragma once

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "common/geometry/camera.h"

namespace rgbd {

absl::StatusOr<RgbdCalibration> ReadCalibration(const std::string& path);
absl::Status WriteCalibration(const std::string& path, const RgbdCalibration& calibration);

// A further top-level key written after the standard ones, e.g. `rgbd calibrate`'s `color_rms_px`
// or `color_std` (docs/calibration.md). Written as a list of numbers; readers ignore it.
struct CalibrationExtraKey {
  std::string name;            // [A-Za-z_][A-Za-z0-9_]*, not one of the standard keys
  std::vector<double> values;
};

// WriteCalibration with extra keys; InvalidArgument for a bad or reserved key name.
absl::Status WriteCalibration(const std::string& path, const RgbdCalibration& calibration,
                              const std::vector<CalibrationExtraKey>& extra_keys);

}  // namespace rgbd
