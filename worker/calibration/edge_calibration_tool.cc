// edge_calibration_tool: the colour camera of an uncalibrated two-camera rig estimated from a scan
// (edge_alignment.h): the depth image's occluding contours, projected into colour, must land on
// colour edges. A measurement program (not one of the contract's), for datasets such as 7-Scenes
// whose colour camera is not the depth camera the dataset names (issues 23 and 25).
//
//   edge_calibration_tool DATASET [--frames N] [--calibration FILE] [--max-gap PX] [--out CALIBRATION.json]
//
// N frames (default 30) are spread over the sequence. Prints one JSON object: the initial and the
// estimated colour camera and translation, their scores and the edges counted; --out writes the
// estimate as a calibration file (depth not registered to colour) for `rgbd reconstruct
// --calibration`.
#include <cstdio>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "common/dataset/calibration_io.h"
#include "common/dataset/dataset.h"
#include "worker/calibration/edge_alignment.h"

namespace {

int Fail(const std::string& message) {
  std::fprintf(stderr, "edge_calibration_tool: %s\n", message.c_str());
  return 1;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    return Fail("usage: edge_calibration_tool DATASET [--frames N] [--calibration FILE] [--max-gap PX] [--out FILE]");
  }
  rgbd::DatasetOptions dataset_options;
  int frames_wanted = 30;
  rgbd::EdgeAlignmentOptions options;
  std::string out;
  for (int k = 2; k < argc; ++k) {
    const std::string arg = argv[k];
    if (arg == "--frames" && k + 1 < argc) {
      frames_wanted = std::max(1, std::stoi(argv[++k]));
    } else if (arg == "--calibration" && k + 1 < argc) {
      dataset_options.calibration_file = argv[++k];
    } else if (arg == "--max-gap" && k + 1 < argc) {
      options.edges.max_gap_px = std::max(0, std::stoi(argv[++k]));
    } else if (arg == "--out" && k + 1 < argc) {
      out = argv[++k];
    } else {
      return Fail("unknown argument " + arg);
    }
  }
  absl::StatusOr<rgbd::Dataset> dataset = rgbd::Dataset::Open(argv[1], dataset_options);
  if (!dataset.ok()) return Fail(std::string(dataset.status().message()));
  const rgbd::RgbdCalibration& calibration = dataset->calibration();
  std::vector<rgbd::EdgeFrame> frames;
  const size_t count = std::min<size_t>(frames_wanted, dataset->size());
  for (size_t k = 0; k < count; ++k) {
    const size_t i = count > 1 ? k * (dataset->size() - 1) / (count - 1) : 0;
    absl::StatusOr<rgbd::RgbdFrame> frame = dataset->LoadFrame(i);
    if (!frame.ok()) return Fail(std::string(frame.status().message()));
    frames.push_back(rgbd::MakeEdgeFrame(frame->depth, frame->color, calibration, options));
  }
  const rgbd::ColorCameraEstimate estimate = rgbd::EstimateColorCamera(frames, calibration, options);
  long initial_edges = 0;
  rgbd::EdgeAlignmentScore(frames, calibration.color, calibration.color_from_depth, true, &initial_edges);
  const rgbd::Rigid3d identity = rgbd::Rigid3d::Identity();
  nlohmann::json result = {
      {"frames", count},
      {"initial", rgbd::ColorCameraJson(calibration.color, calibration.color_from_depth)},
      {"initial_score", estimate.initial_score},
      {"initial_edges", initial_edges},
      {"estimate", rgbd::ColorCameraJson(estimate.color, estimate.color_from_depth)},
      {"score", estimate.score},
      {"silhouette_inset_px", estimate.silhouette_inset_px},
      {"edges", estimate.edges},
      {"score_estimate_with_identity_extrinsic", rgbd::EdgeAlignmentScore(frames, estimate.color, identity, true)},
      {"evaluations", estimate.evaluations}};
  if (!out.empty()) {
    rgbd::RgbdCalibration written = calibration;
    written.color = estimate.color;
    written.color_from_depth = estimate.color_from_depth;
    written.depth_registered_to_color = false;
    const absl::Status status = rgbd::WriteCalibration(out, written);
    if (!status.ok()) return Fail(std::string(status.message()));
    result["out"] = out;
  }
  std::printf("%s\n", result.dump(2).c_str());
  return 0;
}
