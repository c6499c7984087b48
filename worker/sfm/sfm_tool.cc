// Measures the SfM and its registration into the depth world on a dataset (not a test).
//
//   sfm_tool DATASET [--poses TUM_FILE | --poses-depth TUM_FILE] [--min-share S] [--no-seeded]
//            [--seeded-min-angle DEG] [--max-frames N] [--min-overlap R] [--uv PX] [--xyz M]
//            [--control track-mean|best-frame] [--readout S [--readout-rotation-only]] [--out DIR]
//
// --readout S unrolls the observations to each frame's colour timestamp (rolling shutter of
// readout S seconds, worker/features/rolling_shutter.h), as the pipeline does with the joint
// optimization's estimate (report.json optimization.readout_s).
// Runs RunRgbFrontEnd (initial poses from --poses, a TUM trajectory of the colour camera, from
// --poses-depth, one of the depth camera turned into colour-camera poses by the calibration's
// color_from_depth, or the dataset's ground truth), then RunSfmAndRegister. Writes into DIR (default "."):
//   sfm_keyframes.txt      sfm_from_camera of the registered key frames (up to scale; evaluate with
//                          `rgbd eval --scale`),
//   trajectory_rgb.txt     eq. 19 depthworld_from_camera of the same key frames (metres),
//   initial_keyframes.txt  the initial poses of the same key frames (for comparison),
//   keyframe_images.txt    the key frames' colour image paths (e.g. for COLMAP),
// and prints one JSON object on stdout.
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <set>
#include <string>
#include <vector>

#include "common/dataset/associate.h"
#include "common/dataset/dataset.h"
#include "common/dataset/trajectory_io.h"
#include "common/util/process_stats.h"
#include "worker/features/front_end.h"
#include "worker/features/rolling_shutter.h"
#include "worker/features/track_refinement.h"
#include "worker/sfm/sfm_registration.h"

namespace {

int Fail(const std::string& message) {
  std::fprintf(stderr, "sfm_tool: %s\n", message.c_str());
  return 1;
}

nlohmann::json Vec(const Eigen::Vector3d& v) { return {v.x(), v.y(), v.z()}; }

// The front end's result (what the SfM needs: key frames, camera, tracks) as text, so SfM and
// registration experiments can rerun in a second instead of the front end's minutes.
bool SaveFrontEnd(const std::string& path, const rgbd::RgbFrontEndResult& r) {
  std::FILE* f = std::fopen(path.c_str(), "w");
  if (f == nullptr) return false;
  const rgbd::PinholeCamera& c = r.camera;
  std::fprintf(f, "camera %d %d %.17g %.17g %.17g %.17g\nframes %zu\nkey_frames %zu", c.width, c.height, c.fx, c.fy,
               c.cx, c.cy, r.frames.size(), r.key_frames.size());
  for (int k : r.key_frames) std::fprintf(f, " %d", k);
  std::fprintf(f, "\nposes %zu %d\n", r.world_from_camera.size(), r.poses_retimed ? 1 : 0);
  for (const rgbd::Rigid3d& pose : r.world_from_camera) {
    const Eigen::Quaterniond q(pose.rotation());
    std::fprintf(f, "%.17g %.17g %.17g %.17g %.17g %.17g %.17g\n", pose.translation().x(), pose.translation().y(),
                 pose.translation().z(), q.x(), q.y(), q.z(), q.w());
  }
  std::fprintf(f, "tracks %zu\n", r.tracks.size());
  for (const rgbd::Track& t : r.tracks) {
    std::fprintf(f, "%d %d %.17g %.17g %.17g %zu\n", t.has_point ? 1 : 0, t.point_from_depth ? 1 : 0,
                 t.point_in_world.x(), t.point_in_world.y(), t.point_in_world.z(), t.observations.size());
    for (const rgbd::TrackObservation& o : t.observations) {
      std::fprintf(f, "%d %d %.17g %.17g %d %.17g %.17g %.17g\n", o.frame, o.keypoint, o.pixel.x(), o.pixel.y(),
                   o.has_point ? 1 : 0, o.point_in_world.x(), o.point_in_world.y(), o.point_in_world.z());
    }
  }
  return std::fclose(f) == 0;
}

bool LoadFrontEnd(const std::string& path, rgbd::RgbFrontEndResult* r) {
  std::ifstream in(path);
  std::string word;
  size_t n = 0;
  rgbd::PinholeCamera& c = r->camera;
  if (!(in >> word >> c.width >> c.height >> c.fx >> c.fy >> c.cx >> c.cy) || word != "camera") return false;
  if (!(in >> word >> n) || word != "frames") return false;
  r->frames.resize(n);
  if (!(in >> word >> n) || word != "key_frames") return false;
  r->key_frames.resize(n);
  for (int& k : r->key_frames) in >> k;
  if (!(in >> word >> n)) return false;
  if (word == "poses") {  // absent in files of the first version
    int retimed = 0;
    in >> retimed;
    r->poses_retimed = retimed != 0;
    r->world_from_camera.resize(n);
    for (rgbd::Rigid3d& pose : r->world_from_camera) {
      Eigen::Vector3d t;
      Eigen::Quaterniond q;
      in >> t.x() >> t.y() >> t.z() >> q.x() >> q.y() >> q.z() >> q.w();
      pose = rgbd::MakeRigid3d(q.normalized(), t);
    }
    if (!(in >> word >> n)) return false;
  }
  if (word != "tracks") return false;
  r->tracks.resize(n);
  for (rgbd::Track& t : r->tracks) {
    int has = 0, from_depth = 0;
    size_t m = 0;
    in >> has >> from_depth >> t.point_in_world.x() >> t.point_in_world.y() >> t.point_in_world.z() >> m;
    t.has_point = has != 0;
    t.point_from_depth = from_depth != 0;
    t.observations.resize(m);
    for (rgbd::TrackObservation& o : t.observations) {
      in >> o.frame >> o.keypoint >> o.pixel.x() >> o.pixel.y() >> has >> o.point_in_world.x() >>
          o.point_in_world.y() >> o.point_in_world.z();
      o.has_point = has != 0;
    }
  }
  for (size_t i = 0; i < r->frames.size(); ++i) r->frames[i].is_key_frame = false;
  for (int k : r->key_frames) r->frames[k].is_key_frame = true;
  return static_cast<bool>(in);
}

// Why the check points miss (diagnostics): every SfM point with a depth point, its largest ray
// angle over the registered cameras and its depth, and |P_D - sim P_C| binned by both.
nlohmann::json PointDiagnostics(const rgbd::SfmRegistrationResult& r, const std::vector<rgbd::Track>& tracks,
                                const std::vector<rgbd::Rigid3d>& world_from_camera) {
  nlohmann::json out;
  const rgbd::SfmResult& sfm = r.sfm;
  std::vector<int> views_hist(8, 0);
  for (const rgbd::Track& t : tracks) views_hist[std::min<size_t>(t.observations.size(), 7)]++;
  out["keyframe_track_views_hist_0_to_7plus"] = views_hist;
  std::vector<int> point_views_hist(8, 0);
  const double angle_edges[] = {0, 1, 2, 4, 8, 1e9};
  const double depth_edges[] = {0, 1, 1.5, 2, 3, 1e9};
  struct Bin {
    int n = 0;
    Eigen::Vector3d sq = Eigen::Vector3d::Zero();
  };
  std::vector<Bin> by_angle(5), by_depth(5);
  std::vector<double> angles;
  for (const rgbd::SfmPoint& p : sfm.points) {
    point_views_hist[std::min<size_t>(p.frames.size(), 7)]++;
    double max_angle = 0.0, min_depth = 1e9;
    std::vector<Eigen::Vector3d> rays;
    for (int frame : p.frames) {
      const rgbd::Rigid3d* pose = sfm.SfmFromCamera(frame);
      if (pose == nullptr) continue;
      rays.push_back((p.point_in_sfm - pose->translation()).normalized());
      if (frame < static_cast<int>(world_from_camera.size())) {
        min_depth = std::min(min_depth, (world_from_camera[frame].inverse() * tracks[p.track].point_in_world).z());
      }
    }
    for (size_t a = 0; a < rays.size(); ++a) {
      for (size_t b = a + 1; b < rays.size(); ++b) {
        max_angle = std::max(max_angle, std::acos(std::clamp(rays[a].dot(rays[b]), -1.0, 1.0)) * 180.0 / M_PI);
      }
    }
    angles.push_back(max_angle);
    const rgbd::Track& t = tracks[p.track];
    if (!r.success || !(t.has_point && t.point_from_depth)) continue;
    const Eigen::Vector3d e = t.point_in_world - r.registration.depthworld_from_sfm * p.point_in_sfm;
    for (int k = 0; k < 5; ++k) {
      if (max_angle >= angle_edges[k] && max_angle < angle_edges[k + 1]) {
        by_angle[k].n++;
        by_angle[k].sq += e.cwiseAbs2();
      }
      if (min_depth >= depth_edges[k] && min_depth < depth_edges[k + 1]) {
        by_depth[k].n++;
        by_depth[k].sq += e.cwiseAbs2();
      }
    }
  }
  out["sfm_point_views_hist_0_to_7plus"] = point_views_hist;
  std::sort(angles.begin(), angles.end());
  if (!angles.empty()) {
    out["ray_angle_deg_p10_p50_p90"] = {angles[angles.size() / 10], angles[angles.size() / 2],
                                        angles[angles.size() * 9 / 10]};
  }
  auto bins = [](const std::vector<Bin>& bins, const double* edges) {
    nlohmann::json j = nlohmann::json::array();
    for (int k = 0; k < 5; ++k) {
      const Bin& b = bins[k];
      j.push_back({{"from", edges[k]},
                   {"to", edges[k + 1]},
                   {"n", b.n},
                   {"rmse_m", b.n ? Vec((b.sq / b.n).cwiseSqrt()) : Vec(Eigen::Vector3d::Zero())}});
    }
    return j;
  };
  out["all_depth_points_error_by_ray_angle_deg"] = bins(by_angle, angle_edges);
  out["all_depth_points_error_by_depth_m"] = bins(by_depth, depth_edges);
  return out;
}

// Inputs of DumpPoints beyond the result: where each frame's images and poses come from.
struct FrameSources {
  const rgbd::Dataset* dataset = nullptr;
  std::vector<size_t> frame_of;                 // tool frame -> dataset record
  std::vector<rgbd::Rigid3d> world_from_color;  // colour camera at the colour instant (re-timed)
  std::vector<rgbd::Rigid3d> world_from_depth;  // colour camera at the depth instant (eq. 10's pose)
};

// One JSON object per line for every SfM point with a depth point: its role, ray angle, residual
// against the registration, predicted image-only uncertainty, the spread of its key-frame depth
// points, the depth image around them (edges, holes) and the colour / depth time offset.
bool DumpPoints(const std::string& path, const rgbd::SfmRegistrationResult& r, const std::vector<rgbd::Track>& tracks,
                const rgbd::PinholeCamera& camera, const FrameSources& frames) {
  std::ofstream out(path);
  if (!out) return false;
  if (!r.success) return true;  // nothing registered: no residuals
  const rgbd::RgbdCalibration& calibration = frames.dataset->calibration();
  std::map<int, cv::Mat> depth_images;
  auto depth_image = [&](int frame) -> const cv::Mat& {
    auto it = depth_images.find(frame);
    if (it == depth_images.end()) {
      absl::StatusOr<rgbd::RgbdFrame> f = frames.dataset->LoadFrame(frames.frame_of[frame]);
      it = depth_images.emplace(frame, f.ok() ? f->depth : cv::Mat()).first;
    }
    return it->second;
  };
  std::map<int, int> role;
  for (int t : r.control_points.control_tracks) role[t] = 1;
  for (int t : r.control_points.check_tracks) role[t] = 2;
  const rgbd::Sim3d& sim = r.registration.depthworld_from_sfm;
  const int num_frames = static_cast<int>(frames.world_from_color.size());
  for (const rgbd::SfmPoint& p : r.sfm.points) {
    const rgbd::Track& t = tracks[p.track];
    if (!(t.has_point && t.point_from_depth)) continue;
    nlohmann::json j;
    j["track"] = p.track;
    j["role"] = role.count(p.track) ? role[p.track] : 0;
    j["views"] = p.frames.size();
    j["rmse_px"] = p.rmse_px;
    double max_angle = 0.0, min_z = 1e9, max_dt = 0.0, max_rate = 0.0;
    std::vector<Eigen::Vector3d> rays;
    for (int frame : p.frames) {
      const rgbd::Rigid3d* pose = r.sfm.SfmFromCamera(frame);
      if (pose != nullptr) rays.push_back((p.point_in_sfm - pose->translation()).normalized());
      min_z = std::min(min_z, (frames.world_from_color[frame].inverse() * t.point_in_world).z());
      const rgbd::FrameRecord& record = frames.dataset->records()[frames.frame_of[frame]];
      max_dt = std::max(max_dt, std::abs(record.color_timestamp - record.depth_timestamp));
      if (frame > 0 && frame + 1 < num_frames) {
        const double dt = frames.dataset->records()[frames.frame_of[frame + 1]].color_timestamp -
                          frames.dataset->records()[frames.frame_of[frame - 1]].color_timestamp;
        const Eigen::AngleAxisd turn(frames.world_from_color[frame - 1].rotation().transpose() *
                                     frames.world_from_color[frame + 1].rotation());
        if (dt > 0) max_rate = std::max(max_rate, turn.angle() * 180.0 / M_PI / dt);
      }
    }
    for (size_t a = 0; a < rays.size(); ++a)
      for (size_t b = a + 1; b < rays.size(); ++b)
        max_angle = std::max(max_angle, std::acos(std::clamp(rays[a].dot(rays[b]), -1.0, 1.0)) * 180.0 / M_PI);
    j["angle_deg"] = max_angle;
    j["z_m"] = min_z;
    j["dt_max_ms"] = max_dt * 1e3;
    j["rot_rate_deg_s"] = max_rate;
    const Eigen::Vector3d predicted = sim * p.point_in_sfm;
    j["e"] = Vec(t.point_in_world - predicted);
    const Eigen::Matrix3d cov = sim.scale * sim.scale * sim.rotation *
                                rgbd::SfmPointCovariance(r.sfm, p, camera, r.sfm.reprojection_rmse_px) *
                                sim.rotation.transpose();
    j["sigma_sfm_m"] = Vec(cov.diagonal().cwiseMax(0.0).cwiseSqrt());
    j["sigma_sfm_max_m"] =
        cov.allFinite() ? std::sqrt(std::max(0.0, Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(cov).eigenvalues()(2)))
                        : 1e9;
    // The key frames' own depth points of this track and the depth image around each.
    std::vector<Eigen::Vector3d> points;
    double max_edge = 0.0;
    int holes = 0;
    for (const rgbd::TrackObservation& o : t.observations) {
      if (!o.has_point) continue;
      points.push_back(o.point_in_world);
      const Eigen::Vector3d in_depth_camera = frames.world_from_depth[o.frame].inverse() * o.point_in_world;
      const Eigen::Vector2d raw = calibration.color.Project(in_depth_camera);
      const cv::Mat& depth = depth_image(o.frame);
      const int u = static_cast<int>(std::lround(raw.x())), v = static_cast<int>(std::lround(raw.y()));
      for (int dv = -2; dv <= 2; ++dv)
        for (int du = -2; du <= 2; ++du) {
          if (depth.empty() || u + du < 0 || v + dv < 0 || u + du >= depth.cols || v + dv >= depth.rows) continue;
          const double z = depth.at<uint16_t>(v + dv, u + du) / calibration.depth_units_per_metre;
          if (z <= 0) {
            ++holes;
            continue;
          }
          max_edge = std::max(max_edge, std::abs(z - in_depth_camera.z()));
        }
    }
    j["depth_obs"] = points.size();
    j["edge_dz_m"] = max_edge;
    j["holes"] = holes;
    if (!points.empty()) {
      Eigen::Vector3d mean = Eigen::Vector3d::Zero(), median;
      double spread = 0.0;
      for (const Eigen::Vector3d& q : points) {
        mean += q / static_cast<double>(points.size());
        spread += (q - t.point_in_world).squaredNorm() / static_cast<double>(points.size());
      }
      for (int axis = 0; axis < 3; ++axis) {
        std::vector<double> values;
        for (const Eigen::Vector3d& q : points) values.push_back(q[axis]);
        std::nth_element(values.begin(), values.begin() + values.size() / 2, values.end());
        median[axis] = values[values.size() / 2];
      }
      j["spread_m"] = std::sqrt(spread);
      j["e_kf_mean"] = Vec(mean - predicted);
      j["e_kf_median"] = Vec(median - predicted);
    }
    out << j.dump() << "\n";
  }
  return static_cast<bool>(out);
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    return Fail(
        "usage: sfm_tool DATASET [--poses FILE] [--max-frames N] [--min-overlap R] [--uv PX] [--xyz M] "
        "[--control track-mean|best-frame] [--out DIR]");
  }
  const std::string dataset_path = argv[1];
  std::string poses_path, out_dir = ".";
  rgbd::DatasetOptions dataset_options;
  rgbd::RgbFrontEndOptions front_options;
  front_options.key_frames.min_correspondence_ratio = 0.05;
  rgbd::SfmRegistrationOptions options;
  bool sweep = false;
  bool splits = true;  // the check points under 5 other control / check splits
  bool poses_are_depth = false;
  double readout_s = 0.0;
  bool readout_translation = true;
  bool refine_tracks = false;
  rgbd::TrackRefinementOptions refine_options;
  std::string save_front_end, load_front_end, dump_points;
  for (int k = 2; k < argc; ++k) {
    const std::string arg = argv[k];
    auto next = [&]() -> std::string {
      if (k + 1 >= argc) {
        std::fprintf(stderr, "sfm_tool: %s needs a value\n", arg.c_str());
        std::exit(1);
      }
      return argv[++k];
    };
    if (arg == "--poses")
      poses_path = next();
    else if (arg == "--poses-depth") {  // a TUM trajectory of the DEPTH camera (e.g. the pipeline's)
      poses_path = next();
      poses_are_depth = true;
    } else if (arg == "--min-share")
      options.min_registered_share = std::stod(next());
    else if (arg == "--seeded-points-only") {
      options.seeded.bundle_adjustment.refine_poses = false;
      options.seeded_centre_prior_m = 0.0;
    } else if (arg == "--seeded-refine")
      options.seeded.bundle_adjustment.refine_poses = true;
    else if (arg == "--centre-prior") {  // sfm units, instead of --centre-prior-m
      options.seeded.bundle_adjustment.centre_prior_sigma = std::stod(next());
      options.seeded_centre_prior_m = 0.0;
    } else if (arg == "--centre-prior-m")
      options.seeded_centre_prior_m = std::stod(next());
    else if (arg == "--control-angle")
      options.control_points.min_ray_angle_deg = std::stod(next());
    else if (arg == "--kf-match")
      front_options.key_frame_match_count = std::stoi(next());
    else if (arg == "--rejection-seed")  // Algorithm 1's RANSAC sampling (the pipeline passes its --seed)
      front_options.rejection.random_seed = std::stoull(next());
    else if (arg == "--flann-checks")
      front_options.match.checks = std::stoi(next());
    else if (arg == "--kf-angle")
      front_options.key_frame_match_max_angle_deg = std::stod(next());
    else if (arg == "--path") {
      const std::string value = next();
      if (value == "best")
        options.path_choice = rgbd::SfmPathChoice::kBestRegistration;
      else if (value == "incremental")
        options.path_choice = rgbd::SfmPathChoice::kIncrementalFirst;
      else if (value == "seeded")
        options.path_choice = rgbd::SfmPathChoice::kSeededOnly;
      else
        return Fail("--path takes best, incremental or seeded");
    } else if (arg == "--no-retime")
      front_options.retime_poses = false;
    else if (arg == "--min-track-views")
      options.min_track_views = std::stoi(next());
    else if (arg == "--check-fraction")
      options.control_points.check_fraction = std::stod(next());
    else if (arg == "--no-seeded")
      options.seeded_fallback = false;
    else if (arg == "--readout")
      readout_s = std::stod(next());
    else if (arg == "--refine-tracks")  // align the key-frame observations (track_refinement.h)
      refine_tracks = true;
    else if (arg == "--refine-no-prewarp")
      refine_options.rotation_prewarp = false;
    else if (arg == "--refine-window")
      refine_options.half_window = std::stoi(next());
    else if (arg == "--refine-zncc")
      refine_options.min_zncc = std::stod(next());
    else if (arg == "--readout-rotation-only")  // unroll the rotation only (no depth for the translation)
      readout_translation = false;
    else if (arg == "--seeded-all-frames")
      options.seeded_all_frames = true;
    else if (arg == "--seeded-min-angle")
      options.seeded.triangulation.min_triangulation_angle_deg = std::stod(next());
    else if (arg == "--max-frames")
      dataset_options.max_frames = std::stoi(next());
    else if (arg == "--min-overlap")
      front_options.key_frames.min_correspondence_ratio = std::stod(next());
    else if (arg == "--uv")
      front_options.rejection.uv_threshold_px = std::stod(next());
    else if (arg == "--xyz")
      front_options.rejection.xyz_threshold_m = std::stod(next());
    else if (arg == "--out")
      out_dir = next();
    else if (arg == "--min-angle")
      options.sfm.triangulation.min_triangulation_angle_deg = std::stod(next());
    else if (arg == "--min-parallax")
      options.sfm.relative_pose.min_median_parallax_deg = std::stod(next());
    else if (arg == "--min-pnp") {
      options.sfm.min_pnp_points = std::stoi(next());
      options.sfm.min_pnp_inliers = std::min(options.sfm.min_pnp_inliers, options.sfm.min_pnp_points);
    } else if (arg == "--rigid-threshold")
      options.registration.rigid.inlier_threshold = std::stod(next());
    else if (arg == "--sweep")
      sweep = true;
    else if (arg == "--no-splits")
      splits = false;
    else if (arg == "--save-front-end")
      save_front_end = next();
    else if (arg == "--load-front-end")
      load_front_end = next();
    else if (arg == "--dump-points")
      dump_points = next();
    else if (arg == "--control") {
      const std::string value = next();
      if (value == "track-mean")
        options.control_points.source = rgbd::DepthPointSource::kTrackDepthMean;
      else if (value == "best-frame")
        options.control_points.source = rgbd::DepthPointSource::kBestDepthFrame;
      else
        return Fail("--control takes track-mean or best-frame");
    } else {
      return Fail("unknown argument " + arg);
    }
  }
  absl::StatusOr<rgbd::Dataset> dataset = rgbd::Dataset::Open(dataset_path, dataset_options);
  if (!dataset.ok()) return Fail(std::string(dataset.status().message()));
  absl::StatusOr<std::vector<rgbd::StampedPose>> loaded = rgbd::PosesOrGroundTruth(*dataset, poses_path);
  if (!loaded.ok()) return Fail(std::string(loaded.status().message()));
  const std::vector<rgbd::StampedPose> poses = *std::move(loaded);
  // A depth trajectory is the depth images' instants; ground truth and --poses the colour images'.
  front_options.pose_time =
      poses_are_depth ? rgbd::InitialPoseTime::kDepthTimestamp : rgbd::InitialPoseTime::kColorTimestamp;
  // The frames with a pose, and the colour camera's pose at their colour timestamps (interpolated:
  // ground truth's nearest sample can be 5 ms off).
  const rgbd::FramePoses frame_poses = rgbd::PosesAtColorTimes(*dataset, poses);
  const std::vector<size_t>& frame_of = frame_poses.frame_of;
  std::vector<rgbd::Rigid3d> world_from_camera;
  const rgbd::Rigid3d camera_from_pose =
      poses_are_depth ? dataset->calibration().color_from_depth.inverse() : rgbd::Rigid3d::Identity();
  for (const rgbd::Rigid3d& pose : frame_poses.world_from_camera) world_from_camera.push_back(pose * camera_from_pose);
  const rgbd::FrameLoader loader = [&](int i) { return dataset->LoadFrame(frame_of[i]); };
  absl::StatusOr<rgbd::RgbFrontEndResult> front_end;
  if (!load_front_end.empty()) {
    front_end = rgbd::RgbFrontEndResult();
    if (!LoadFrontEnd(load_front_end, &*front_end)) return Fail("cannot read " + load_front_end);
  } else {
    front_end = rgbd::RunRgbFrontEnd(static_cast<int>(frame_of.size()), loader, dataset->calibration(),
                                     world_from_camera, front_options);
  }
  if (!front_end.ok()) return Fail(std::string(front_end.status().message()));
  if (!save_front_end.empty() && !SaveFrontEnd(save_front_end, *front_end))
    return Fail("cannot write " + save_front_end);
  nlohmann::json refine_json;
  if (refine_tracks) {  // after saving: a cache holds the detected pixels
    std::map<int, cv::Mat> images;
    for (int k : front_end->key_frames) {
      absl::StatusOr<rgbd::RgbdFrame> frame = loader(k);
      if (!frame.ok()) return Fail(std::string(frame.status().message()));
      images[k] = rgbd::UndistortedGrey(frame->color, dataset->calibration().color);
    }
    const std::vector<rgbd::Rigid3d>& rotations =
        front_end->world_from_camera.size() == frame_of.size() ? front_end->world_from_camera : world_from_camera;
    const rgbd::TrackRefinementStats st =
        rgbd::RefineTrackObservations(front_end->camera, images, rotations, refine_options, &front_end->tracks);
    refine_json = {{"tracks", st.tracks},     {"observations", st.observations},       {"refined", st.refined},
                   {"rejected", st.rejected}, {"median_shift_px", st.median_shift_px}, {"seconds", st.seconds}};
  }
  if (readout_s > 0.0) {  // after saving: a cache holds the observed pixels
    std::vector<rgbd::StampedPose> color(frame_of.size());
    const bool retimed = front_end->poses_retimed && front_end->world_from_camera.size() == frame_of.size();
    for (size_t i = 0; i < frame_of.size(); ++i) {
      color[i] = {dataset->records()[frame_of[i]].color_timestamp,
                  retimed ? front_end->world_from_camera[i] : world_from_camera[i]};
    }
    std::vector<rgbd::Rigid3d> color_poses;  // empty: the rotation only (no depth for the translation)
    if (readout_translation) {
      for (const rgbd::StampedPose& pose : color) color_poses.push_back(pose.world_from_camera);
    }
    rgbd::UnrollTracks(front_end->camera, readout_s, rgbd::TwistsOf(color), color_poses, &front_end->tracks);
  }
  absl::StatusOr<rgbd::SfmRegistrationResult> result = rgbd::RunSfmAndRegister(*front_end, world_from_camera, options);
  if (!result.ok()) return Fail(std::string(result.status().message()));

  const rgbd::SfmResult& sfm = result->sfm;
  const std::vector<rgbd::Rigid3d>& used_poses =
      front_end->poses_retimed && front_end->world_from_camera.size() == world_from_camera.size()
          ? front_end->world_from_camera
          : world_from_camera;
  std::vector<rgbd::StampedPose> sfm_poses, rgb_poses, initial_poses;
  std::ofstream images(out_dir + "/keyframe_images.txt");
  for (int frame : front_end->key_frames) images << dataset->records()[frame_of[frame]].color_path << "\n";
  // The registered key frames (with --seeded-all-frames the SfM registers other frames as well).
  const std::set<int> key_frames(front_end->key_frames.begin(), front_end->key_frames.end());
  for (size_t k = 0; k < sfm.registered_frames.size(); ++k) {
    const int frame = sfm.registered_frames[k];
    if (!key_frames.count(frame)) continue;
    const double t = dataset->records()[frame_of[frame]].color_timestamp;
    sfm_poses.push_back({t, sfm.sfm_from_camera[k]});
    initial_poses.push_back({t, used_poses[frame]});
  }
  for (size_t k = 0; k < result->key_frames.size() && result->success; ++k) {
    const double t = dataset->records()[frame_of[result->key_frames[k]]].color_timestamp;
    rgb_poses.push_back({t, result->depthworld_from_camera[k]});
  }
  auto by_time = [](const rgbd::StampedPose& a, const rgbd::StampedPose& b) { return a.timestamp < b.timestamp; };
  std::sort(sfm_poses.begin(), sfm_poses.end(), by_time);
  std::sort(rgb_poses.begin(), rgb_poses.end(), by_time);
  std::sort(initial_poses.begin(), initial_poses.end(), by_time);
  for (const auto& [name, list] :
       {std::pair{"sfm_keyframes.txt", &sfm_poses}, std::pair{"trajectory_rgb.txt", &rgb_poses},
        std::pair{"initial_keyframes.txt", &initial_poses}}) {
    const absl::Status written = rgbd::WriteTumTrajectory(out_dir + "/" + name, *list);
    if (!written.ok()) return Fail(std::string(written.message()));
  }

  nlohmann::json out;
  out["frames"] = front_end->frames.size();
  out["poses_from"] = poses_path.empty() ? "ground truth" : poses_path;
  out["keyframes"] = front_end->key_frames.size();
  out["keyframe_tracks"] = front_end->KeyFrameTracks(2).size();
  if (refine_tracks) out["track_refinement"] = refine_json;
  out["front_end_seconds"] = front_end->seconds_total;
  out["sfm_path"] = rgbd::ToString(result->sfm_path);
  out["incremental_registered_images"] = result->incremental_registered_images;
  out["incremental_report"] = result->incremental_report;
  out["path_choice"] = rgbd::ToString(options.path_choice);
  out["incremental_inlier_share"] = result->incremental_inlier_share;
  out["seeded_inlier_share"] = result->seeded_inlier_share;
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
  out["control_points"] = {
      {"source",
       options.control_points.source == rgbd::DepthPointSource::kTrackDepthMean ? "track-mean" : "best-frame"},
      {"depth_frame", cp.depth_frame},
      {"control", cp.control_sfm.size()},
      {"check", cp.check_sfm.size()},
      {"without_depth", cp.num_without_depth},
      {"check_beyond_depth", cp.num_check_beyond_depth},
      {"small_angle", cp.num_small_angle}};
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
                           {"checkpoint_rmse_3d_m", result->check_points.rmse_3d},
                           {"precise_checkpoints", result->precise_check_points.num_points},
                           {"precise_checkpoint_rmse_m", Vec(result->precise_check_points.rmse)},
                           {"precise_check_sigma_m", result->precise_check_sigma_m},
                           {"cross_validated_checkpoints", result->cross_validated_check_points.num_points},
                           {"cross_validated_checkpoint_rmse_m", Vec(result->cross_validated_check_points.rmse)},
                           {"cross_validated_checkpoint_mean_m", Vec(result->cross_validated_check_points.mean)}};
  }
  out["seconds_sfm_and_registration"] = result->seconds;
  out["poses_retimed"] = front_end->poses_retimed;
  if (splits) {
    // The check-point RMSE under other control / check splits (its spread over random splits).
    nlohmann::json splits = nlohmann::json::array();
    for (uint64_t seed : {1, 2, 3, 4, 5}) {
      rgbd::SfmRegistrationOptions v = options;
      v.control_points.random_seed = seed;
      absl::StatusOr<rgbd::SfmRegistrationResult> r = rgbd::RunSfmAndRegister(*front_end, world_from_camera, v);
      if (!r.ok() || !r->success) {
        splits.push_back({{"seed", seed}, {"success", false}});
        continue;
      }
      splits.push_back({{"seed", seed},
                        {"checkpoints", r->check_points.num_points},
                        {"checkpoint_rmse_m", Vec(r->check_points.rmse)},
                        {"precise_checkpoints", r->precise_check_points.num_points},
                        {"precise_checkpoint_rmse_m", Vec(r->precise_check_points.rmse)},
                        {"scale", r->registration.depthworld_from_sfm.scale}});
    }
    out["check_splits"] = splits;
  }
  // The tracks the chosen model's points refer to.
  const std::vector<rgbd::Track> model_tracks = result->sfm_path == rgbd::SfmPath::kSeeded && options.seeded_all_frames
                                                    ? front_end->TracksSeenInKeyFrames(options.min_track_views)
                                                    : front_end->KeyFrameTracks(options.min_track_views);
  if (!dump_points.empty()) {
    FrameSources sources;
    sources.dataset = &*dataset;
    sources.frame_of = frame_of;
    sources.world_from_color = used_poses;
    sources.world_from_depth = world_from_camera;
    if (!poses_are_depth) {  // ground truth is at the colour instants: interpolate to the depth ones
      std::vector<double> color_times;
      for (size_t f : frame_of) color_times.push_back(dataset->records()[f].color_timestamp);
      for (size_t i = 0; i < frame_of.size(); ++i) {
        sources.world_from_depth[i] =
            rgbd::PoseAtTime(color_times, world_from_camera, static_cast<int>(frame_of.size()),
                             dataset->records()[frame_of[i]].depth_timestamp);
      }
    }
    if (!DumpPoints(dump_points, *result, model_tracks, front_end->camera, sources)) {
      return Fail("cannot write " + dump_points);
    }
  }
  out["diagnostics"] = PointDiagnostics(*result, model_tracks, used_poses);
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
          variants.push_back({{"min_angle_deg", angle},
                              {"min_pnp_points", pnp},
                              {"rigid_threshold_m", rigid},
                              {"registered", r->sfm.num_registered_images},
                              {"points", r->sfm.num_points},
                              {"rmse_px", r->sfm.reprojection_rmse_px},
                              {"success", r->success},
                              {"message", r->message},
                              {"checkpoints", r->check_points.num_points},
                              {"checkpoint_rmse_m", Vec(r->check_points.rmse)},
                              {"scale", r->registration.depthworld_from_sfm.scale},
                              {"path", rgbd::ToString(r->sfm_path)}});
        }
      }
    }
    out["sweep"] = variants;
    // The seeded SfM (forced: min_registered_share 1) under other triangulation gates.
    nlohmann::json seeded = nlohmann::json::array();
    for (bool refine : {true, false})
      for (double angle : {0.5, 1.0, 2.0, 3.0}) {
        for (double rigid : {0.02, 0.03, 0.05}) {
          rgbd::SfmRegistrationOptions v = options;
          v.seeded.bundle_adjustment.refine_poses = refine;
          v.path_choice = rgbd::SfmPathChoice::kSeededOnly;
          v.seeded.triangulation.min_triangulation_angle_deg = angle;
          v.registration.rigid.inlier_threshold = rigid;
          absl::StatusOr<rgbd::SfmRegistrationResult> r = rgbd::RunSfmAndRegister(*front_end, world_from_camera, v);
          if (!r.ok()) continue;
          seeded.push_back({{"refine_poses", refine},
                            {"seeded_min_angle_deg", angle},
                            {"rigid_threshold_m", rigid},
                            {"path", rgbd::ToString(r->sfm_path)},
                            {"registered", r->sfm.num_registered_images},
                            {"points", r->sfm.num_points},
                            {"rmse_px", r->sfm.reprojection_rmse_px},
                            {"success", r->success},
                            {"message", r->message},
                            {"rigid_inliers", r->registration.rigid.num_inliers},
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
