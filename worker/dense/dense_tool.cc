// The range-extension experiment of issue #9 on a TUM sequence (a measurement
// tool, not a test).
//
//   dense_tool [DATASET] [--trajectory TUM_FILE] [--depth-cut M]
//   [--keyframe-every N] [--max-frames N]
//              [--no-depth-prior] [--level L] [--threads N] [--out DIR]
//              [--color-focal-scale S]
//
// 1. Poses: the dataset's ground truth (colour camera, associated by timestamp
// within 0.02 s) or a
//    TUM trajectory of the colour camera (--trajectory).
// 2. The depth model: every frame's depth, cut at --depth-cut metres (0: the
// TSDF's 4 m), into a
//    1 cm TSDF; its mesh is the depth-only mesh.
// 3. Every N-th frame is a key frame (its colour, its cut depth, its pose);
// RunDenseEnhancement
//    fills the depth model's holes and meshes the far RGB geometry; the
//    enhanced mesh is the re-extracted depth model merged with the far mesh.
// 4. Measures, against the real depth the cut withheld (on the key frames'
// working-level grid):
//    - per pixel, the consistent RGB depth vs the withheld sensor depth beyond
//    the cut (RMSE, median
//      absolute error; all consistent RGB pixels, and the fused ones);
//    - completeness: the share of withheld depth pixels whose 3D point has a
//    vertex of the
//      enhanced (or depth-only) mesh within 5 cm (vertex distance:
//      conservative, the surface can be nearer than its nearest vertex);
//    - without a cut (--depth-cut 0, best with --no-depth-prior): the RGB depth
//    vs the sensor's
//      within 3 m;
//    - vertices and max range (99.9th percentile vertex distance to the nearest
//    camera centre),
//      depth-only vs enhanced;
//    - the merged RGB point model (all key frames' RGB points averaged per
//    voxel) against the depth-only mesh within 3 m: point-to-surface accuracy
//    and completeness at 5 cm.
// Writes DIR/dense_depth_only.ply, DIR/dense_enhanced.ply, DIR/dense_far.ply,
// DIR/dense_rgb_model.ply (the merged RGB points)
// and prints one JSON object on stdout.
#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <unordered_map>
#include <vector>

#include "common/dataset/associate.h"
#include "common/dataset/dataset.h"
#include "common/dataset/trajectory_io.h"
#include "worker/dense/dense_enhancement.h"
#include "worker/export/ply_io.h"
#include "worker/meshing/marching_cubes.h"
#include "worker/meshing/mesh_cleanup.h"
#include "worker/meshing/mesh_distance.h"

namespace {

int Fail(const std::string& message) {
  std::fprintf(stderr, "dense_tool: %s\n", message.c_str());
  return 1;
}

struct ErrorStats {
  std::vector<double> errors;
  nlohmann::json ToJson() const {
    if (errors.empty()) return {{"n", 0}};
    std::vector<double> abs_errors;
    double sum_sq = 0.0, sum = 0.0;
    for (double e : errors) {
      abs_errors.push_back(std::abs(e));
      sum_sq += e * e;
      sum += e;
    }
    std::nth_element(abs_errors.begin(), abs_errors.begin() + abs_errors.size() / 2, abs_errors.end());
    std::vector<double> signed_errors = errors;
    std::nth_element(signed_errors.begin(), signed_errors.begin() + signed_errors.size() / 2, signed_errors.end());
    return {{"n", errors.size()},
            {"rmse_m", std::sqrt(sum_sq / errors.size())},
            {"mean_m", sum / errors.size()},
            {"median_m", signed_errors[signed_errors.size() / 2]},
            {"median_abs_m", abs_errors[abs_errors.size() / 2]}};
  }
};

// The bin of `value` between sorted `edges` (edges.front() <= value < edges.back()).
size_t BinOf(const std::vector<double>& edges, double value) {
  const size_t upper = std::upper_bound(edges.begin(), edges.end(), value) - edges.begin();
  return std::clamp<size_t>(upper, 1, edges.size() - 1) - 1;
}

// Error statistics per bin, with the bin's bounds under the given keys.
nlohmann::json BinsJson(const std::vector<ErrorStats>& bins, const std::vector<double>& edges, const char* from_key,
                        const char* to_key) {
  nlohmann::json out = nlohmann::json::array();
  for (size_t b = 0; b < bins.size(); ++b) {
    nlohmann::json bin = bins[b].ToJson();
    bin[from_key] = edges[b];
    bin[to_key] = edges[b + 1];
    out.push_back(bin);
  }
  return out;
}

// The pose at time t, interpolated (translation linearly, rotation by slerp)
// between the two poses around t; the nearest pose when t is outside. `poses`
// sorted by time. With fr1/rpy's fast rotations, the nearest 100 Hz
// ground-truth pose is up to 5 ms off, a few tenths of a degree.
rgbd::Rigid3d InterpolatePose(const std::vector<rgbd::StampedPose>& poses, double t) {
  const auto after = std::lower_bound(poses.begin(), poses.end(), t,
                                      [](const rgbd::StampedPose& p, double time) { return p.timestamp < time; });
  if (after == poses.begin()) return poses.front().world_from_camera;
  if (after == poses.end()) return poses.back().world_from_camera;
  const rgbd::StampedPose& a = *(after - 1);
  const rgbd::StampedPose& b = *after;
  const double s = b.timestamp > a.timestamp ? (t - a.timestamp) / (b.timestamp - a.timestamp) : 0.0;
  const Eigen::Quaterniond qa(a.world_from_camera.rotation()), qb(b.world_from_camera.rotation());
  return rgbd::MakeRigid3d(qa.slerp(s, qb),
                           (1 - s) * a.world_from_camera.translation() + s * b.world_from_camera.translation());
}

// One kept RGB depth against the real sensor depth, with its confidence measures, for the gate
// trade-off table (each gate setting applied after the run, on top of the run's own gates).
struct GatedSample {
  float error;           // RGB depth minus sensor depth (metres)
  float cost_ratio;      // uniqueness ratio of the match
  float relative_sigma;  // predicted sigma_z / z
  int views;             // views agreeing, the reference included
  bool within_3m;        // sensor depth <= 3 m
  bool beyond_cut;       // sensor depth beyond the cut (withheld)
  float sensor;          // the sensor depth (metres)
  float sigma;           // predicted sigma_z (metres)
  int key_frame, u, v;
  float sensor_step;  // (max - min) / z of the real sensor depth in the ZNCC window (1 if a hole)
};

// (max - min) / centre of the sensor depth over the window around (u, v); 1 when a pixel of the
// window has no depth: how much of a depth edge (or hole border) the ZNCC window straddles.
float SensorStep(const cv::Mat& depth, int u, int v, int r) {
  float lo = std::numeric_limits<float>::infinity(), hi = 0.0f;
  for (int dv = -r; dv <= r; ++dv) {
    for (int du = -r; du <= r; ++du) {
      const int x = std::clamp(u + du, 0, depth.cols - 1), y = std::clamp(v + dv, 0, depth.rows - 1);
      const float d = depth.at<float>(y, x);
      if (d <= 0.0f) return 1.0f;
      lo = std::min(lo, d);
      hi = std::max(hi, d);
    }
  }
  return (hi - lo) / depth.at<float>(v, u);
}

// The samples as CSV, for plots and analysis outside the tool.
void WriteSamples(const std::string& path, const std::vector<GatedSample>& samples) {
  FILE* file = std::fopen(path.c_str(), "w");
  if (file == nullptr) return;
  std::fprintf(file, "key_frame,u,v,sensor,error,sigma,cost_ratio,views,sensor_step\n");
  for (const GatedSample& g : samples) {
    std::fprintf(file, "%d,%d,%d,%.4f,%.4f,%.5f,%.3f,%d,%.4f\n", g.key_frame, g.u, g.v, g.sensor, g.error, g.sigma,
                 g.cost_ratio, g.views, g.sensor_step);
  }
  std::fclose(file);
}

// RMSE, median and count of the samples passing each (ratio, sigma, views) gate, for the pixels
// selected by `select`; `reference_pixels` is the denominator of the kept share.
nlohmann::json GateTable(const std::vector<GatedSample>& samples, bool (*select)(const GatedSample&),
                         size_t reference_pixels) {
  nlohmann::json table = nlohmann::json::array();
  for (int views : {3, 4}) {
    for (double sigma : {1.0, 0.04, 0.02, 0.01}) {
      for (double ratio : {1.0, 0.9, 0.8, 0.7, 0.6, 0.5}) {
        ErrorStats stats;
        for (const GatedSample& g : samples) {
          if (select(g) && g.views >= views && g.relative_sigma <= sigma && g.cost_ratio <= ratio) {
            stats.errors.push_back(g.error);
          }
        }
        nlohmann::json row = stats.ToJson();
        row["min_views"] = views;
        row["max_relative_sigma"] = sigma;
        row["max_cost_ratio"] = ratio;
        row["share_of_sensor_pixels"] =
            reference_pixels > 0 ? static_cast<double>(stats.errors.size()) / reference_pixels : 0.0;
        table.push_back(row);
      }
    }
  }
  return table;
}

rgbd::TriangleMesh CleanMesh(rgbd::TriangleMesh mesh) {
  rgbd::ComponentOptions components;
  components.min_triangles = 100;
  rgbd::RemoveSmallComponents(&mesh, components);
  return mesh;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "dense_tool: the range-extension experiment of the enhanced "
      "model (issue #9)"};
  std::string dataset_path = "../shared/data/tum/rgbd_dataset_freiburg1_rpy";
  std::string trajectory_path, calibration_path, out_dir = ".";
  double depth_cut = 1.5;
  int keyframe_every = 5, max_frames = 0, level = 1, threads = 2;
  bool refine_translation = false;
  bool no_prior = false, no_refine = false, no_sync = false, no_guard = false;
  double time_offset = 0.0, min_baseline = 0.03, max_angle = 30.0;
  int neighbours = 4, min_views = 3;
  double max_cost = 0.4, slant_deg = 0.0;
  rgbd::DenseOptions defaults;
  double max_refine_deg = 3.0, max_relative_sigma = defaults.max_relative_sigma, far_voxel = 0.04;
  double max_cost_ratio = defaults.max_cost_ratio, disparity_sigma_px = defaults.sweep.disparity_sigma_px;
  app.add_option("dataset", dataset_path, "TUM dataset folder");
  app.add_option("--trajectory", trajectory_path, "TUM trajectory of the colour camera (default: ground truth)");
  app.add_option("--calibration", calibration_path, "calibration file instead of the dataset's");
  bool trajectory_at_depth = false;
  app.add_flag("--trajectory-at-depth", trajectory_at_depth,
               "the --trajectory is the pipeline's trajectory.txt: the depth camera at each frame's depth "
               "instant, stamped with the frame's colour timestamp (re-stamped here with the depth timestamps)");
  app.add_option("--depth-cut", depth_cut, "ignore sensor depth beyond this (metres; 0 = no cut)");
  app.add_option("--keyframe-every", keyframe_every, "every N-th frame is a key frame");
  app.add_option("--max-frames", max_frames, "use at most this many frames (0 = all)");
  app.add_option("--level", level, "matching pyramid level");
  app.add_option("--threads", threads, "threads");
  app.add_flag("--no-depth-prior", no_prior, "match without the sensor depth bounding the search");
  app.add_option("--min-baseline", min_baseline, "neighbour baseline lower bound (metres)");
  app.add_option("--max-angle", max_angle, "neighbour viewing angle upper bound (degrees)");
  double good_angle = defaults.good_triangulation_deg;
  int max_planes = defaults.sweep.max_planes;
  app.add_option("--good-angle", good_angle,
                 "neighbours ranked by triangulation angle around this (degrees; 0 = by baseline)");
  app.add_option("--max-planes", max_planes, "most plane-sweep hypotheses");
  app.add_option("--neighbours", neighbours, "neighbours per reference key frame");
  app.add_option("--time-offset", time_offset, "seconds added to the frame times before the pose look-up");
  app.add_option("--max-refine-deg", max_refine_deg, "largest accepted rotation correction (degrees)");
  app.add_option("--max-relative-sigma", max_relative_sigma, "RGB depths with sigma_z / z above are not fused");
  double readout = 0.02;  // Kinect v1 colour camera (docs/dense.md: chosen on fr1/rpy from 0, 20, 33 ms)
  app.add_option("--rolling-shutter", readout, "colour camera readout time, first to last row (seconds; 0 = off)");
  app.add_option("--max-cost-ratio", max_cost_ratio, "uniqueness gate: best / second-best minimum cost");
  app.add_option("--disparity-sigma-px", disparity_sigma_px, "floor of the disparity error model (pixels)");
  int far_min_triangles = static_cast<int>(defaults.far_min_triangles);
  app.add_option("--far-min-triangles", far_min_triangles, "far mesh pieces smaller than this are removed");
  app.add_option("--far-voxel", far_voxel, "voxel of the coarse TSDF for far geometry (metres)");
  double rgb_model_voxel = 0.02;
  int rgb_model_min_key_frames = 3;
  app.add_option("--rgb-model-min-key-frames", rgb_model_min_key_frames,
                 "key frames whose RGB points must share a voxel of the RGB point model");
  app.add_option("--rgb-model-voxel", rgb_model_voxel,
                 "voxel of the merged RGB point model compared with the depth model (metres)")
      ->check(CLI::Range(0.005, 0.2));
  app.add_flag("--no-depth-sync", no_sync,
               "treat depth and colour as simultaneous (default: the depth is moved to the colour time by the poses)");
  app.add_option("--min-views", min_views, "views that must agree on a depth, the reference included");
  int min_region_pixels = defaults.min_region_pixels;
  app.add_option("--min-region", min_region_pixels,
                 "small-region filter: smallest connected region of kept RGB depths (pixels; 0 = off)");
  app.add_option("--max-cost", max_cost, "largest accepted aggregated 1 - ZNCC");
  app.add_flag("--no-edge-guard", no_guard, "fuse RGB pixels next to sensor-measured ones too");
  app.add_option("--slant-deg", slant_deg, "add plane families tilted by this (degrees; 0 = fronto-parallel only)");
  app.add_flag("--no-pose-refinement", no_refine, "match with the given relative poses");
  app.add_flag("--refine-translation", refine_translation, "pose refinement fits the translation too (6 DOF)");
  bool require_refined = defaults.require_refined_pose;
  app.add_option("--require-refined-pose", require_refined, "match only pairs whose pose refinement was accepted");
  double color_focal_scale = 1.0;
  app.add_option("--color-focal-scale", color_focal_scale,
                 "multiply the colour camera's fx and fy by this (a focal-length sweep: docs/calibration.md)");
  app.add_option("--out", out_dir, "folder for the PLY meshes");
  CLI11_PARSE(app, argc, argv);
  if (keyframe_every < 1) return Fail("--keyframe-every must be >= 1");
  if (!(color_focal_scale > 0.5 && color_focal_scale < 2.0)) return Fail("--color-focal-scale must be in (0.5, 2)");
  const auto wall_start = std::chrono::steady_clock::now();
  const bool sync_motion = !no_sync;

  rgbd::DatasetOptions dataset_options;
  dataset_options.max_frames = max_frames;
  dataset_options.calibration_file = calibration_path;
  absl::StatusOr<rgbd::Dataset> dataset = rgbd::Dataset::Open(dataset_path, dataset_options);
  if (!dataset.ok()) return Fail(std::string(dataset.status().message()));
  rgbd::RgbdCalibration calibration = dataset->calibration();
  calibration.color.fx *= color_focal_scale;
  calibration.color.fy *= color_focal_scale;
  if (calibration.depth_registered_to_color) calibration.depth = calibration.color;
  std::vector<rgbd::StampedPose> poses = dataset->ground_truth();
  if (!trajectory_path.empty()) {
    absl::StatusOr<std::vector<rgbd::StampedPose>> read = rgbd::ReadTumTrajectory(trajectory_path);
    if (!read.ok()) return Fail(std::string(read.status().message()));
    poses = *read;
    if (trajectory_at_depth) {
      // Each pose belongs to the record with its colour timestamp; it was taken at that record's
      // depth timestamp, by the depth camera.
      const rgbd::Rigid3d depth_from_color = dataset->calibration().color_from_depth.inverse();
      std::vector<rgbd::StampedPose> restamped;
      for (const rgbd::StampedPose& pose : poses) {
        for (const rgbd::FrameRecord& r : dataset->records()) {
          if (std::abs(r.color_timestamp - pose.timestamp) < 1e-4) {
            restamped.push_back({r.depth_timestamp, pose.world_from_camera * depth_from_color});
            break;
          }
        }
      }
      std::sort(restamped.begin(), restamped.end(),
                [](const rgbd::StampedPose& a, const rgbd::StampedPose& b) { return a.timestamp < b.timestamp; });
      if (restamped.size() != poses.size()) return Fail("--trajectory-at-depth: a pose matches no colour timestamp");
      poses = std::move(restamped);
    }
  }
  if (poses.empty())
    return Fail(
        "no poses: the dataset has no ground truth and no --trajectory "
        "was given");
  std::vector<double> frame_times, pose_times;
  for (const rgbd::FrameRecord& r : dataset->records()) frame_times.push_back(r.color_timestamp);
  for (const rgbd::StampedPose& p : poses) pose_times.push_back(p.timestamp);
  const std::vector<rgbd::TimestampMatch> matches = rgbd::AssociateTimestamps(frame_times, pose_times, 0.02);

  // The depth model from the cut depth of every posed frame.
  const double sensor_max = depth_cut > 0 ? depth_cut : 4.0;
  rgbd::TsdfOptions tsdf_options;
  tsdf_options.depth_max = sensor_max;
  tsdf_options.threads = threads;
  rgbd::TsdfVolume volume(tsdf_options);
  const rgbd::PinholeCamera& camera = calibration.color;  // TUM depth is registered to colour
  const rgbd::PinholeCamera pinhole = camera.WithoutDistortion();
  cv::Mat map_x, map_y;
  const cv::Matx33d k(camera.fx, 0, camera.cx, 0, camera.fy, camera.cy, 0, 0, 1);
  cv::initUndistortRectifyMap(k, std::vector<double>(camera.distortion.begin(), camera.distortion.end()), cv::noArray(),
                              k, cv::Size(camera.width, camera.height), CV_32FC1, map_x, map_y);
  std::vector<rgbd::KeyFrameView> key_frames, key_frames_uncut;
  std::vector<Eigen::Vector3d> centres;
  const uint16_t cut_raw = static_cast<uint16_t>(std::min(65535.0, sensor_max * calibration.depth_units_per_metre));
  for (size_t m = 0; m < matches.size(); ++m) {
    absl::StatusOr<rgbd::RgbdFrame> frame = dataset->LoadFrame(matches[m].first);
    if (!frame.ok()) return Fail(std::string(frame.status().message()));
    const rgbd::Rigid3d world_from_camera = InterpolatePose(poses, frame_times[matches[m].first] + time_offset);
    // The depth image was taken at its own time: its pose, and the motion to the colour capture.
    const rgbd::Rigid3d world_from_depth_capture =
        InterpolatePose(poses, dataset->records()[matches[m].first].depth_timestamp + time_offset);
    const rgbd::Rigid3d motion = world_from_camera.inverse() * world_from_depth_capture;
    cv::Mat cut = frame->depth.clone();
    cut.setTo(0, cut > cut_raw);
    cv::Mat depth_m, depth_undistorted, colour_undistorted;
    cut.convertTo(depth_m, CV_32F, 1.0 / calibration.depth_units_per_metre);
    cv::remap(depth_m, depth_undistorted, map_x, map_y, cv::INTER_NEAREST);
    cv::remap(frame->color, colour_undistorted, map_x, map_y, cv::INTER_LINEAR);
    volume.Integrate(depth_undistorted, colour_undistorted, pinhole,
                     sync_motion ? world_from_depth_capture : world_from_camera);
    centres.push_back(world_from_camera.translation());
    if (m % keyframe_every == 0) {
      const rgbd::Rigid3d depth_motion = sync_motion ? motion : rgbd::Rigid3d::Identity();
      // Angular velocity of the colour camera (its frame) by the poses 10 ms around the capture.
      const double t = frame_times[matches[m].first] + time_offset;
      const Eigen::AngleAxisd turn(
          (InterpolatePose(poses, t - 0.01).inverse() * InterpolatePose(poses, t + 0.01)).rotation());
      const Eigen::Vector3d angular_velocity = turn.axis() * turn.angle() / 0.02;
      key_frames.push_back(
          {frame->color_timestamp, frame->color, cut, world_from_camera, depth_motion, angular_velocity});
      key_frames_uncut.push_back(
          {frame->color_timestamp, frame->color, frame->depth, world_from_camera, depth_motion, angular_velocity});
    }
  }
  const double fusion_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
  rgbd::MeshingOptions meshing;
  meshing.threads = threads;
  const rgbd::TriangleMesh depth_only = CleanMesh(rgbd::ExtractMesh(volume, meshing));

  rgbd::DenseOptions options;
  options.pyramid_level = level;
  options.min_baseline = min_baseline;
  options.good_triangulation_deg = good_angle;
  options.sweep.max_planes = max_planes;
  options.max_viewing_angle_deg = max_angle;
  options.neighbours = neighbours;
  options.refine_poses = !no_refine;
  options.require_refined_pose = require_refined;
  options.sensor_edge_guard = !no_guard;
  options.min_consistent_views = min_views;
  options.min_region_pixels = min_region_pixels;
  options.sweep.max_cost = max_cost;
  options.sweep.slant_deg = slant_deg;
  options.max_relative_sigma = max_relative_sigma;
  options.max_cost_ratio = max_cost_ratio;
  options.rolling_shutter_readout_s = readout;
  options.sweep.disparity_sigma_px = disparity_sigma_px;
  options.far_voxel_size = far_voxel;
  options.far_min_triangles = static_cast<size_t>(std::max(0, far_min_triangles));
  options.pose_refinement.max_rotation_deg = max_refine_deg;
  options.pose_refinement.refine_translation = refine_translation;
  options.threads = threads;
  options.sensor_depth_max = sensor_max;
  options.sweep.use_depth_prior = !no_prior;
  options.keep_depth_maps = true;
  absl::StatusOr<rgbd::DenseResult> dense = rgbd::RunDenseEnhancement(key_frames, calibration, options, &volume);
  if (!dense.ok()) return Fail(std::string(dense.status().message()));
  const rgbd::TriangleMesh near_enhanced = CleanMesh(rgbd::ExtractMesh(volume, meshing));
  const rgbd::TriangleMesh enhanced = rgbd::MergeMeshes(near_enhanced, dense->far_mesh);

  // The RGB model on its own against the depth model (issue #9: "the RGB geometry agrees with the
  // depth within 3 m"). The per-pixel comparison below scores every key frame's depth map alone;
  // here the kept RGB points of all key frames are merged first, as a model merges them: averaged
  // per voxel (weights 1 / sigma^2), a voxel kept when at least --rgb-model-min-key-frames key
  // frames put a point in it. Accuracy: each merged point within 3 m of a key-frame centre, its
  // point-to-surface distance to the depth-only mesh. Completeness: each depth-only vertex within
  // 3 m, whether a merged RGB point is within 5 cm. An independent check of the stereo only
  // without the depth prior (--no-depth-prior) and without a cut.
  struct VoxelSum {
    Eigen::Vector3d weighted_sum = Eigen::Vector3d::Zero();
    double weight = 0.0;
    int key_frames = 0, last_key_frame = -1;
  };
  std::unordered_map<int64_t, VoxelSum> rgb_voxels;
  for (size_t i = 0; i < key_frames.size(); ++i) {
    const rgbd::DenseDepthMap& map = dense->depth_maps[i];
    if (map.depth.empty()) continue;
    const rgbd::PinholeCamera& cam = dense->camera;
    for (int v = 0; v < map.depth.rows; ++v) {
      for (int u = 0; u < map.depth.cols; ++u) {
        const float z = map.depth.at<float>(v, u), sigma = map.sigma.at<float>(v, u);
        if (!(z > 0.0f) || !(sigma > 0.0f)) continue;
        const Eigen::Vector3d p =
            key_frames[i].world_from_camera * Eigen::Vector3d((u - cam.cx) / cam.fx * z, (v - cam.cy) / cam.fy * z, z);
        const Eigen::Vector3i c = (p / rgb_model_voxel).array().floor().cast<int>();
        VoxelSum& cell = rgb_voxels[rgbd::GridCellKey(c)];
        const double w = 1.0 / (static_cast<double>(sigma) * sigma);
        cell.weighted_sum += w * p;
        cell.weight += w;
        if (cell.last_key_frame != static_cast<int>(i)) ++cell.key_frames, cell.last_key_frame = static_cast<int>(i);
      }
    }
  }
  rgbd::TriangleMesh rgb_model;
  for (const auto& [key, cell] : rgb_voxels) {
    if (cell.key_frames >= rgb_model_min_key_frames) {
      rgb_model.positions.push_back((cell.weighted_sum / cell.weight).cast<float>());
    }
  }
  std::vector<Eigen::Vector3f> key_centres;
  for (const rgbd::KeyFrameView& kf : key_frames)
    key_centres.push_back(kf.world_from_camera.translation().cast<float>());
  auto within_3m_of_a_key_frame = [&](const Eigen::Vector3f& p) {
    for (const Eigen::Vector3f& c : key_centres) {
      if ((p - c).squaredNorm() <= 9.0f) return true;
    }
    return false;
  };
  ErrorStats rgb_model_accuracy;
  size_t rgb_model_beyond_50cm = 0, rgb_model_within_5cm = 0;
  {
    const rgbd::MeshDistance to_depth(depth_only);
    for (const Eigen::Vector3f& p : rgb_model.positions) {
      if (!within_3m_of_a_key_frame(p)) continue;
      const float d = to_depth.Distance(p);
      if (!std::isfinite(d)) {
        ++rgb_model_beyond_50cm;
        continue;
      }
      rgb_model_accuracy.errors.push_back(d);
      rgb_model_within_5cm += d <= 0.05f ? 1 : 0;
    }
  }
  size_t depth_vertices_within_3m = 0, depth_vertices_covered = 0;
  if (!rgb_model.empty()) {
    const rgbd::MeshDistance to_rgb(rgb_model);
    for (const Eigen::Vector3f& p : depth_only.positions) {
      if (!within_3m_of_a_key_frame(p)) continue;
      ++depth_vertices_within_3m;
      depth_vertices_covered += to_rgb.Distance(p) <= 0.05f ? 1 : 0;
    }
  }
  auto share = [](size_t part, size_t whole) { return whole == 0 ? 0.0 : static_cast<double>(part) / whole; };

  // Evaluation against the withheld (uncut) depth on the working-level grid.
  ErrorStats beyond_cut_all, beyond_cut_fused, within_3m;
  const std::vector<double> bin_edges = {0.0, 1.0, 1.5, 2.0, 3.0, 5.0, 100.0};
  std::vector<ErrorStats> by_depth(bin_edges.size() - 1);
  // Within 3 m, by the reference key frame's angular speed (rad/s): motion blur and the rolling
  // shutter's residual grow with it.
  const std::vector<double> speed_edges = {0.0, 0.5, 1.0, 1.5, 100.0};
  std::vector<ErrorStats> by_speed(speed_edges.size() - 1);
  std::vector<Eigen::Vector3f> withheld_points;
  std::vector<GatedSample> gated;
  size_t sensor_within_3m = 0;
  const rgbd::PinholeCamera& grid = dense->camera;
  for (size_t i = 0; i < key_frames_uncut.size(); ++i) {
    absl::StatusOr<rgbd::DenseView> truth = rgbd::PrepareDenseView(key_frames_uncut[i], calibration, level, 100.0);
    if (!truth.ok()) return Fail(std::string(truth.status().message()));
    const cv::Mat& rgb = dense->depth_maps[i].depth;
    const cv::Mat& fused = dense->fused_masks[i];
    for (int v = 0; v < grid.height; ++v) {
      for (int u = 0; u < grid.width; ++u) {
        const float sensor = truth->sensor_depth.at<float>(v, u);
        const float z = rgb.empty() ? 0.0f : rgb.at<float>(v, u);
        if (sensor <= 0.0f) continue;
        sensor_within_3m += sensor <= 3.0f ? 1 : 0;
        if (z > 0.0f) {
          const rgbd::DenseDepthMap& map = dense->depth_maps[i];
          gated.push_back({z - sensor, map.cost_ratio.at<float>(v, u), map.sigma.at<float>(v, u) / z,
                           map.views.at<uint8_t>(v, u), sensor <= 3.0f, depth_cut > 0 && sensor > depth_cut, sensor,
                           map.sigma.at<float>(v, u), static_cast<int>(i), u, v,
                           SensorStep(truth->sensor_depth, u, v, options.sweep.window_radius)});
        }
        if (depth_cut > 0 && sensor > depth_cut) {
          const Eigen::Vector3d in_camera((u - grid.cx) / grid.fx * sensor, (v - grid.cy) / grid.fy * sensor, sensor);
          withheld_points.push_back((key_frames_uncut[i].world_from_camera * in_camera).cast<float>());
          if (z > 0.0f) {
            beyond_cut_all.errors.push_back(z - sensor);
            if (!fused.empty() && fused.at<uint8_t>(v, u) > 0) beyond_cut_fused.errors.push_back(z - sensor);
          }
        }
        if (sensor <= 3.0f && z > 0.0f) {
          within_3m.errors.push_back(z - sensor);
          by_speed[BinOf(speed_edges, key_frames[i].angular_velocity.norm())].errors.push_back(z - sensor);
        }
        if (z > 0.0f && sensor < bin_edges.back()) by_depth[BinOf(bin_edges, sensor)].errors.push_back(z - sensor);
      }
    }
  }
  auto completeness = [&](const rgbd::TriangleMesh& mesh) {
    if (withheld_points.empty()) return 0.0;
    const rgbd::PointGrid vertices(mesh.positions, 0.05f);
    size_t near = 0;
    for (const Eigen::Vector3f& p : withheld_points) near += vertices.Nearest(p).second <= 0.05f ? 1 : 0;
    return static_cast<double>(near) / withheld_points.size();
  };
  // The far mesh against the withheld depth: each far vertex's distance to the
  // nearest withheld point.
  ErrorStats far_vertex_distance;
  size_t far_without_reference = 0;
  if (!withheld_points.empty()) {
    const rgbd::PointGrid withheld(withheld_points, 0.2f);
    for (const Eigen::Vector3f& p : dense->far_mesh.positions) {
      const float d = withheld.Nearest(p).second;
      if (std::isfinite(d)) {
        far_vertex_distance.errors.push_back(d);
      } else {
        ++far_without_reference;
      }
    }
  }

  std::filesystem::create_directories(out_dir);
  for (const auto& [name, mesh] :
       {std::pair<std::string, const rgbd::TriangleMesh*>{"dense_depth_only.ply", &depth_only},
        {"dense_enhanced.ply", &enhanced},
        {"dense_far.ply", &dense->far_mesh},
        {"dense_rgb_model.ply", &rgb_model}}) {
    const absl::Status written = rgbd::WritePly((std::filesystem::path(out_dir) / name).string(), *mesh);
    if (!written.ok()) return Fail(std::string(written.message()));
  }
  WriteSamples((std::filesystem::path(out_dir) / "dense_samples.csv").string(), gated);
  const rgbd::DenseStats& s = dense->stats;
  // The neighbours' baselines and viewing angles (what limits the stereo precision).
  std::vector<double> neighbour_baselines, neighbour_angles;
  {
    std::vector<rgbd::Rigid3d> key_poses;
    for (const rgbd::KeyFrameView& kf : key_frames) key_poses.push_back(kf.world_from_camera);
    for (int i = 0; i < static_cast<int>(key_poses.size()); ++i) {
      for (int n : dense->neighbours[i]) {
        neighbour_baselines.push_back((key_poses[n].translation() - key_poses[i].translation()).norm());
        neighbour_angles.push_back(rgbd::RotationAngleDeg(key_poses[i].inverse() * key_poses[n]));
      }
    }
  }
  auto median = [](std::vector<double> values) {
    if (values.empty()) return 0.0;
    std::nth_element(values.begin(), values.begin() + values.size() / 2, values.end());
    return values[values.size() / 2];
  };
  nlohmann::json report = {
      {"dataset", dataset_path},
      {"poses", trajectory_path.empty() ? "ground truth" : trajectory_path},
      {"color_fx", calibration.color.fx},
      {"color_focal_scale", color_focal_scale},
      {"frames", matches.size()},
      {"key_frames", key_frames.size()},
      {"depth_cut_m", depth_cut},
      {"depth_prior", !no_prior},
      {"pose_refinement", !no_refine},
      {"refine_translation", refine_translation},
      {"edge_guard", !no_guard},
      {"depth_sync", sync_motion},
      {"level", level},
      {"threads", threads},
      {"neighbour_pairs", neighbour_baselines.size()},
      {"neighbour_baseline_median_m", median(neighbour_baselines)},
      {"neighbour_rotation_median_deg", median(neighbour_angles)},
      {"mesh",
       {{"vertices_depth_only", depth_only.num_vertices()},
        {"vertices", enhanced.num_vertices()},
        {"vertices_far", dense->far_mesh.num_vertices()},
        {"max_range_depth_only_m", rgbd::MeshMaxRange(depth_only, centres)},
        {"max_range_m", rgbd::MeshMaxRange(enhanced, centres)}}},
      {"rgb_vs_withheld_depth", {{"all_consistent", beyond_cut_all.ToJson()}, {"fused", beyond_cut_fused.ToJson()}}},
      {"rgb_vs_depth_within_3m", within_3m.ToJson()},
      {"rgb_model_vs_depth_model_within_3m",
       {{"voxel_m", rgb_model_voxel},
        {"min_key_frames", rgb_model_min_key_frames},
        {"rgb_model_points", rgb_model.num_vertices()},
        {"accuracy_point_to_surface", rgb_model_accuracy.ToJson()},
        {"rgb_points_beyond_50cm", rgb_model_beyond_50cm},
        {"rgb_points_within_5cm_share",
         share(rgb_model_within_5cm, rgb_model_accuracy.errors.size() + rgb_model_beyond_50cm)},
        {"depth_vertices", depth_vertices_within_3m},
        {"completeness_5cm", share(depth_vertices_covered, depth_vertices_within_3m)}}},
      {"rgb_vs_depth_by_sensor_depth", BinsJson(by_depth, bin_edges, "from_m", "to_m")},
      {"rgb_vs_depth_within_3m_by_angular_speed", BinsJson(by_speed, speed_edges, "from_rad_per_s", "to_rad_per_s")},
      {"gate_table_within_3m", GateTable(
                                   gated, [](const GatedSample& g) { return g.within_3m; }, sensor_within_3m)},
      {"gate_table_beyond_cut", GateTable(
                                    gated, [](const GatedSample& g) { return g.beyond_cut; }, withheld_points.size())},
      {"completeness_5cm",
       {{"withheld_pixels", withheld_points.size()},
        {"enhanced", completeness(enhanced)},
        {"depth_only", completeness(depth_only)}}},
      {"far_mesh_to_withheld_points", far_vertex_distance.ToJson()},
      {"far_vertices_without_withheld_point_within_20cm", far_without_reference},
      {"dense",
       {{"matched_key_frames", s.matched_key_frames},
        {"matched_pixels", s.matched_pixels},
        {"matched_pairs", s.matched_pairs},
        {"refined_pairs", s.refined_pairs},
        {"mean_rotation_change_deg", s.mean_rotation_change_deg},
        {"consistent_pixels", s.consistent_pixels},
        {"region_removed_pixels", s.region_removed_pixels},
        {"near_pixels_fused", s.near_pixels_fused},
        {"far_pixels_fused", s.far_pixels_fused},
        {"rgb_max_range_m", s.rgb_max_range_m},
        {"mean_planes", s.mean_planes},
        {"matching_cpu_seconds_per_key_frame", s.matching_cpu_seconds_per_key_frame},
        {"cpu_seconds", s.cpu_seconds},
        {"cpu_seconds_per_key_frame", s.cpu_seconds / std::max<size_t>(1, key_frames.size())},
        {"seconds",
         {{"views", s.seconds_views},
          {"matching", s.seconds_matching},
          {"consistency", s.seconds_consistency},
          {"fusion", s.seconds_fusion}}}}},
      {"depth_fusion_seconds", fusion_seconds},
      {"wall_seconds", std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count()}};
  std::printf("%s\n", report.dump(2).c_str());
  return 0;
}
