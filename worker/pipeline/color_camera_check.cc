#include "worker/pipeline/color_camera_check.h"

#include <algorithm>
#include <chrono>

#include "absl/strings/str_format.h"
#include "common/util/status_macros.h"
#include "worker/calibration/edge_alignment.h"

namespace rgbd {

absl::StatusOr<ColorCameraCheck> CheckColorCamera(FrameSource& source, const RgbdCalibration& given,
                                                  const ColorCameraCheckOptions& options) {
  ColorCameraCheck check;
  check.calibration = given;
  const std::string& from = given.source;
  if (!(from.empty() || from == "dataset" || from == "fallback")) {
    check.report = {{"run", false},
                    {"why", absl::StrFormat("the calibration's source is \"%s\": it is not re-estimated", from)}};
    return check;
  }
  // A dataset that calibrates both cameras and the relation between them (a rig's factory
  // calibration, e.g. intrinsic_color.txt + intrinsic_depth.txt + extrinsic_depth_to_color.txt)
  // is a calibration, not a guess. On the Azure Kinect frame the search moves its colour focal
  // length by 4 % and scores 1.40x the factory values from one frame's 289 edges: overfitting, not
  // a correction (docs/calibration.md).
  if (from == "dataset" && !given.depth_registered_to_color) {
    check.report = {{"run", false},
                    {"why", "the dataset calibrates the colour and depth cameras apart: it is not re-estimated"}};
    return check;
  }
  if (source.size() < 2 || options.frames < 1) {
    check.report = {{"run", false}, {"why", "too few frames"}};
    return check;
  }
  const auto start = std::chrono::steady_clock::now();
  EdgeAlignmentOptions edge_options;
  edge_options.edges.depth_min = options.depth_min;
  edge_options.edges.depth_max = options.depth_max;
  std::vector<EdgeFrame> frames;
  const size_t count = std::min<size_t>(options.frames, source.size());
  for (size_t k = 0; k < count; ++k) {
    const size_t i = count > 1 ? k * (source.size() - 1) / (count - 1) : 0;
    ASSIGN_OR_RETURN(const RgbdFrame frame, source.LoadFrame(i));
    if (frame.depth.empty() || frame.color.empty()) continue;
    frames.push_back(MakeEdgeFrame(frame.depth, frame.color, given, edge_options));
  }
  // A registered calibration names one camera for both images: the search starts from it, as two
  // cameras at the same place.
  RgbdCalibration initial = given;
  if (initial.depth_registered_to_color) initial.color_from_depth = Rigid3d::Identity();
  const ColorCameraEstimate estimate = EstimateColorCamera(frames, initial, edge_options);
  check.run = true;
  const double ratio = estimate.initial_score > 0.0 ? estimate.score / estimate.initial_score : 0.0;
  check.adopted = estimate.edges >= 1000 && ratio >= options.adopt_ratio;
  if (check.adopted) {
    check.calibration.color = estimate.color;
    check.calibration.color_from_depth = estimate.color_from_depth;
    check.calibration.depth_registered_to_color = false;
    check.calibration.depth_to_color_affine = {1, 0, 0, 0, 1, 0};
    // The source stays what it was (the contract's four values): the depth camera is still the
    // dataset's; the detail and edge_check say that the colour camera is the scan's estimate.
    check.calibration.source_detail = absl::StrFormat(
        "%s; colour camera and its offset estimated from the depth edges of %zu frames (edge score %.1f -> %.1f, "
        "calibration.edge_check)",
        given.source_detail, frames.size(), estimate.initial_score, estimate.score);
  }
  // How far the estimate moves the depth pixels in colour (a grid of depth pixels at 1 and 3 m).
  double largest_shift = 0.0;
  for (const double z : {1.0, 3.0}) {
    for (int gv = 1; gv <= 3; ++gv) {
      for (int gu = 1; gu <= 3; ++gu) {
        const Eigen::Vector3d point =
            given.depth.Unproject(Eigen::Vector2d(gu * given.depth.width / 4.0, gv * given.depth.height / 4.0), z);
        const Eigen::Vector2d before = initial.color.Project(initial.color_from_depth * point);
        const Eigen::Vector2d after = estimate.color.Project(estimate.color_from_depth * point);
        largest_shift = std::max(largest_shift, (after - before).norm());
      }
    }
  }
  check.report = {{"run", true},
                  {"largest_shift_px", largest_shift},
                  {"frames", frames.size()},
                  {"edges", estimate.edges},
                  {"initial", ColorCameraJson(initial.color, initial.color_from_depth)},
                  {"initial_score", estimate.initial_score},
                  {"estimate", ColorCameraJson(estimate.color, estimate.color_from_depth)},
                  {"score", estimate.score},
                  {"ratio", ratio},
                  {"adopt_ratio", options.adopt_ratio},
                  {"adopted", check.adopted},
                  {"seconds", std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count()}};
  return check;
}

}  // namespace rgbd
