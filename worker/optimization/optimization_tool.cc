// optimization_tool: the joint optimization of §3.4.2 over a dataset, for measuring it (not one of
// the contract's programs). Reads the ICP poses (a TUM trajectory from bench/odometry_tool), runs
// the RGB front end (worker/features RunRgbFrontEnd) with them, detects loops among its key frames,
// optimizes, and writes the optimized trajectory (TUM, colour timestamps, world_from_camera).
//
//   optimization_tool DATASET --poses ICP_TRAJ --out OPT_TRAJ [--key-frames-only] [--no-loops]
//                     [--sigma-t M] [--sigma-r DEG] [--loss none|huber|cauchy] [--loss-scale S]
//                     [--pair-offset N] [--max-frames N] [--cache FILE]
//                     [--sigma-scale X] [--loop-every N] [--loop-loss-scale S] [--pixel-sigma PX]
// --cache FILE: reuse (or write) the front end's tracks and the loops, for option sweeps.
//
// Prints JSON: the summary (report.json "optimization"), loop statistics and, when the dataset has
// ground truth, the paper's Table 3 measures (mean translational / angular error of the relative
// motion between adjacent key frames) for the ICP and the optimized poses.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "common/dataset/associate.h"
#include "common/dataset/dataset.h"
#include "common/dataset/trajectory_io.h"
#include "common/util/process_stats.h"
#include "worker/features/front_end.h"
#include "worker/optimization/depth_refinement.h"
#include "worker/optimization/joint_optimization.h"
#include "worker/optimization/loop_closure.h"

namespace {

int Fail(const std::string& message) {
  std::fprintf(stderr, "optimization_tool: %s\n", message.c_str());
  return 1;
}

// A cache of the front end's tracks and key frames and of the detected loops, so that option sweeps
// of the optimization do not rerun SIFT (binary, this tool's own format).
struct FrontEndCache {
  std::vector<rgbd::Track> tracks;
  std::vector<int> key_frames;
  std::vector<rgbd::LoopEdge> loops;
  double focal_length_px = 525.0;
};

template <typename T>
void Put(std::FILE* file, const T& value) {
  std::fwrite(&value, sizeof(T), 1, file);
}
template <typename T>
bool Get(std::FILE* file, T* value) {
  return std::fread(value, sizeof(T), 1, file) == 1;
}

bool SaveCache(const std::string& path, const FrontEndCache& cache) {
  std::FILE* file = std::fopen(path.c_str(), "wb");
  if (file == nullptr) return false;
  Put(file, cache.focal_length_px);
  Put(file, cache.tracks.size());
  for (const rgbd::Track& track : cache.tracks) {
    Put(file, track.observations.size());
    for (const rgbd::TrackObservation& o : track.observations) {
      Put(file, o.frame);
      Put(file, o.pixel);
      Put(file, o.has_point);
      Put(file, o.point_in_world);
    }
  }
  Put(file, cache.key_frames.size());
  for (int k : cache.key_frames) Put(file, k);
  Put(file, cache.loops.size());
  for (const rgbd::LoopEdge& loop : cache.loops) {
    Put(file, loop.frame_a);
    Put(file, loop.frame_b);
    Put(file, loop.a_from_b.matrix());
    Put(file, loop.points_in_a.size());
    for (size_t i = 0; i < loop.points_in_a.size(); ++i) {
      Put(file, loop.points_in_a[i]);
      Put(file, loop.points_in_b[i]);
    }
  }
  return std::fclose(file) == 0;
}

bool LoadCache(const std::string& path, FrontEndCache* cache) {
  std::FILE* file = std::fopen(path.c_str(), "rb");
  if (file == nullptr) return false;
  bool ok = Get(file, &cache->focal_length_px);
  size_t n = 0;
  ok = ok && Get(file, &n);
  cache->tracks.resize(ok ? n : 0);
  for (rgbd::Track& track : cache->tracks) {
    size_t m = 0;
    ok = ok && Get(file, &m);
    track.observations.resize(ok ? m : 0);
    for (rgbd::TrackObservation& o : track.observations) {
      ok = ok && Get(file, &o.frame) && Get(file, &o.pixel) && Get(file, &o.has_point) && Get(file, &o.point_in_world);
    }
  }
  ok = ok && Get(file, &n);
  cache->key_frames.resize(ok ? n : 0);
  for (int& k : cache->key_frames) ok = ok && Get(file, &k);
  ok = ok && Get(file, &n);
  cache->loops.resize(ok ? n : 0);
  for (rgbd::LoopEdge& loop : cache->loops) {
    Eigen::Matrix4d matrix;
    size_t m = 0;
    ok = ok && Get(file, &loop.frame_a) && Get(file, &loop.frame_b) && Get(file, &matrix) && Get(file, &m);
    loop.a_from_b.matrix() = matrix;
    loop.points_in_a.resize(ok ? m : 0);
    loop.points_in_b.resize(ok ? m : 0);
    for (size_t i = 0; ok && i < m; ++i) ok = Get(file, &loop.points_in_a[i]) && Get(file, &loop.points_in_b[i]);
  }
  std::fclose(file);
  return ok;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) return Fail("usage: optimization_tool DATASET --poses ICP_TRAJ --out OPT_TRAJ [options]");
  const std::string dataset_path = argv[1];
  std::string poses_path, out_path, cache_path;
  bool key_frames_only = false, use_loops = true;
  int loop_every = 10;
  double sigma_t = 0.01, sigma_r_deg = 0.5;
  rgbd::DatasetOptions dataset_options;
  rgbd::JointOptimizationOptions options;
  rgbd::RgbFrontEndOptions front_end_options;
  rgbd::LoopClosureOptions loop_options;
  for (int k = 2; k < argc; ++k) {
    const std::string arg = argv[k];
    auto next = [&]() -> std::string {
      if (k + 1 >= argc) return "";
      return argv[++k];
    };
    if (arg == "--poses")
      poses_path = next();
    else if (arg == "--out")
      out_path = next();
    else if (arg == "--key-frames-only")
      key_frames_only = true;
    else if (arg == "--no-loops")
      use_loops = false;
    else if (arg == "--cache")
      cache_path = next();
    else if (arg == "--loop-every")
      loop_every = std::stoi(next());
    else if (arg == "--sigma-scale")
      options.odometry_sigma_scale = std::stod(next());
    else if (arg == "--loop-loss-scale")
      options.loop_loss_scale = std::stod(next());
    else if (arg == "--pixel-sigma")
      options.pixel_sigma_px = std::stod(next());
    else if (arg == "--sigma-t")
      sigma_t = std::stod(next());
    else if (arg == "--sigma-r")
      sigma_r_deg = std::stod(next());
    else if (arg == "--loss-scale")
      options.loss_scale = std::stod(next());
    else if (arg == "--pair-offset")
      options.max_pair_offset = std::stoi(next());
    else if (arg == "--max-frames")
      dataset_options.max_frames = std::stoi(next());
    else if (arg == "--loss") {
      const std::string loss = next();
      if (loss == "none")
        options.loss = rgbd::PointPairLoss::kNone;
      else if (loss == "huber")
        options.loss = rgbd::PointPairLoss::kHuber;
      else if (loss == "cauchy")
        options.loss = rgbd::PointPairLoss::kCauchy;
      else
        return Fail("unknown loss " + loss);
    } else
      return Fail("unknown argument " + arg);
  }
  if (poses_path.empty() || out_path.empty()) return Fail("--poses and --out are required");

  absl::StatusOr<rgbd::Dataset> dataset = rgbd::Dataset::Open(dataset_path, dataset_options);
  if (!dataset.ok()) return Fail(std::string(dataset.status().message()));
  absl::StatusOr<std::vector<rgbd::StampedPose>> icp = rgbd::ReadTumTrajectory(poses_path);
  if (!icp.ok()) return Fail(std::string(icp.status().message()));

  // The frames with an ICP pose, in order.
  const rgbd::FramesWithPoses associated = rgbd::AssociateFramesWithPoses(*dataset, *icp);
  const std::vector<size_t>& frame_of = associated.frame_of;
  std::vector<rgbd::Rigid3d> initial;
  for (const rgbd::StampedPose& pose : associated.poses_of) initial.push_back(pose.world_from_camera);
  const int num_frames = static_cast<int>(frame_of.size());
  if (num_frames == 0) return Fail("no frame has an ICP pose");

  const rgbd::FrameLoader loader = [&](int i) { return dataset->LoadFrame(frame_of[i]); };
  FrontEndCache cache;
  rgbd::LoopClosureStats loop_stats;
  double loop_seconds = 0.0, front_end_seconds = 0.0;
  const bool cached = !cache_path.empty() && LoadCache(cache_path, &cache);
  if (!cached) {
    absl::StatusOr<rgbd::RgbFrontEndResult> front_end =
        rgbd::RunRgbFrontEnd(num_frames, loader, dataset->calibration(), initial, front_end_options);
    if (!front_end.ok()) return Fail(std::string(front_end.status().message()));
    front_end_seconds = front_end->seconds_total;
    cache.tracks = front_end->tracks;
    cache.key_frames = front_end->key_frames;
    cache.focal_length_px = front_end->camera.fx;
    const auto start = std::chrono::steady_clock::now();
    std::vector<rgbd::LoopKeyFrame> key_frames;
    // Loop key frames: the front end's key frames, and every loop_every-th frame (eq. 8 gives few
    // key frames on a rotation-only sequence).
    std::vector<int> loop_frames = cache.key_frames;
    for (int frame = 0; loop_every > 0 && frame < num_frames; frame += loop_every) loop_frames.push_back(frame);
    std::sort(loop_frames.begin(), loop_frames.end());
    loop_frames.erase(std::unique(loop_frames.begin(), loop_frames.end()), loop_frames.end());
    for (int frame : loop_frames) {
      absl::StatusOr<rgbd::RgbdFrame> image = loader(frame);
      if (!image.ok()) return Fail(std::string(image.status().message()));
      absl::StatusOr<rgbd::LoopKeyFrame> key_frame = rgbd::MakeLoopKeyFrame(
          *image, frame, dataset->calibration(), front_end_options.sift, front_end_options.rejection.max_depth_m);
      if (!key_frame.ok()) return Fail(std::string(key_frame.status().message()));
      key_frames.push_back(std::move(*key_frame));
    }
    absl::StatusOr<std::vector<rgbd::LoopEdge>> detected =
        rgbd::DetectLoopClosures(key_frames, initial, loop_options, &loop_stats);
    if (!detected.ok()) return Fail(std::string(detected.status().message()));
    cache.loops = std::move(*detected);
    loop_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    if (!cache_path.empty() && !SaveCache(cache_path, cache)) return Fail("cannot write " + cache_path);
  }
  const std::vector<rgbd::LoopEdge> no_loops;
  const std::vector<rgbd::LoopEdge>& loops = use_loops ? cache.loops : no_loops;

  options.focal_length_px = cache.focal_length_px;
  if (key_frames_only) options.problem_frames = cache.key_frames;
  const std::vector<rgbd::OdometryEdge> odometry =
      rgbd::ConsecutiveOdometryEdges(initial, sigma_t, sigma_r_deg * M_PI / 180.0);
  absl::StatusOr<rgbd::JointOptimizationResult> result =
      rgbd::OptimizeTrajectory(initial, cache.tracks, odometry, loops, options);
  if (!result.ok()) return Fail(std::string(result.status().message()));

  std::vector<rgbd::StampedPose> out;
  for (int i = 0; i < num_frames; ++i) {
    out.push_back({dataset->records()[frame_of[i]].color_timestamp, result->world_from_camera[i]});
  }
  if (absl::Status status = rgbd::WriteTumTrajectory(out_path, out); !status.ok()) {
    return Fail(std::string(status.message()));
  }

  const rgbd::JointOptimizationSummary& s = result->summary;
  nlohmann::json json;
  json["frames"] = num_frames;
  json["key_frames"] = cache.key_frames.size();
  json["tracks"] = cache.tracks.size();
  json["optimization"] = {{"residual_blocks", s.num_residual_blocks},
                          {"point_residuals", s.num_point_residuals},
                          {"odometry_residuals", s.num_odometry_residuals},
                          {"loop_residuals", s.num_loop_residuals},
                          {"problem_frames", s.num_problem_frames},
                          {"iterations", s.num_iterations},
                          {"solves", s.num_solves},
                          {"initial_cost", s.initial_cost},
                          {"final_cost", s.final_cost},
                          {"loops_accepted", s.loops_accepted},
                          {"loops_rejected", s.loops_rejected},
                          {"converged", s.converged},
                          {"seconds", s.seconds}};
  json["loop_detection"] = {{"pairs_considered", loop_stats.pairs_considered},
                            {"pose_candidates", loop_stats.pose_candidates},
                            {"appearance_candidates", loop_stats.appearance_candidates},
                            {"verified", loop_stats.verified},
                            {"rejected_ransac", loop_stats.rejected_ransac},
                            {"rejected_disagreement", loop_stats.rejected_disagreement},
                            {"seconds", loop_seconds}};
  json["seconds_front_end"] = front_end_seconds;
  json["from_cache"] = cached;

  // Table 3 against the ground truth, when there is one.
  const std::vector<rgbd::StampedPose>& gt = dataset->ground_truth();
  if (!gt.empty()) {
    std::vector<double> gt_times;
    for (const rgbd::StampedPose& p : gt) gt_times.push_back(p.timestamp);
    std::vector<double> times;
    for (size_t f : frame_of) times.push_back(dataset->records()[f].color_timestamp);
    std::vector<rgbd::Rigid3d> truth(num_frames, rgbd::Rigid3d::Identity());
    std::vector<bool> has_truth(num_frames, false);
    for (const rgbd::TimestampMatch& m : rgbd::AssociateTimestamps(times, gt_times, 0.02)) {
      truth[m.first] = gt[m.second].world_from_camera;
      has_truth[m.first] = true;
    }
    const rgbd::AdjacentKeyFrameError before =
        rgbd::MeanAdjacentKeyFrameError(cache.key_frames, initial, truth, has_truth);
    const rgbd::AdjacentKeyFrameError after =
        rgbd::MeanAdjacentKeyFrameError(cache.key_frames, result->world_from_camera, truth, has_truth);
    json["table3"] = {{"key_frame_pairs", before.pairs},
                      {"icp", {{"translation_m", before.translation_m}, {"rotation_deg", before.rotation_deg}}},
                      {"optimized", {{"translation_m", after.translation_m}, {"rotation_deg", after.rotation_deg}}}};
  }
  json["peak_rss_mb"] = rgbd::PeakRssMb();
  std::printf("%s\n", json.dump(2).c_str());
  return 0;
}
