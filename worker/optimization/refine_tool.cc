// refine_tool: RefineDepthTrajectory (depth_refinement.h) over a dataset, for measuring it (not one
// of the contract's programs).
//
//   refine_tool DATASET --poses ICP_TRAJ --out REFINED_TRAJ [--cache FILE] [--max-frames N]
//               [--sigma-t M] [--sigma-r DEG] [--pixel-sigma PX] [--loss-scale S] [--no-depth]
//               [--no-reprojection] [--outlier-rounds N] [--window-key-frames N] [--out-color TRAJ]
//               [--readout S] [--fixed-readout] [--huber] [--loops] [--loop-threshold M] [--false-loop]
//
// --loops detects loops among the key frames (DetectLoopClosures on the front end's key-frame
// features, as the pipeline does; the cache is then neither read nor written) and adds
// them to the problem; --false-loop also injects one wrong loop (the first and the middle key frame
// with the true pairs of another loop), to see it rejected.
//
// ICP_TRAJ: the pipeline's trajectory.txt (`rgbd reconstruct --no-rgb`: the depth camera at the
// depth instants, written with the colour timestamps). The front end runs as the pipeline runs it
// (features stage options) on those poses; --cache FILE reuses (or writes) its result. Writes the
// refined depth poses with the input's timestamps and prints JSON: the summary (report.json
// "optimization"), and with ground truth the ATE and the paper's Table 3 measures (mean translational
// / angular error of the relative motion between adjacent key frames) for the input and the refined
// poses.
#include <cstdio>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "common/dataset/associate.h"
#include "common/dataset/dataset.h"
#include "common/dataset/trajectory_io.h"
#include "common/eval/trajectory_eval.h"
#include "common/util/process_stats.h"
#include "worker/features/front_end.h"
#include "worker/optimization/depth_refinement.h"
#include "worker/optimization/front_end_cache.h"
#include "worker/optimization/loop_closure.h"

namespace {

int Fail(const std::string& message) {
  std::fprintf(stderr, "refine_tool: %s\n", message.c_str());
  return 1;
}

// ATE and Table 3 of a trajectory (frame i of `poses` is frame frame_of[i] of the dataset).
nlohmann::json Accuracy(const rgbd::Dataset& dataset, const std::vector<rgbd::StampedPose>& poses,
                        const std::vector<int>& key_frames) {
  const std::vector<rgbd::StampedPose>& gt = dataset.ground_truth();
  if (gt.empty()) return nullptr;
  nlohmann::json out;
  absl::StatusOr<rgbd::TrajectoryEvaluation> eval = rgbd::EvaluateTrajectory(gt, poses);
  if (eval.ok())
    out["ate_rmse_m"] = eval->ate.rmse, out["ate_median_m"] = eval->ate.median, out["ate_max_m"] = eval->ate.max;
  std::vector<double> gt_times, times;
  for (const rgbd::StampedPose& p : gt) gt_times.push_back(p.timestamp);
  for (const rgbd::StampedPose& p : poses) times.push_back(p.timestamp);
  std::vector<rgbd::Rigid3d> truth(poses.size(), rgbd::Rigid3d::Identity()), estimate;
  std::vector<bool> has_truth(poses.size(), false);
  for (const rgbd::TimestampMatch& m : rgbd::AssociateTimestamps(times, gt_times, 0.02)) {
    truth[m.first] = gt[m.second].world_from_camera;
    has_truth[m.first] = true;
  }
  for (const rgbd::StampedPose& p : poses) estimate.push_back(p.world_from_camera);
  const rgbd::AdjacentKeyFrameError table3 = rgbd::MeanAdjacentKeyFrameError(key_frames, estimate, truth, has_truth);
  out["table3"] = {{"key_frame_pairs", table3.pairs},
                   {"translation_m", table3.translation_m},
                   {"rotation_deg", table3.rotation_deg}};
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) return Fail("usage: refine_tool DATASET --poses ICP_TRAJ --out REFINED_TRAJ [options]");
  const std::string dataset_path = argv[1];
  std::string poses_path, out_path, cache_path, color_out_path;
  int window_key_frames = 0;
  bool with_loops = false, false_loop = false;
  rgbd::LoopClosureOptions loop_options;
  rgbd::DatasetOptions dataset_options;
  rgbd::RefinementOptions options;
  for (int k = 2; k < argc; ++k) {
    const std::string arg = argv[k];
    auto next = [&]() -> std::string { return k + 1 < argc ? argv[++k] : "0"; };
    if (arg == "--poses")
      poses_path = next();
    else if (arg == "--out")
      out_path = next();
    else if (arg == "--cache")
      cache_path = next();
    else if (arg == "--out-color")
      color_out_path = next();
    else if (arg == "--max-frames")
      dataset_options.max_frames = std::stoi(next());
    else if (arg == "--sigma-t")
      options.odometry_sigma_translation_m = std::stod(next());
    else if (arg == "--sigma-r")
      options.odometry_sigma_rotation_deg = std::stod(next());
    else if (arg == "--pixel-sigma")
      options.pixel_sigma_px = std::stod(next());
    else if (arg == "--loss-scale")
      options.loss_scale = std::stod(next());
    else if (arg == "--huber")
      options.loss = rgbd::FeatureLoss::kHuber;
    else if (arg == "--readout")
      options.color_row_readout_s = std::stod(next());
    else if (arg == "--fixed-readout")
      options.estimate_readout = false;
    else if (arg == "--no-depth")
      options.use_depth = false;
    else if (arg == "--no-reprojection")
      options.use_reprojection = false;
    else if (arg == "--outlier-rounds")
      options.outlier_rounds = std::stoi(next());
    else if (arg == "--loops")
      with_loops = true;
    else if (arg == "--false-loop")
      with_loops = false_loop = true;
    else if (arg == "--loop-threshold")
      loop_options.ransac_threshold_m = std::stod(next());
    else if (arg == "--window-key-frames")
      window_key_frames = std::stoi(next());
    else
      return Fail("unknown argument " + arg);
  }
  if (poses_path.empty() || out_path.empty()) return Fail("--poses and --out are required");

  absl::StatusOr<rgbd::Dataset> dataset = rgbd::Dataset::Open(dataset_path, dataset_options);
  if (!dataset.ok()) return Fail(std::string(dataset.status().message()));
  absl::StatusOr<std::vector<rgbd::StampedPose>> icp = rgbd::ReadTumTrajectory(poses_path);
  if (!icp.ok()) return Fail(std::string(icp.status().message()));
  // The frames with a pose, in order (the pipeline writes one per frame, colour timestamps).
  rgbd::FramesWithPoses associated = rgbd::AssociateFramesWithPoses(*dataset, *icp);
  const std::vector<size_t>& frame_of = associated.frame_of;
  const std::vector<rgbd::StampedPose>& odometry = associated.poses_of;
  const int num_frames = static_cast<int>(frame_of.size());
  if (num_frames == 0) return Fail("no frame has an ICP pose");

  absl::StatusOr<rgbd::RgbFrontEndResult> front_end = absl::NotFoundError("no cache");
  // The cache holds no key-frame features: loop detection runs the front end again.
  if (!cache_path.empty() && !with_loops) front_end = rgbd::LoadFrontEndCache(cache_path);
  const bool cached = front_end.ok();
  if (!cached) {
    // As the pipeline's features stage (worker/pipeline/pipeline.cc) runs it.
    const rgbd::Rigid3d depth_from_color = dataset->calibration().color_from_depth.inverse();
    std::vector<rgbd::Rigid3d> world_from_color;
    for (const rgbd::StampedPose& pose : odometry)
      world_from_color.push_back(pose.world_from_camera * depth_from_color);
    rgbd::RgbFrontEndOptions front_end_options;
    front_end_options.key_frames.min_correspondence_ratio = 0.05;
    front_end_options.rejection.random_seed = 42;
    front_end_options.keep_key_frame_features = with_loops;
    const rgbd::FrameLoader loader = [&](int i) { return dataset->LoadFrame(frame_of[i]); };
    front_end = rgbd::RunRgbFrontEnd(num_frames, loader, dataset->calibration(), world_from_color, front_end_options);
    if (!front_end.ok()) return Fail(std::string(front_end.status().message()));
    if (!cache_path.empty() && !with_loops) {
      if (absl::Status saved = rgbd::SaveFrontEndCache(cache_path, *front_end); !saved.ok()) {
        return Fail(std::string(saved.message()));
      }
    }
  }
  std::vector<rgbd::LoopEdge> loops;
  rgbd::LoopClosureStats loop_stats;
  if (with_loops) {
    const rgbd::Rigid3d depth_from_color = dataset->calibration().color_from_depth.inverse();
    std::vector<rgbd::Rigid3d> world_from_color;
    for (const rgbd::StampedPose& pose : odometry)
      world_from_color.push_back(pose.world_from_camera * depth_from_color);
    absl::StatusOr<std::vector<rgbd::LoopEdge>> detected =
        rgbd::DetectLoopClosures(front_end->key_frame_features, world_from_color, loop_options, &loop_stats);
    if (!detected.ok()) return Fail(std::string(detected.status().message()));
    loops = std::move(*detected);
    if (false_loop && !loops.empty() && front_end->key_frames.size() > 2) {
      rgbd::LoopEdge wrong = loops.front();
      wrong.frame_a = front_end->key_frames.front();
      wrong.frame_b = front_end->key_frames[front_end->key_frames.size() / 2];
      loops.push_back(wrong);
    }
  }
  absl::StatusOr<rgbd::TrajectoryRefinement> refined =
      window_key_frames > 0
          ? rgbd::RefineSlidingWindow(*front_end, odometry, dataset->calibration(), window_key_frames, options)
          : rgbd::RefineDepthTrajectory(*front_end, odometry, dataset->calibration(), options, loops);
  if (!refined.ok()) return Fail(std::string(refined.status().message()));
  if (absl::Status written = rgbd::WriteTumTrajectory(out_path, refined->world_from_depth); !written.ok()) {
    return Fail(std::string(written.message()));
  }

  nlohmann::json json;
  json["frames"] = num_frames;
  json["key_frames"] = front_end->key_frames.size();
  json["tracks"] = front_end->tracks.size();
  json["from_cache"] = cached;
  json["optimization"] = refined->summary.ToJson();
  if (with_loops) {
    json["loops"] = {{"pairs_considered", loop_stats.pairs_considered},
                     {"pose_candidates", loop_stats.pose_candidates},
                     {"appearance_candidates", loop_stats.appearance_candidates},
                     {"verified", loop_stats.verified},
                     {"rejected_ransac", loop_stats.rejected_ransac},
                     {"rejected_disagreement", loop_stats.rejected_disagreement}};
    std::vector<std::string> edges;
    for (size_t l = 0; l < loops.size(); ++l) {
      edges.push_back(std::to_string(loops[l].frame_a) + "-" + std::to_string(loops[l].frame_b) + ":" +
                      std::to_string(loops[l].points_in_a.size()) + (refined->loop_accepted[l] ? "" : ":rejected"));
    }
    json["loop_edges"] = edges;
  }
  json["icp"] = Accuracy(*dataset, odometry, front_end->key_frames);
  json["refined"] = Accuracy(*dataset, refined->world_from_depth, front_end->key_frames);
  // The colour camera at the colour instants (what TUM's ground truth describes), before and after:
  // the depth instants are up to 20 ms away, 0.3-1 deg of fr1/rpy's rotation.
  std::vector<rgbd::StampedPose> icp_color, refined_color;
  for (int i = 0; i < num_frames; ++i) {
    const double t = dataset->records()[frame_of[i]].color_timestamp;
    icp_color.push_back({t, front_end->world_from_camera[i]});
    refined_color.push_back({t, refined->world_from_color[i]});
  }
  json["icp_color_instants"] = Accuracy(*dataset, icp_color, front_end->key_frames);
  json["refined_color_instants"] = Accuracy(*dataset, refined_color, front_end->key_frames);
  if (!color_out_path.empty()) {
    if (absl::Status written = rgbd::WriteTumTrajectory(color_out_path, refined_color); !written.ok()) {
      return Fail(std::string(written.message()));
    }
  }
  json["peak_rss_mb"] = rgbd::PeakRssMb();
  std::printf("%s\n", json.dump(2).c_str());
  return 0;
}
