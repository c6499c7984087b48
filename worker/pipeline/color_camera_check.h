// The colour camera checked against the scan before any stage uses it (issue 25, item 3; issue 23:
// the RGB geometry is only right once the colour camera is).
//
// Datasets such as 7-Scenes name one camera (the depth camera's 585 px) for both images, although
// colour and depth come from two cameras that nobody calibrated against each other. A job whose
// calibration came from the dataset or from generic defaults (RgbdCalibration::source "dataset"
// or "fallback"; never a calibration file or a sensor's published values) is checked on the
// depth images' occluding contours (worker/calibration/edge_alignment.h): over frames spread over
// the scan, the colour camera and its offset from the depth camera are estimated, and the estimate
// replaces the given calibration when its edge score is at least `adopt_ratio` times the given
// one's. report.json "calibration.edge_check" says what was measured and what was done.
#pragma once

#include <nlohmann/json.hpp>

#include "absl/status/statusor.h"
#include "common/geometry/camera.h"
#include "worker/pipeline/pipeline.h"

namespace rgbd {

struct ColorCameraCheckOptions {
  int frames = 30;            // spread evenly over the frames the source has
  double adopt_ratio = 1.25;  // the estimate's edge score over the given calibration's
  double depth_min = 0.3;     // the depth used for edges (the job's own range within this)
  double depth_max = 4.0;
};

struct ColorCameraCheck {
  bool run = false;
  bool adopted = false;
  // The estimate when adopted (depth not registered to colour; the source kept, the detail
  // extended), else the given calibration.
  RgbdCalibration calibration;
  nlohmann::json report;  // report.json "calibration.edge_check"
};

// Runs the check when `given.source` is "fallback" or empty, or "dataset" for a registered sensor
// (the dataset described one camera, and the colour camera was taken to be it: 7-Scenes);
// otherwise returns the given calibration with run = false and the reason in the report.
absl::StatusOr<ColorCameraCheck> CheckColorCamera(FrameSource& source, const RgbdCalibration& given,
                                                  const ColorCameraCheckOptions& options);

}  // namespace rgbd
