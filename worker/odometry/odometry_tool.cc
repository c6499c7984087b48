// odometry_tool: runs DepthOdometry over a dataset and writes the trajectory as a TUM file
// (timestamp = the frame's colour timestamp, world_from_camera), for measuring ATE with
// `rgbd eval` or worker/odometry/eval_ate.py. A development tool, not one of the contract's programs.
//
//   odometry_tool DATASET --out TRAJ [--mode frame|keyframe|model] [--prior identity|velocity]
// (--mode model, the default when worker/fusion is built, fuses every frame into a TsdfVolume and
// tracks the next frame against its raycast, with the raycast colour for the photometric term.)
//                 [--photometric W] [--strides FINEST,...] [--gates M,...]
//                 [--bilateral DIAMETER (0 = off)] [--max-frames N] [--every N] [--threads N] [--verbose]
//                 [--no-feature-seed] [--no-distortion] [--iters FINEST,...,COARSEST] [--convergence X] [--loss
//                 none|huber|tukey] [--robust-scale M]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "common/dataset/dataset.h"
#include "common/dataset/trajectory_io.h"
#include "worker/odometry/depth_odometry.h"
#ifdef RGBD_ODOMETRY_TOOL_WITH_FUSION
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "worker/fusion/tsdf_volume.h"
#endif

namespace {

int Fail(const std::string& message) {
  std::fprintf(stderr, "odometry_tool: %s\n", message.c_str());
  return 1;
}

}  // namespace

int main(int argc, char** argv) {
#ifdef RGBD_ODOMETRY_TOOL_WITH_FUSION
  std::string mode = "model";
#else
  std::string mode = "keyframe";
#endif
  std::string dataset_path, out_path, prior = "velocity";
  double photometric = -1.0;
  int max_frames = 0, every = 1, threads = 0, bilateral = -1;
  bool no_feature_seed = false;
  std::string strides, gates;
  double convergence = 0.0;
  bool verbose = false;
  bool no_distortion = false;
  std::string iterations, loss;
  double robust_scale = 0.0;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "odometry_tool: %s needs a value\n", arg.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (arg == "--out") out_path = next();
    else if (arg == "--mode") mode = next();
    else if (arg == "--prior") prior = next();
    else if (arg == "--photometric") photometric = std::stod(next());
    else if (arg == "--strides") strides = next();
    else if (arg == "--gates") gates = next();
    else if (arg == "--bilateral") bilateral = std::stoi(next());
    else if (arg == "--convergence") convergence = std::stod(next());
    else if (arg == "--max-frames") max_frames = std::stoi(next());
    else if (arg == "--every")
      every = std::max(1, std::stoi(next()));
    else if (arg == "--threads") threads = std::stoi(next());
    else if (arg == "--verbose") verbose = true;
    else if (arg == "--no-feature-seed")
      no_feature_seed = true;
    else if (arg == "--no-distortion") no_distortion = true;
    else if (arg == "--iters") iterations = next();
    else if (arg == "--loss") loss = next();
    else if (arg == "--robust-scale") robust_scale = std::stod(next());
    else if (!arg.empty() && arg[0] != '-' && dataset_path.empty()) dataset_path = arg;
    else return Fail("unknown argument " + arg);
  }
  if (dataset_path.empty() || out_path.empty()) return Fail("usage: odometry_tool DATASET --out TRAJ");

  rgbd::DatasetOptions dataset_options;
  dataset_options.max_frames = max_frames;
  dataset_options.every = every;
  auto dataset = rgbd::Dataset::Open(dataset_path, dataset_options);
  if (!dataset.ok()) return Fail(std::string(dataset.status().message()));

  rgbd::DepthOdometryOptions options;
  options.feature_seed = !no_feature_seed;
  if (mode == "keyframe") options.target_mode = rgbd::OdometryTargetMode::kKeyframe;
  else if (mode == "frame") options.target_mode = rgbd::OdometryTargetMode::kPreviousFrame;
  else if (mode != "model") return Fail("unknown --mode " + mode);
  if (prior == "identity") options.motion_prior = rgbd::MotionPrior::kIdentity;
  else if (prior != "velocity") return Fail("unknown --prior " + prior);
  if (photometric >= 0.0) options.icp.photometric_weight = photometric;
  if (!strides.empty()) {
    options.icp.stride_per_level.clear();
    size_t begin = 0;
    while (begin <= strides.size()) {
      const size_t end = std::min(strides.find(',', begin), strides.size());
      options.icp.stride_per_level.push_back(std::stoi(strides.substr(begin, end - begin)));
      begin = end + 1;
    }
  }
  if (!gates.empty()) {
    options.icp.max_correspondence_distance.clear();
    size_t begin = 0;
    while (begin <= gates.size()) {
      const size_t end = std::min(gates.find(',', begin), gates.size());
      options.icp.max_correspondence_distance.push_back(std::stod(gates.substr(begin, end - begin)));
      begin = end + 1;
    }
  }
  if (bilateral >= 0) options.depth.bilateral_diameter = bilateral;
  if (convergence > 0.0) {
    options.icp.convergence_rotation = convergence;
    options.icp.convergence_translation = convergence;
  }
  options.icp.threads = threads;
  if (!iterations.empty()) {
    options.icp.iterations_per_level.clear();
    size_t begin = 0;
    while (begin <= iterations.size()) {
      const size_t end = std::min(iterations.find(',', begin), iterations.size());
      options.icp.iterations_per_level.push_back(std::stoi(iterations.substr(begin, end - begin)));
      begin = end + 1;
    }
  }
  if (loss == "none") options.icp.loss = rgbd::RobustLoss::kNone;
  else if (loss == "tukey") options.icp.loss = rgbd::RobustLoss::kTukey;
  else if (!loss.empty() && loss != "huber") return Fail("unknown --loss " + loss);
  if (robust_scale > 0.0) options.icp.robust_scale = robust_scale;
  rgbd::RgbdCalibration calibration = dataset->calibration();
  if (no_distortion) {
    calibration.depth = calibration.depth.WithoutDistortion();
    calibration.color = calibration.color.WithoutDistortion();
  }
  rgbd::DepthOdometry odometry(calibration, options);
  if (!odometry.status().ok()) return Fail(std::string(odometry.status().message()));

#ifdef RGBD_ODOMETRY_TOOL_WITH_FUSION
  rgbd::TsdfOptions tsdf_options;
  tsdf_options.threads = threads;
  rgbd::TsdfVolume volume(tsdf_options);
  cv::Mat undistorted_depth, undistorted_color, model_grey, model_intensity, map_x, map_y;
  {
    const rgbd::PinholeCamera& c = calibration.color;
    const cv::Matx33d k(c.fx, 0, c.cx, 0, c.fy, c.cy, 0, 0, 1);
    cv::initUndistortRectifyMap(k, std::vector<double>(c.distortion.begin(), c.distortion.end()),
                                cv::noArray(), k, cv::Size(c.width, c.height), CV_32FC1, map_x, map_y);
  }
  const bool model_color = options.icp.photometric_weight > 0.0;
#else
  if (mode == "model") return Fail("--mode model needs worker/fusion (rgbd_fusion), not built");
#endif

  std::vector<rgbd::StampedPose> trajectory;
  std::vector<double> track_ms;
  int fell_back = 0;
  const auto start = std::chrono::steady_clock::now();
  for (size_t i = 0; i < dataset->size(); ++i) {
    auto frame = dataset->LoadFrame(i);
    if (!frame.ok()) return Fail(std::string(frame.status().message()));
    auto result = odometry.Track(*frame);
    if (!result.ok()) return Fail(std::string(result.status().message()));
    track_ms.push_back(1000.0 * result->seconds);
    if (result->fell_back) ++fell_back;
    if (verbose) std::printf("%s\n", result->BriefReport().c_str());
    trajectory.push_back({frame->color_timestamp, result->world_from_camera});
#ifdef RGBD_ODOMETRY_TOOL_WITH_FUSION
    if (mode == "model") {
      odometry.UndistortedDepth(&undistorted_depth);
      const rgbd::PinholeCamera camera = odometry.undistorted_camera();
      if (model_color) {
        cv::remap(frame->color, undistorted_color, map_x, map_y, cv::INTER_LINEAR);
      }
      // As the pipeline: with feature seeding a frame whose alignment was rejected is not fused.
      if (!result->fell_back || !result->feature_seed_available) {
        volume.Integrate(undistorted_depth, model_color ? undistorted_color : cv::Mat(), camera,
                         result->world_from_camera);
      }
      const rgbd::RaycastResult model = volume.Raycast(camera, result->world_from_camera, model_color);
      model_intensity.release();
      if (model_color) {
        cv::cvtColor(model.color_map, model_grey, cv::COLOR_BGR2GRAY);
        model_grey.convertTo(model_intensity, CV_32F, 1.0 / 255.0);
      }
      const absl::Status status = odometry.SetModelTarget(model.vertex_map, model.normal_map, camera,
                                                          result->world_from_camera, model_intensity);
      if (!status.ok()) return Fail(std::string(status.message()));
    }
#endif
  }
  const double total_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  const absl::Status written = rgbd::WriteTumTrajectory(out_path, trajectory);
  if (!written.ok()) return Fail(std::string(written.message()));
  std::vector<double> sorted = track_ms;
  std::sort(sorted.begin(), sorted.end());
  std::printf("{\"frames\": %zu, \"fell_back\": %d, \"track_ms_median\": %.2f, \"track_ms_max\": %.2f, "
              "\"wall_s\": %.2f, \"mode\": \"%s\", \"prior\": \"%s\"}\n",
              trajectory.size(), fell_back, sorted[sorted.size() / 2], sorted.back(), total_s,
              mode.c_str(), prior.c_str());
  return 0;
}
