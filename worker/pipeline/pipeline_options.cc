#include <algorithm>

#include "absl/strings/str_cat.h"
#include "worker/pipeline/pipeline.h"

namespace rgbd {

bool PipelineOptions::Check(std::string* why) const {
  if (!(depth_min >= 0.0)) {
    *why = "depth_min must be >= 0";
  } else if (!(depth_max > depth_min)) {
    *why = "depth_max must be > depth_min";
  } else if (!(voxel_size > 0.001 && voxel_size < 0.5)) {
    *why = "voxel_size must be in (0.001, 0.5) metres";
  } else if (!(truncation >= 2.0 * voxel_size)) {
    *why = "truncation must be at least 2 voxels";
  } else if (!(decimation_error >= 0.0)) {
    *why = "decimation_error must be >= 0";
  } else if (odometry_target != "model" && odometry_target != "keyframe" && odometry_target != "frame") {
    *why = "odometry_target must be model, keyframe or frame";
  } else if (model_raycast_level < 0 || model_raycast_level > 2) {
    *why = "model_raycast_level must be 0, 1 or 2";
  } else if (model_raycast_every < 1 || model_raycast_every > 30) {
    *why = "model_raycast_every must be in [1, 30]";
  } else if (icp_iterations.empty() || icp_iterations.size() > 6 ||
             std::any_of(icp_iterations.begin(), icp_iterations.end(), [](int n) { return n < 0 || n > 100; })) {
    *why = "icp_iterations must list 1 to 6 levels of 0 to 100 iterations";
  } else if (!(dense_max_checkpoint_rmse >= 0.0)) {
    *why = "dense_max_checkpoint_rmse must be >= 0";
  } else if (dense_frame_stride < 0 || dense_frame_stride > 1000) {
    *why = "dense_frame_stride must be in [0, 1000]";
  } else if (dense_max_frames < 3) {
    *why = "dense_max_frames must be >= 3";
  } else if (dense_min_views < 2 || dense_min_views > 8) {
    *why = "dense_min_views must be in [2, 8]";
  } else if (!(dense_max_relative_sigma > 0.0)) {
    *why = "dense_max_relative_sigma must be > 0";
  } else if (!(preview_interval_s >= 0.0)) {
    *why = "preview_interval_s must be >= 0";
  } else if (!(preview_cell_size > 0.0)) {
    *why = "preview_cell_size must be > 0";
  } else if (sliding_window_key_frames < 2 || sliding_window_key_frames > 1000) {
    *why = "sliding_window_key_frames must be in [2, 1000]";
  } else if (sliding_window_every < 1 || sliding_window_every > 1000) {
    *why = "sliding_window_every must be in [1, 1000]";
  } else if (rgb_max_features < 100 || rgb_max_features > 100000) {
    *why = "rgb_max_features must be in [100, 100000]";
  } else if (rgb_sift_first_octave != -1 && rgb_sift_first_octave != 0) {
    *why = "rgb_sift_first_octave must be -1 or 0";
  } else if (!(rgb_sift_contrast_threshold > 0.0 && rgb_sift_contrast_threshold < 1.0)) {
    *why = "rgb_sift_contrast_threshold must be in (0, 1)";
  } else if (rgb_match_checks < 1 || rgb_match_checks > 4096) {
    *why = "rgb_match_checks must be in [1, 4096]";
  } else if (!(rgb_frame_min_rotation_deg >= 0.0 && rgb_frame_min_rotation_deg <= 180.0)) {
    *why = "rgb_frame_min_rotation_deg must be in [0, 180]";
  } else if (!(rgb_frame_min_translation_m >= 0.0 && rgb_frame_min_translation_m <= 100.0)) {
    *why = "rgb_frame_min_translation_m must be in [0, 100]";
  } else if (!(rgb_frame_max_interval_s >= 0.0 && rgb_frame_max_interval_s <= 3600.0)) {
    *why = "rgb_frame_max_interval_s must be in [0, 3600]";
  } else if (refine_max_iterations < 1 || refine_max_iterations > 1000) {
    *why = "refine_max_iterations must be in [1, 1000]";
  } else if (!(refine_gate_max_ratio >= 0.0)) {
    *why = "refine_gate_max_ratio must be >= 0";
  } else if (threads < 0) {
    *why = "threads must be >= 0";
  } else if (draco_position_bits < 1 || draco_position_bits > 30) {
    *why = "draco_position_bits must be in [1, 30]";
  } else if (draco_normal_bits < 0 || draco_normal_bits > 30) {
    *why = "draco_normal_bits must be in [0, 30]";
  } else if (!(color_camera_adopt_ratio >= 1.0)) {
    *why = "color_camera_adopt_ratio must be >= 1";
  } else if (draco_compression_level < 0 || draco_compression_level > 10) {
    *why = "draco_compression_level must be in [0, 10]";
  } else {
    return true;
  }
  return false;
}

nlohmann::json PipelineOptions::ToJson() const {
  return {{"depth_min", depth_min},
          {"depth_max", depth_max},
          {"no_rgb", no_rgb},
          {"voxel_size", voxel_size},
          {"truncation", truncation},
          {"threads", threads},
          {"odometry_target", odometry_target},
          {"model_raycast_level", model_raycast_level},
          {"model_raycast_every", model_raycast_every},
          {"icp_iterations", icp_iterations},
          {"icp_depth_noise_weights", icp_depth_noise_weights},
          {"odometry_feature_seed", odometry_feature_seed},
          {"color_camera_check", color_camera_check},
          {"color_camera_adopt_ratio", color_camera_adopt_ratio},
          {"optimize", optimize},
          {"loop_closure", loop_closure},
          {"icp_information_priors", icp_information_priors},
          {"sliding_window", sliding_window},
          {"sliding_window_key_frames", sliding_window_key_frames},
          {"sliding_window_every", sliding_window_every},
          {"rgb_max_features", rgb_max_features},
          {"rgb_sift_first_octave", rgb_sift_first_octave},
          {"rgb_sift_contrast_threshold", rgb_sift_contrast_threshold},
          {"rgb_match_checks", rgb_match_checks},
          {"rgb_frame_min_rotation_deg", rgb_frame_min_rotation_deg},
          {"rgb_frame_min_translation_m", rgb_frame_min_translation_m},
          {"rgb_frame_max_interval_s", rgb_frame_max_interval_s},
          {"rgb_guided_matching", rgb_guided_matching},
          {"refine_max_iterations", refine_max_iterations},
          {"refine_gate_max_ratio", refine_gate_max_ratio},
          {"sfm_rolling_shutter", sfm_rolling_shutter},
          {"dense", dense},
          {"dense_max_checkpoint_rmse", dense_max_checkpoint_rmse},
          {"dense_frame_stride", dense_frame_stride},
          {"dense_max_frames", dense_max_frames},
          {"dense_min_views", dense_min_views},
          {"dense_max_relative_sigma", dense_max_relative_sigma},
          {"dense_match_only_unexplained", dense_match_only_unexplained},
          {"dense_refine_translation", dense_refine_translation},
          {"decimation_error", decimation_error},
          {"draco_position_bits", draco_position_bits},
          {"draco_compression_level", draco_compression_level},
          {"draco_normal_bits", draco_normal_bits},
          {"random_seed", random_seed},
          {"preview_interval_s", preview_interval_s},
          {"preview_cell_size", preview_cell_size},
          {"range_eval", range_eval}};
}

absl::StatusOr<PipelineOptions> PipelineOptions::FromJson(const nlohmann::json& json) {
  if (json.is_null()) return PipelineOptions{};
  if (!json.is_object()) return absl::InvalidArgumentError("pipeline options must be a JSON object");
  PipelineOptions options;
  try {
    for (const auto& [key, value] : json.items()) {
      if (key == "depth_min") {
        options.depth_min = value.get<double>();
      } else if (key == "depth_max") {
        options.depth_max = value.get<double>();
      } else if (key == "no_rgb") {
        options.no_rgb = value.get<bool>();
      } else if (key == "voxel_size") {
        options.voxel_size = value.get<double>();
      } else if (key == "truncation") {
        options.truncation = value.get<double>();
      } else if (key == "decimation_error") {
        options.decimation_error = value.get<double>();
      } else if (key == "model_raycast_level") {
        options.model_raycast_level = value.get<int>();
      } else if (key == "model_raycast_every") {
        options.model_raycast_every = value.get<int>();
      } else if (key == "icp_iterations") {
        options.icp_iterations = value.get<std::vector<int>>();
      } else if (key == "icp_depth_noise_weights") {
        options.icp_depth_noise_weights = value.get<bool>();
      } else if (key == "odometry_feature_seed") {
        options.odometry_feature_seed = value.get<bool>();
      } else if (key == "color_camera_check") {
        options.color_camera_check = value.get<bool>();
      } else if (key == "color_camera_adopt_ratio") {
        options.color_camera_adopt_ratio = value.get<double>();
      } else if (key == "optimize") {
        options.optimize = value.get<bool>();
      } else if (key == "loop_closure") {
        options.loop_closure = value.get<bool>();
      } else if (key == "sfm_rolling_shutter") {
        options.sfm_rolling_shutter = value.get<bool>();
      } else if (key == "icp_information_priors") {
        options.icp_information_priors = value.get<bool>();
      } else if (key == "sliding_window") {
        options.sliding_window = value.get<bool>();
      } else if (key == "sliding_window_key_frames") {
        options.sliding_window_key_frames = value.get<int>();
      } else if (key == "sliding_window_every") {
        options.sliding_window_every = value.get<int>();
      } else if (key == "rgb_max_features") {
        options.rgb_max_features = value.get<int>();
      } else if (key == "rgb_sift_first_octave") {
        options.rgb_sift_first_octave = value.get<int>();
      } else if (key == "rgb_sift_contrast_threshold") {
        options.rgb_sift_contrast_threshold = value.get<double>();
      } else if (key == "rgb_match_checks") {
        options.rgb_match_checks = value.get<int>();
      } else if (key == "rgb_frame_min_rotation_deg") {
        options.rgb_frame_min_rotation_deg = value.get<double>();
      } else if (key == "rgb_frame_min_translation_m") {
        options.rgb_frame_min_translation_m = value.get<double>();
      } else if (key == "rgb_frame_max_interval_s") {
        options.rgb_frame_max_interval_s = value.get<double>();
      } else if (key == "rgb_guided_matching") {
        options.rgb_guided_matching = value.get<bool>();
      } else if (key == "refine_max_iterations") {
        options.refine_max_iterations = value.get<int>();
      } else if (key == "refine_gate_max_ratio") {
        options.refine_gate_max_ratio = value.get<double>();
      } else if (key == "dense") {
        options.dense = value.get<bool>();
      } else if (key == "dense_max_checkpoint_rmse") {
        options.dense_max_checkpoint_rmse = value.get<double>();
      } else if (key == "dense_frame_stride") {
        options.dense_frame_stride = value.get<int>();
      } else if (key == "dense_max_frames") {
        options.dense_max_frames = value.get<int>();
      } else if (key == "dense_min_views") {
        options.dense_min_views = value.get<int>();
      } else if (key == "dense_max_relative_sigma") {
        options.dense_max_relative_sigma = value.get<double>();
      } else if (key == "dense_match_only_unexplained") {
        options.dense_match_only_unexplained = value.get<bool>();
      } else if (key == "dense_refine_translation") {
        options.dense_refine_translation = value.get<bool>();
      } else if (key == "odometry_target") {
        options.odometry_target = value.get<std::string>();
      } else if (key == "threads") {
        options.threads = value.get<int>();
      } else if (key == "draco_position_bits") {
        options.draco_position_bits = value.get<int>();
      } else if (key == "draco_normal_bits") {
        options.draco_normal_bits = value.get<int>();
      } else if (key == "draco_compression_level") {
        options.draco_compression_level = value.get<int>();
      } else if (key == "random_seed") {
        options.random_seed = value.get<uint64_t>();
      } else if (key == "preview_interval_s") {
        options.preview_interval_s = value.get<double>();
      } else if (key == "preview_cell_size") {
        options.preview_cell_size = value.get<double>();
      } else if (key == "range_eval") {
        options.range_eval = value.get<bool>();
      } else {
        return absl::InvalidArgumentError(absl::StrCat("unknown pipeline option '", key, "'"));
      }
    }
  } catch (const nlohmann::json::exception& e) {
    return absl::InvalidArgumentError(absl::StrCat("bad pipeline option: ", e.what()));
  }
  std::string why;
  if (!options.Check(&why)) return absl::InvalidArgumentError(why);
  return options;
}

}  // namespace rgbd
