// Measures the SfM and its registration into the depth world on a dataset (not a test).
//
//   sfm_tool DATASET [--poses TUM_FILE | --poses-depth TUM_FILE] [--min-share S] [--no-seeded]
//            [--seeded-min-angle DEG] [--max-frames N] [--min-overlap R] [--uv PX] [--xyz M]
//            [--control track-mean|best-frame] [--out DIR]
//
// Runs RunRgbFrontEnd (initial poses from --poses, a TUM trajectory of the colour camera, from
// --poses-depth, one of the depth camera turned into colour-camera poses by the calibration's
// color_from_depth, or the dataset's ground truth), then RunSfmAndRegister. Writes into DIR (default "."):
//   sfm_keyframes.txt      sfm_from_camera of the registered key frames (up to scale; evaluate with
//                          `rgbd eval --scale`),
//   trajectory_rgb.txt     eq. 19 depthworld_from_camera of the same key frames (metres),
//   initial_keyframes.txt  the initial poses of the same key frames (for comparison),
//   keyframe_images.txt    the key frames' colour image paths (e.g. for COLMAP),
// and prints one JSON object on stdout.
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "common/dataset/associate.h"
#include "common/dataset/dataset.h"
#include "common/dataset/trajectory_io.h"
#include "common/util/process_stats.h"
#include "worker/features/front_end.h"
#include "worker/sfm/sfm_registration.h"

namespace {

int Fail(const std::string& message) {
  std::fprintf(stderr, "sfm_tool: %s\n", message.c_str());
  return 1;
}

nlohmann::json Vec(const Eigen::Vector3d& v) { return {v.x(), v.y(), v.z()}; }

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    return Fail("usage: sfm_tool DATASET [--poses FILE] [--max-frames N] [--min-overlap R] [--uv PX] [--xyz M] "
                "[--control track-mean|best-frame] [--out DIR]");
  }
  const std::string dataset_path = argv[1];
  std::string poses_path, out_dir = ".";
  rgbd::DatasetOptions dataset_options;
  rgbd::RgbFrontEndOptions front_options;
  front_options.key_frames.min_correspondence_ratio = 0.05;
  rgbd::SfmRegistrationOptions options;
  bool sweep = false;
  bool poses_are_depth = false;
  for (int k = 2; k < argc; ++k) {
    const std::string arg = argv[k];
    auto next = [&]() -> std::string {
      if (k + 1 >= argc) {
        std::fprintf(stderr, "sfm_tool: %s needs a value\n", arg.c_str());
        std::exit(1);
      }
      return argv[++k];
    };
    if (arg == "--poses") poses_path = next();
    else if (arg == "--poses-depth") {  // a TUM trajectory of the DEPTH camera (e.g. the pipeline's)
      poses_path = next();
      poses_are_depth = true;
    } else if (arg == "--min-share") options.min_registered_share = std::stod(next());
    else if (arg == "--seeded-points-only") options.seeded.bundle_adjustment.refine_poses = false;
    else if (arg == "--no-seeded") options.seeded_fallback = false;
    else if (arg == "--seeded-min-angle") options.seeded.triangulation.min_triangulation_angle_deg = std::stod(next());
    else if (arg == "--max-frames") dataset_options.max_frames = std::stoi(next());
    else if (arg == "--min-overlap") front_options.key_frames.min_correspondence_ratio = std::stod(next());
    else if (arg == "--uv") front_options.rejection.uv_threshold_px = std::stod(next());
    else if (arg == "--xyz") front_options.rejection.xyz_threshold_m = std::stod(next());
    else if (arg == "--out") out_dir = next();
    else if (arg == "--min-angle") options.sfm.triangulation.min_triangulation_angle_deg = std::stod(next());
    else if (arg == "--min-parallax") options.sfm.relative_pose.min_median_parallax_deg = std::stod(next());
    else if (arg == "--min-pnp") {
      options.sfm.min_pnp_points = std::stoi(next());
      options.sfm.min_pnp_inliers = std::min(options.sfm.min_pnp_inliers, options.sfm.min_pnp_points);
    } else if (arg == "--rigid-threshold") options.registration.rigid.inlier_threshold = std::stod(next());
    else if (arg == "--sweep") sweep = true;
    else if (arg == "--control") {
      const std::string value = next();
      if (value == "track-mean") options.control_points.source = rgbd::DepthPointSource::kTrackDepthMean;
      else if (value == "best-frame") options.control_points.source = rgbd::DepthPointSource::kBestDepthFrame;
      else return Fail("--control takes track-mean or best-frame");
    } else {
      return Fail("unknown argument " + arg);
    }
  }
  absl::StatusOr<rgbd::Dataset> dataset = rgbd::Dataset::Open(dataset_path, dataset_options);
  if (!dataset.ok()) return Fail(std::string(dataset.status().message()));
  std::vector<rgbd::StampedPose> poses;
  if (!poses_path.empty()) {
    absl::StatusOr<std::vector<rgbd::StampedPose>> read = rgbd::ReadTumTrajectory(poses_path);
    if (!read.ok()) return Fail(std::string(read.status().message()));
    poses = *read;
  } else {
    poses = dataset->ground_truth();
  }
  if (poses.empty()) return Fail("no poses (no --poses and no ground truth)");
  std::vector<double> frame_times, pose_times;
  for (const rgbd::FrameRecord& r : dataset->records()) frame_times.push_back(r.color_timestamp);
  for (const rgbd::StampedPose& p : poses) pose_times.push_back(p.timestamp);
  const std::vector<rgbd::TimestampMatch> associated = rgbd::AssociateTimestamps(frame_times, pose_times, 0.02);
  std::vector<size_t> frame_of;
  std::vector<rgbd::Rigid3d> world_from_camera;
  const rgbd::Rigid3d camera_from_pose =
      poses_are_depth ? dataset->calibration().color_from_depth.inverse() : rgbd::Rigid3d::Identity();
  for (const rgbd::TimestampMatch& m : associated) {
    frame_of.push_back(m.first);
    world_from_camera.push_back(poses[m.second].world_from_camera * camera_from_pose);  // colour camera
  }
  const rgbd::FrameLoader loader = [&](int i) { return dataset->LoadFrame(frame_of[i]); };
  absl::StatusOr<rgbd::RgbFrontEndResult> front_end = rgbd::RunRgbFrontEnd(
      static_cast<int>(frame_of.size()), loader, dataset->calibration(), world_from_camera, front_options);
  if (!front_end.ok()) return Fail(std::string(front_end.status().message()));
  absl::StatusOr<rgbd::SfmRegistrationResult> result = rgbd::RunSfmAndRegister(*front_end, world_from_camera, options);
  if (!result.ok()) return Fail(std::string(result.status().message()));

  const rgbd::SfmResult& sfm = result->sfm;
  std::vector<rgbd::StampedPose> sfm_poses, rgb_poses, initial_poses;
  std::ofstream images(out_dir + "/keyframe_images.txt");
  for (int frame : front_end->key_frames) images << dataset->records()[frame_of[frame]].color_path << "\n";
  for (size_t k = 0; k < sfm.registered_frames.size(); ++k) {
    const int frame = sfm.registered_frames[k];
    const double t = dataset->records()[frame_of[frame]].color_timestamp;
    sfm_poses.push_back({t, sfm.sfm_from_camera[k]});
    initial_poses.push_back({t, world_from_camera[frame]});
    if (result->success) rgb_poses.push_back({t, result->depthworld_from_camera[k]});
  }
  auto by_time = [](const rgbd::StampedPose& a, const rgbd::StampedPose& b) { return a.timestamp < b.timestamp; };
  std::sort(sfm_poses.begin(), sfm_poses.end(), by_time);
  std::sort(rgb_poses.begin(), rgb_poses.end(), by_time);
  std::sort(initial_poses.begin(), initial_poses.end(), by_time);
  for (const auto& [name, list] : {std::pair{"sfm_keyframes.txt", &sfm_poses}, std::pair{"trajectory_rgb.txt", &rgb_poses},
                                   std::pair{"initial_keyframes.txt", &initial_poses}}) {
    const absl::Status written = rgbd::WriteTumTrajectory(out_dir + "/" + name, *list);
    if (!written.ok()) return Fail(std::string(written.message()));
  }

  nlohmann::json out;
  out["frames"] = front_end->frames.size();
  out["poses_from"] = poses_path.empty() ? "ground truth" : poses_path;
  out["keyframes"] = front_end->key_frames.size();
  out["keyframe_tracks"] = front_end->KeyFrameTracks(2).size();
  out["front_end_seconds"] = front_end->seconds_total;
  out["sfm_path"] = rgbd::ToString(result->sfm_path);
  out["incremental_registered_images"] = result->incremental_registered_images;
  out["incremental_report"] = result->incremental_report;
  out["seed_mean_distance_m"] = result->seed_mean_distance_m;
  out["sfm"] = {{"success", sfm.success},
                {"status", rgbd::ToString(sfm.status)},
                {"initial_pair", {sfm.initial_frame_a, sfm.initial_frame_b}},
                {"initial_pair_report", sfm.initial_pair.BriefReport()},
                {"initial_pairs_tried", sfm.initial_pairs_tried},
                {"registered_images", sfm.num_registered_images},
                {"unregistered_frames", sfm.unregistered_frames},
                {"points", sfm.num_points},
                {"observations", sfm.num_observations},
                {"reprojection_rmse_px", sfm.reprojection_rmse_px},
                {"seconds", sfm.seconds}};
  const rgbd::ControlPoints& cp = result->control_points;
  out["control_points"] = {{"source", options.control_points.source == rgbd::DepthPointSource::kTrackDepthMean
                                          ? "track-mean" : "best-frame"},
                           {"depth_frame", cp.depth_frame},
                           {"control", cp.control_sfm.size()},
                           {"check", cp.check_sfm.size()},
                           {"without_depth", cp.num_without_depth},
                           {"check_beyond_depth", cp.num_check_beyond_depth}};
  out["success"] = result->success;
  out["message"] = result->message;
  if (result->success) {
    const rgbd::Sim3d& s = result->registration.depthworld_from_sfm;
    const Eigen::Vector3d euler = s.rotation.eulerAngles(0, 1, 2) * 180.0 / M_PI;
    out["registration"] = {{"scale", s.scale},
                           {"scale_algorithm2", result->registration.depthworld_from_sfm_paper.scale},
                           {"rotation_deg_xyz", Vec(euler)},
                           {"translation_m", Vec(s.translation)},
                           {"rigid_inliers", result->registration.rigid.num_inliers},
                           {"inlier_rmse_paper_m", result->registration.inlier_rmse_paper},
                           {"inlier_rmse_refined_m", result->registration.inlier_rmse_refined},
                           {"checkpoints", result->check_points.num_points},
                           {"checkpoint_rmse_m", Vec(result->check_points.rmse)},
                           {"checkpoint_mean_m", Vec(result->check_points.mean)},
                           {"checkpoint_rmse_3d_m", result->check_points.rmse_3d}};
  }
  out["seconds_sfm_and_registration"] = result->seconds;
  if (sweep) {
    // The same front end under other SfM gates (cheap: the SfM takes well under a second here).
    nlohmann::json variants = nlohmann::json::array();
    for (double angle : {1.0, 0.5, 0.25}) {
      for (int pnp : {12, 8, 6}) {
        for (double rigid : {0.03, 0.05}) {
          rgbd::SfmRegistrationOptions v = options;
          v.sfm.triangulation.min_triangulation_angle_deg = angle;
          v.sfm.min_pnp_points = pnp;
          v.sfm.min_pnp_inliers = std::min(v.sfm.min_pnp_inliers, pnp);
          v.registration.rigid.inlier_threshold = rigid;
          absl::StatusOr<rgbd::SfmRegistrationResult> r = rgbd::RunSfmAndRegister(*front_end, world_from_camera, v);
          if (!r.ok()) continue;
          variants.push_back({{"min_angle_deg", angle}, {"min_pnp_points", pnp}, {"rigid_threshold_m", rigid},
                              {"registered", r->sfm.num_registered_images}, {"points", r->sfm.num_points},
                              {"rmse_px", r->sfm.reprojection_rmse_px}, {"success", r->success},
                              {"message", r->message}, {"checkpoints", r->check_points.num_points},
                              {"checkpoint_rmse_m", Vec(r->check_points.rmse)},
                              {"scale", r->registration.depthworld_from_sfm.scale},
                              {"path", rgbd::ToString(r->sfm_path)}});
        }
      }
    }
    out["sweep"] = variants;
    // The seeded SfM (forced: min_registered_share 1) under other triangulation gates.
    nlohmann::json seeded = nlohmann::json::array();
    for (bool refine : {true, false}) for (double angle : {0.5, 1.0, 2.0, 3.0}) {
      for (double rigid : {0.02, 0.03, 0.05}) {
        rgbd::SfmRegistrationOptions v = options;
        v.seeded.bundle_adjustment.refine_poses = refine;
        v.min_registered_share = 1.0;
        v.seeded.triangulation.min_triangulation_angle_deg = angle;
        v.registration.rigid.inlier_threshold = rigid;
        absl::StatusOr<rgbd::SfmRegistrationResult> r = rgbd::RunSfmAndRegister(*front_end, world_from_camera, v);
        if (!r.ok()) continue;
        seeded.push_back({{"refine_poses", refine}, {"seeded_min_angle_deg", angle}, {"rigid_threshold_m", rigid},
                          {"path", rgbd::ToString(r->sfm_path)},
                          {"registered", r->sfm.num_registered_images}, {"points", r->sfm.num_points},
                          {"rmse_px", r->sfm.reprojection_rmse_px}, {"success", r->success},
                          {"message", r->message}, {"rigid_inliers", r->registration.rigid.num_inliers},
                          {"checkpoints", r->check_points.num_points},
                          {"checkpoint_rmse_m", Vec(r->check_points.rmse)},
                          {"scale", r->registration.depthworld_from_sfm.scale},
                          {"seed_mean_distance_m", r->seed_mean_distance_m}});
      }
    }
    out["sweep_seeded"] = seeded;
  }
  out["peak_rss_mb"] = rgbd::PeakRssMb();
  std::printf("%s\n", out.dump(2).c_str());
  return 0;
}
