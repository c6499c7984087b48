// Measures the RGB front end (SIFT, matching, F/H RANSAC, Algorithm 1, key frames) on a dataset.
//
//   rgb_front_end_tool DATASET [--poses TUM_FILE] [--max-frames N] [--uv PX] [--xyz M]
//                      [--paper-three-views] [--window N]
//                      [--contrast C] [--min-overlap R]
//
// The initial poses are read from --poses (a TUM trajectory of the colour camera, e.g. the depth
// odometry's output) or, by default, from the dataset's ground truth; each frame takes the pose
// nearest its colour timestamp (within 0.02 s). Prints one JSON object on stdout.
#include <cstdio>
#include <cstdlib>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "common/dataset/associate.h"
#include "common/dataset/dataset.h"
#include "common/dataset/trajectory_io.h"
#include "common/util/process_stats.h"
#include "worker/features/front_end.h"

namespace {

int Fail(const std::string& message) {
  std::fprintf(stderr, "rgb_front_end_tool: %s\n", message.c_str());
  return 1;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2)
    return Fail(
        "usage: rgb_front_end_tool DATASET [--poses FILE] [--max-frames N] [--uv PX] [--xyz M] [--paper-three-views] "
        "[--window N] [--contrast C] [--min-overlap R]");
  const std::string dataset_path = argv[1];
  std::string poses_path;
  rgbd::DatasetOptions dataset_options;
  rgbd::RgbFrontEndOptions options;
  for (int k = 2; k < argc; ++k) {
    const std::string arg = argv[k];
    auto next = [&]() -> std::string {
      if (k + 1 >= argc) {
        std::fprintf(stderr, "rgb_front_end_tool: %s needs a value\n", arg.c_str());
        std::exit(1);
      }
      return argv[++k];
    };
    if (arg == "--poses")
      poses_path = next();
    else if (arg == "--max-frames")
      dataset_options.max_frames = std::stoi(next());
    else if (arg == "--uv")
      options.rejection.uv_threshold_px = std::stod(next());
    else if (arg == "--xyz")
      options.rejection.xyz_threshold_m = std::stod(next());
    else if (arg == "--window")
      options.match_window = std::stoi(next());
    else if (arg == "--contrast")
      options.sift.contrast_threshold = std::stod(next());
    else if (arg == "--paper-three-views")
      options.rejection.accept_two_view_tracks = false;
    else if (arg == "--min-overlap")
      options.key_frames.min_correspondence_ratio = std::stod(next());
    else if (arg == "--flann-checks")
      options.match.checks = std::stoi(next());
    else
      return Fail("unknown argument " + arg);
  }
  absl::StatusOr<rgbd::Dataset> dataset = rgbd::Dataset::Open(dataset_path, dataset_options);
  if (!dataset.ok()) return Fail(std::string(dataset.status().message()));
  absl::StatusOr<std::vector<rgbd::StampedPose>> loaded = rgbd::PosesOrGroundTruth(*dataset, poses_path);
  if (!loaded.ok()) return Fail(std::string(loaded.status().message()));
  const std::vector<rgbd::StampedPose> poses = *std::move(loaded);
  // Keep the frames that have a pose, in order, with the poses at their colour timestamps.
  const rgbd::FramePoses frame_poses = rgbd::PosesAtColorTimes(*dataset, poses);
  const std::vector<size_t>& frame_of = frame_poses.frame_of;
  const std::vector<rgbd::Rigid3d>& world_from_camera = frame_poses.world_from_camera;
  const rgbd::FrameLoader loader = [&](int i) { return dataset->LoadFrame(frame_of[i]); };
  absl::StatusOr<rgbd::RgbFrontEndResult> result = rgbd::RunRgbFrontEnd(
      static_cast<int>(frame_of.size()), loader, dataset->calibration(), world_from_camera, options);
  if (!result.ok()) return Fail(std::string(result.status().message()));

  nlohmann::json out;
  int64_t features = 0, min_features = -1, max_features = 0;
  double max_seconds = 0;
  for (const rgbd::RgbFrameStats& f : result->frames) {
    features += f.num_features;
    if (min_features < 0 || f.num_features < min_features) min_features = f.num_features;
    if (f.num_features > max_features) max_features = f.num_features;
    max_seconds = std::max(max_seconds, f.seconds);
  }
  const double n = std::max<size_t>(1, result->frames.size());
  int64_t kept_observations = 0, two_view = 0, depth_points = 0;
  for (const rgbd::Track& t : result->tracks) {
    kept_observations += t.observations.size();
    two_view += t.observations.size() == 2;
    depth_points += t.point_from_depth;
  }
  out["frames"] = result->frames.size();
  out["poses_from"] = poses_path.empty() ? "ground truth" : poses_path;
  out["options"] = {{"uv_threshold_px", options.rejection.uv_threshold_px},
                    {"xyz_threshold_m", options.rejection.xyz_threshold_m},
                    {"match_window", options.match_window},
                    {"accept_two_view_tracks", options.rejection.accept_two_view_tracks},
                    {"contrast_threshold", options.sift.contrast_threshold},
                    {"min_correspondence_ratio", options.key_frames.min_correspondence_ratio}};
  out["features_per_frame"] = {{"mean", features / n}, {"min", min_features}, {"max", max_features}};
  out["matched_pairs"] = result->matched_pairs;
  out["pairs_without_model"] = result->pairs_without_model;
  out["rejection"] = {{"matches_in", result->rejection.matches_in},
                      {"rejected_ransac", result->rejection.rejected_ransac},
                      {"rejected_depth_aided", result->rejection.rejected_depth_aided}};
  out["tracks"] = {{"built", result->track_stats.num_tracks},
                   {"conflicting_dropped", result->track_stats.num_conflicting_tracks},
                   {"kept", result->false_match_stats.tracks_kept},
                   {"rejected_too_short", result->false_match_stats.tracks_too_short},
                   {"rejected", result->false_match_stats.tracks_rejected},
                   {"without_depth", result->false_match_stats.tracks_without_depth},
                   {"kept_with_depth_point", depth_points},
                   {"kept_two_view", two_view},
                   {"observations_in", result->false_match_stats.observations_in},
                   {"observations_kept", kept_observations},
                   {"key_frame_tracks", result->KeyFrameTracks(2).size()}};
  out["keyframes"] = result->key_frames.size();
  out["keyframe_indices"] = result->key_frames;
  nlohmann::json key_frames = nlohmann::json::array();
  for (int k : result->key_frames) {
    const rgbd::RgbFrameStats& f = result->frames[k];
    key_frames.push_back(
        {{"frame", k}, {"baseline_m", f.baseline_m}, {"correspondence_ratio", f.correspondence_ratio}});
  }
  out["keyframe_details"] = key_frames;
  out["seconds"] = {{"total", result->seconds_total},
                    {"features", result->seconds_features},
                    {"matching", result->seconds_matching},
                    {"rejection", result->seconds_rejection},
                    {"per_frame_mean", result->seconds_total / n},
                    {"per_frame_max", max_seconds}};
  out["peak_rss_mb"] = rgbd::PeakRssMb();
  std::printf("%s\n", out.dump(2).c_str());
  return 0;
}
