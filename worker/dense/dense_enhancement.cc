#include "worker/dense/dense_enhancement.h"

#include <time.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <functional>
#include <limits>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#include <thread>

#include "absl/strings/str_format.h"
#include "common/util/status_macros.h"
#include "worker/dense/pose_refinement.h"
#include "worker/meshing/marching_cubes.h"
#include "worker/meshing/mesh_cleanup.h"

namespace rgbd {
namespace {

// Khoshelham & Elberink (2012): Kinect v1 depth noise, sigma_z = 1.43e-3 z^2
// metres.
constexpr double kSensorSigmaAt1m = 1.43e-3;

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

// CPU seconds of the calling thread / of the whole process (not wall time: the machine is shared).
double CpuSeconds(clockid_t clock) {
  timespec now{};
  clock_gettime(clock, &now);
  return now.tv_sec + 1e-9 * now.tv_nsec;
}

// Calls work(item, thread) for item in [0, count) on `threads` std::threads
// (work stealing by an atomic counter, so uneven items balance).
void ParallelFor(int count, int threads, const std::function<void(int, int)>& work) {
  threads = std::max(1, std::min(threads, count));
  std::atomic<int> next{0};
  auto run = [&](int thread) {
    for (int item = next++; item < count; item = next++) work(item, thread);
  };
  if (threads == 1) {
    run(0);
    return;
  }
  std::vector<std::thread> pool;
  for (int t = 1; t < threads; ++t) pool.emplace_back(run, t);
  run(0);
  for (std::thread& thread : pool) thread.join();
}

}  // namespace

long SplatSparseDepth(const cv::Mat& depth, const cv::Mat& weight, const cv::Mat& blocked, double focal_px,
                      double cell_m, cv::Mat* splat_depth, cv::Mat* splat_weight) {
  depth.copyTo(*splat_depth);
  weight.copyTo(*splat_weight);
  long filled = 0;
  for (int v = 0; v < depth.rows; ++v) {
    const float* z_row = depth.ptr<float>(v);
    const float* w_row = weight.ptr<float>(v);
    for (int u = 0; u < depth.cols; ++u) {
      const float z = z_row[u];
      if (z <= 0.0f) continue;
      // Half the cell's footprint at this depth, so that a cell centre projecting anywhere near the
      // point reads it.
      const int r = static_cast<int>(std::ceil(0.5 * focal_px * cell_m / z));
      for (int y = std::max(0, v - r); y <= std::min(depth.rows - 1, v + r); ++y) {
        const float* original = depth.ptr<float>(y);
        const uint8_t* no = blocked.empty() ? nullptr : blocked.ptr<uint8_t>(y);
        float* out_z = splat_depth->ptr<float>(y);
        float* out_w = splat_weight->ptr<float>(y);
        for (int x = std::max(0, u - r); x <= std::min(depth.cols - 1, u + r); ++x) {
          if (original[x] > 0.0f || (no != nullptr && no[x] != 0)) continue;
          if (out_z[x] > 0.0f && out_z[x] <= z) continue;  // the nearest splat wins
          if (out_z[x] <= 0.0f) ++filled;
          out_z[x] = z;
          out_w[x] = w_row[u];
        }
      }
    }
  }
  return filled;
}

namespace {

// Pinhole matrix products without building Eigen matrices per pixel.
Eigen::Vector2d ProjectPinhole(const PinholeCamera& camera, const Eigen::Vector3d& point) {
  return {camera.fx * point.x() / point.z() + camera.cx, camera.fy * point.y() / point.z() + camera.cy};
}
Eigen::Vector3d UnprojectPinhole(const PinholeCamera& camera, double u, double v, double z) {
  return {(u - camera.cx) / camera.fx * z, (v - camera.cy) / camera.fy * z, z};
}

// The image a global shutter would have taken at the middle row's time. Row v of a rolling shutter
// is exposed at tau(v) = (v / (h - 1) - 0.5) readout; with the angular velocity w (camera frame),
// the camera at tau is rotated by exp(w tau) from the middle one, so the ray r of the middle
// camera is seen in row v's camera as exp(-w tau) r ~ r - tau (w x r). The source row depends on
// tau itself: three fixed-point steps (the correction is a few pixels).
cv::Mat RollingShutterToGlobal(const cv::Mat& image, const PinholeCamera& camera, const Eigen::Vector3d& w,
                               double readout) {
  cv::Mat map_x(image.rows, image.cols, CV_32FC1), map_y(image.rows, image.cols, CV_32FC1);
  for (int v = 0; v < image.rows; ++v) {
    for (int u = 0; u < image.cols; ++u) {
      const Eigen::Vector3d ray = UnprojectPinhole(camera, u, v, 1.0);
      Eigen::Vector2d source(u, v);
      for (int step = 0; step < 3; ++step) {
        const double tau = (source.y() / std::max(1, image.rows - 1) - 0.5) * readout;
        source = ProjectPinhole(camera, ray - tau * w.cross(ray));
      }
      map_x.at<float>(v, u) = static_cast<float>(source.x());
      map_y.at<float>(v, u) = static_cast<float>(source.y());
    }
  }
  cv::Mat out;
  cv::remap(image, out, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  return out;
}

}  // namespace

bool DenseOptions::Check(std::string* why) const {
  auto fail = [why](const char* message) {
    if (why != nullptr) *why = message;
    return false;
  };
  if (pyramid_level < 0 || pyramid_level > 3) return fail("pyramid_level must be in [0, 3]");
  if (!sweep.Check(why)) return false;
  if (!pose_refinement.Check(why)) return false;
  if (neighbours < 1 || neighbours > 16) return fail("neighbours must be in [1, 16]");
  if (min_baseline < 0.0) return fail("min_baseline must be >= 0");
  if (!(max_viewing_angle_deg > 0.0) || max_viewing_angle_deg > 90.0) return fail("max_viewing_angle_deg in (0, 90]");
  if (min_consistent_views < 1) return fail("min_consistent_views must be >= 1");
  if (!(consistency_sigmas > 0.0) || consistency_floor < 0.0) return fail("bad consistency bound");
  if (!(max_relative_sigma > 0.0)) return fail("max_relative_sigma must be positive");
  if (!(max_cost_ratio > 0.0) || max_cost_ratio > 1.0) return fail("max_cost_ratio must be in (0, 1]");
  if (!(sensor_depth_max > 0.0) || near_margin < 0.0) return fail("bad sensor_depth_max / near_margin");
  if (!(near_weight_max > 0.0f) || near_weight_max > 1.0f) return fail("near_weight_max must be in (0, 1]");
  if (!(far_voxel_size > 0.0) || far_truncation_voxels < 2.0) return fail("bad far TSDF voxel or truncation");
  if (threads < 1) return fail("threads must be >= 1");
  if (min_region_pixels < 0 || !(region_max_relative_step > 0.0)) return fail("bad small-region filter");
  if (!(rolling_shutter_readout_s >= 0.0) || rolling_shutter_readout_s > 0.1) return fail("readout in [0, 0.1] s");
  return true;
}

std::string DenseStats::BriefReport() const {
  return absl::StrFormat(
      "key frames %d (matched %d, skipped %d: nothing to add; %.1f %% of their pixels swept), pairs %d (poses refined "
      "%d, mean %.2f deg), plane-sweep depths %d, "
      "consistent %d (small regions removed %d), fused near %d far %d (splatted onto %d), far mesh %d "
      "vertices, RGB range %.2f m; views %.2f s, matching "
      "%.2f s (%.2f s CPU per key frame, %.0f planes), "
      "consistency %.2f s, fusion %.2f s, %.1f s CPU in all",
      key_frames, matched_key_frames, skipped_key_frames, 100.0 * matched_share, matched_pairs, refined_pairs,
      mean_rotation_change_deg, matched_pixels, consistent_pixels, region_removed_pixels, near_pixels_fused,
      far_pixels_fused, far_pixels_splatted, far_vertices, rgb_max_range_m, seconds_views, seconds_matching,
      matching_cpu_seconds_per_key_frame, mean_planes, seconds_consistency, seconds_fusion, cpu_seconds);
}

absl::StatusOr<DenseView> PrepareDenseView(const KeyFrameView& key_frame, const RgbdCalibration& calibration,
                                           int pyramid_level, double sensor_depth_max,
                                           double rolling_shutter_readout_s) {
  const PinholeCamera& colour_camera = calibration.color;
  if (key_frame.color.type() != CV_8UC3 || key_frame.color.cols != colour_camera.width ||
      key_frame.color.rows != colour_camera.height) {
    return absl::InvalidArgumentError("key frame colour must be CV_8UC3 of the colour camera's size");
  }
  DenseView view;
  view.world_from_camera = key_frame.world_from_camera;
  view.camera = colour_camera.Scaled(pyramid_level);
  cv::Mat undistorted;
  if (colour_camera.HasDistortion()) {
    const cv::Matx33d k(colour_camera.fx, 0, colour_camera.cx, 0, colour_camera.fy, colour_camera.cy, 0, 0, 1);
    cv::undistort(key_frame.color, undistorted, k,
                  std::vector<double>(colour_camera.distortion.begin(), colour_camera.distortion.end()), k);
  } else {
    undistorted = key_frame.color;
  }
  if (pyramid_level > 0) {
    cv::resize(undistorted, view.color, cv::Size(view.camera.width, view.camera.height), 0, 0, cv::INTER_AREA);
  } else {
    view.color = undistorted.clone();
  }
  if (rolling_shutter_readout_s > 0.0 && key_frame.angular_velocity.squaredNorm() > 0.0) {
    view.color = RollingShutterToGlobal(view.color, view.camera, key_frame.angular_velocity, rolling_shutter_readout_s);
  }
  cv::Mat grey;
  cv::cvtColor(view.color, grey, cv::COLOR_BGR2GRAY);
  grey.convertTo(view.grey, CV_32F);

  view.sensor_depth = cv::Mat(view.camera.height, view.camera.width, CV_32FC1, cv::Scalar(0));
  if (key_frame.depth.empty()) return view;
  const bool registered = calibration.depth_registered_to_color;
  const PinholeCamera& depth_camera = registered ? calibration.color : calibration.depth;
  if (key_frame.depth.type() != CV_16UC1 || key_frame.depth.cols != depth_camera.width ||
      key_frame.depth.rows != depth_camera.height) {
    return absl::InvalidArgumentError("key frame depth must be CV_16UC1 of the depth camera's size");
  }
  // Each sensor pixel back-projected (eq. 9) and projected into the undistorted
  // colour grid of the working level; the nearest depth wins per pixel.
  const Rigid3d colour_from_depth =
      key_frame.color_from_depth_motion * (registered ? Rigid3d::Identity() : calibration.color_from_depth);
  const double metres_per_unit = 1.0 / calibration.depth_units_per_metre;
  for (int v = 0; v < key_frame.depth.rows; ++v) {
    const uint16_t* raw = key_frame.depth.ptr<uint16_t>(v);
    for (int u = 0; u < key_frame.depth.cols; ++u) {
      if (raw[u] == 0) continue;
      const double z = raw[u] * metres_per_unit;
      if (z > sensor_depth_max) continue;
      const Eigen::Vector3d point = colour_from_depth * depth_camera.Unproject(Eigen::Vector2d(u, v), z);
      if (point.z() <= 0.0) continue;
      const Eigen::Vector2d pixel = ProjectPinhole(view.camera, point);
      const int pu = static_cast<int>(std::lround(pixel.x())), pv = static_cast<int>(std::lround(pixel.y()));
      if (pu < 0 || pv < 0 || pu >= view.camera.width || pv >= view.camera.height) continue;
      float& depth = view.sensor_depth.at<float>(pv, pu);
      if (depth == 0.0f || point.z() < depth) depth = static_cast<float>(point.z());
    }
  }
  return view;
}

long RemoveSmallDepthRegions(cv::Mat* depth, const std::vector<cv::Mat*>& others, int min_pixels,
                             double max_relative_step) {
  if (min_pixels <= 1 || depth->empty()) return 0;
  const int width = depth->cols, height = depth->rows;
  // Region labels by flood fill (4-connected; an explicit stack, no recursion).
  std::vector<int> label(static_cast<size_t>(width) * height, -1);
  std::vector<int> region, stack;
  long cleared = 0;
  for (int start = 0; start < width * height; ++start) {
    if (label[start] >= 0 || depth->at<float>(start / width, start % width) <= 0.0f) continue;
    region.clear();
    stack.assign(1, start);
    label[start] = start;
    while (!stack.empty()) {
      const int p = stack.back();
      stack.pop_back();
      region.push_back(p);
      const int u = p % width, v = p / width;
      const float z = depth->at<float>(v, u);
      const int neighbours[4][2] = {{u - 1, v}, {u + 1, v}, {u, v - 1}, {u, v + 1}};
      for (const auto& [nu, nv] : neighbours) {
        if (nu < 0 || nv < 0 || nu >= width || nv >= height) continue;
        const int q = nv * width + nu;
        if (label[q] >= 0) continue;
        const float zq = depth->at<float>(nv, nu);
        if (zq <= 0.0f || std::abs(zq - z) > max_relative_step * std::min(z, zq)) continue;
        label[q] = start;
        stack.push_back(q);
      }
    }
    if (static_cast<int>(region.size()) >= min_pixels) continue;
    for (const int p : region) {
      const int u = p % width, v = p / width;
      depth->at<float>(v, u) = 0.0f;
      for (cv::Mat* other : others) std::fill_n(other->ptr(v) + u * other->elemSize(), other->elemSize(), 0);
    }
    cleared += static_cast<long>(region.size());
  }
  return cleared;
}

std::vector<int> SelectNeighbours(const std::vector<Rigid3d>& world_from_cameras, int reference,
                                  const DenseOptions& options, const PinholeCamera* camera, double target_depth) {
  struct Candidate {
    int index;
    double score;
  };
  std::vector<Candidate> candidates;
  const Rigid3d& ref = world_from_cameras[reference];
  const Eigen::Vector3d ref_axis = ref.rotation().col(2);
  const double max_angle = options.max_viewing_angle_deg * M_PI / 180.0;
  const bool by_triangulation = camera != nullptr && target_depth > 0.0 && options.good_triangulation_deg > 0.0;
  // The probe points: a 3 x 3 grid over the reference's image (a sixth of the size in from the
  // borders) at the target depth, in the world.
  std::vector<Eigen::Vector3d> probes;
  if (by_triangulation) {
    for (const double fu : {1.0 / 6, 0.5, 5.0 / 6}) {
      for (const double fv : {1.0 / 6, 0.5, 5.0 / 6}) {
        const Eigen::Vector3d ray((fu * camera->width - camera->cx) / camera->fx,
                                  (fv * camera->height - camera->cy) / camera->fy, 1.0);
        probes.push_back(ref * (ray * target_depth));
      }
    }
  }
  const double good = options.good_triangulation_deg * M_PI / 180.0;
  for (int i = 0; i < static_cast<int>(world_from_cameras.size()); ++i) {
    if (i == reference) continue;
    const Rigid3d& other = world_from_cameras[i];
    const double baseline = (other.translation() - ref.translation()).norm();
    const double angle = std::acos(std::clamp(ref_axis.dot(other.rotation().col(2)), -1.0, 1.0));
    if (baseline < options.min_baseline || angle > max_angle) continue;
    if (!by_triangulation) {
      candidates.push_back({i, baseline * std::cos(angle)});
      continue;
    }
    // Mean over the probes the candidate sees of the triangulation score: rising linearly to the
    // good angle (depth precision ~ 1 / angle), falling beyond it (window distortion, occlusion);
    // zero past max_viewing_angle_deg or off the candidate's image.
    const Rigid3d other_from_world = other.inverse();
    double score = 0.0;
    int seen = 0;
    for (const Eigen::Vector3d& probe : probes) {
      const Eigen::Vector3d in_other = other_from_world * probe;
      if (in_other.z() <= 0.0) continue;
      const Eigen::Vector2d pixel = ProjectPinhole(*camera, in_other);
      if (pixel.x() < 0 || pixel.y() < 0 || pixel.x() >= camera->width || pixel.y() >= camera->height) continue;
      const Eigen::Vector3d a = (ref.translation() - probe).normalized(),
                            b = (other.translation() - probe).normalized();
      const double theta = std::acos(std::clamp(a.dot(b), -1.0, 1.0));
      if (theta > max_angle) continue;
      ++seen;
      score += theta < good ? theta / good : good / theta;
    }
    if (seen * 3 < static_cast<int>(probes.size())) continue;  // less than a third of the view shared
    candidates.push_back({i, score / static_cast<double>(probes.size())});
  }
  std::sort(candidates.begin(), candidates.end(),
            [](const Candidate& a, const Candidate& b) { return a.score > b.score; });
  std::vector<int> chosen;
  for (const Candidate& c : candidates) {
    if (static_cast<int>(chosen.size()) >= options.neighbours) break;
    chosen.push_back(c.index);
  }
  return chosen;
}

TriangleMesh MergeMeshes(const TriangleMesh& a, const TriangleMesh& b) {
  if (a.empty()) return b;
  if (b.empty()) return a;
  TriangleMesh merged = a;
  const bool normals = a.has_normals() && b.has_normals();
  const bool colors = a.has_colors() && b.has_colors();
  if (!normals) merged.normals.clear();
  if (!colors) merged.colors.clear();
  const uint32_t offset = static_cast<uint32_t>(a.num_vertices());
  merged.positions.insert(merged.positions.end(), b.positions.begin(), b.positions.end());
  if (normals) merged.normals.insert(merged.normals.end(), b.normals.begin(), b.normals.end());
  if (colors) merged.colors.insert(merged.colors.end(), b.colors.begin(), b.colors.end());
  for (const auto& t : b.triangles) merged.triangles.push_back({t[0] + offset, t[1] + offset, t[2] + offset});
  return merged;
}

double MeshMaxRange(const TriangleMesh& mesh, const std::vector<Eigen::Vector3d>& camera_centres) {
  if (mesh.positions.empty() || camera_centres.empty()) return 0.0;
  std::vector<float> ranges;
  ranges.reserve(mesh.positions.size());
  for (const Eigen::Vector3f& vertex : mesh.positions) {
    double best = std::numeric_limits<double>::infinity();
    for (const Eigen::Vector3d& centre : camera_centres) {
      best = std::min(best, (vertex.cast<double>() - centre).squaredNorm());
    }
    ranges.push_back(static_cast<float>(std::sqrt(best)));
  }
  const size_t k = static_cast<size_t>(0.999 * (ranges.size() - 1));
  std::nth_element(ranges.begin(), ranges.begin() + k, ranges.end());
  return ranges[k];
}

absl::StatusOr<DenseResult> RunDenseEnhancement(const std::vector<KeyFrameView>& key_frames,
                                                const RgbdCalibration& calibration, const DenseOptions& options,
                                                TsdfVolume* depth_model) {
  std::string why;
  if (!options.Check(&why)) return absl::InvalidArgumentError("DenseOptions: " + why);
  const auto start = std::chrono::steady_clock::now();
  const double process_cpu_start = CpuSeconds(CLOCK_PROCESS_CPUTIME_ID);
  const int count = static_cast<int>(key_frames.size());
  DenseResult result;
  result.stats.key_frames = count;
  result.camera = calibration.color.Scaled(options.pyramid_level);
  const PinholeCamera& camera = result.camera;
  const int width = camera.width, height = camera.height;

  // 1. Views.
  std::vector<DenseView> views(count);
  std::vector<absl::Status> statuses(count);
  ParallelFor(count, options.threads, [&](int i, int) {
    absl::StatusOr<DenseView> view = PrepareDenseView(key_frames[i], calibration, options.pyramid_level,
                                                      options.sensor_depth_max, options.rolling_shutter_readout_s);
    if (view.ok()) {
      views[i] = *std::move(view);
    } else {
      statuses[i] = view.status();
    }
  });
  for (const absl::Status& status : statuses) RETURN_IF_ERROR(status);
  // What the depth model already explains per view: the sensor's depth, else the model's surface
  // ray-cast from the key frame (its z, 0 = none); step 5 fuses RGB depth nowhere else, and with
  // match_only_unexplained step 3 matches nowhere else.
  std::vector<cv::Mat> model_depth(count), match_masks(count);
  std::vector<char> worth_matching(count, 1);
  const int edge_r = options.sweep.window_radius;
  const cv::Mat edge_kernel = cv::getStructuringElement(cv::MORPH_RECT, cv::Size(2 * edge_r + 1, 2 * edge_r + 1));
  for (int i = 0; i < count; ++i) {
    if (depth_model != nullptr) {
      const cv::Mat vertices = depth_model->Raycast(camera, key_frames[i].world_from_camera).vertex_map;
      model_depth[i] = cv::Mat(height, width, CV_32FC1, cv::Scalar(0));
      for (int v = 0; v < height; ++v) {
        const cv::Vec3f* vertex = vertices.ptr<cv::Vec3f>(v);
        float* z = model_depth[i].ptr<float>(v);
        for (int u = 0; u < width; ++u) z[u] = std::isnan(vertex[u][2]) ? 0.0f : vertex[u][2];
      }
    }
    if (!options.match_only_unexplained) continue;
    cv::Mat explained = views[i].sensor_depth > 0.0f;
    if (!model_depth[i].empty()) explained |= model_depth[i] > 0.0f;
    // Matched: what step 5 could fuse, the unexplained pixels outside the edge guard (the guard's
    // band would only take the foreground's depth, and only as a partner for the neighbours).
    match_masks[i] = explained == 0;
    if (options.sensor_edge_guard) {
      cv::Mat near_sensor;
      cv::dilate(views[i].sensor_depth > 0.0f, near_sensor, edge_kernel);
      match_masks[i].setTo(0, near_sensor);
    }
    // A kept depth lies in a 4-connected region of at least min_region_pixels consistent depths
    // (step 4's small-region filter), all of them matched pixels: smaller pieces of the mask can
    // keep nothing and are not matched, and a key frame with no piece left is not matched at all.
    cv::Mat labels, component_stats, centroids;
    const int components = cv::connectedComponentsWithStats(match_masks[i], labels, component_stats, centroids, 4);
    std::vector<char> keep(components, 0);
    bool any_kept = false;
    for (int c = 1; c < components; ++c) {
      keep[c] = component_stats.at<int>(c, cv::CC_STAT_AREA) >= std::max(1, options.min_region_pixels) ? 1 : 0;
      any_kept = any_kept || keep[c];
    }
    for (int v = 0; v < height; ++v) {
      const int* label = labels.ptr<int>(v);
      uint8_t* mask = match_masks[i].ptr<uint8_t>(v);
      for (int u = 0; u < width; ++u) {
        if (!keep[label[u]]) mask[u] = 0;
      }
    }
    worth_matching[i] = any_kept ? 1 : 0;
    if (!worth_matching[i]) ++result.stats.skipped_key_frames;
  }
  result.stats.seconds_views = Seconds(start);

  // 2-3. Neighbours and plane sweep, one reference per thread at a time.
  std::vector<Rigid3d> poses(count);
  for (int i = 0; i < count; ++i) poses[i] = key_frames[i].world_from_camera;
  std::vector<std::vector<int>> neighbours(count);
  // Neighbours are chosen for the depth the RGB side must resolve: the depth cut (what lies beyond
  // it is the reason to match), or the reference's median sensor depth where that is farther.
  for (int i = 0; i < count; ++i) {
    double target = options.sensor_depth_max;
    std::vector<float> depths;
    const cv::Mat& sensor = views[i].sensor_depth;
    for (int v = 0; v < sensor.rows; v += 4) {
      for (int u = 0; u < sensor.cols; u += 4) {
        if (sensor.at<float>(v, u) > 0.0f) depths.push_back(sensor.at<float>(v, u));
      }
    }
    if (!depths.empty()) {
      std::nth_element(depths.begin(), depths.begin() + depths.size() / 2, depths.end());
      target = std::max(target, static_cast<double>(depths[depths.size() / 2]));
    }
    neighbours[i] = SelectNeighbours(poses, i, options, &camera, target);
  }
  const int required = std::max(1, options.min_consistent_views - 1);
  std::vector<DenseDepthMap> raw_maps(count);
  std::vector<double> cpu_seconds(count, 0.0);
  std::vector<PlaneSweepWorkspace> workspaces(options.threads);
  // n_from_r per (reference, neighbour), refined photometrically when enabled.
  std::vector<std::vector<Rigid3d>> pair_n_from_r(count);
  std::vector<std::vector<int>> pair_neighbour(count);  // the neighbour of each pair
  std::vector<int> refined_pairs(count, 0);
  std::vector<double> rotation_changes(count, 0.0);
  const auto matching_start = std::chrono::steady_clock::now();
  ParallelFor(count, options.threads, [&](int i, int thread) {
    if (!worth_matching[i] || static_cast<int>(neighbours[i].size()) < required) return;
    const double t0 = CpuSeconds(CLOCK_THREAD_CPUTIME_ID);
    std::vector<DenseView> moved;
    moved.reserve(neighbours[i].size());
    for (int n : neighbours[i]) {
      Rigid3d n_from_r = poses[n].inverse() * poses[i];
      if (options.refine_poses) {
        PoseRefinementReport report;
        n_from_r = RefineRelativePose(views[i], views[n], n_from_r, options.pose_refinement, &report);
        if (report.refined) {
          ++refined_pairs[i];
          rotation_changes[i] += report.rotation_change_deg;
        } else if (options.require_refined_pose) {
          continue;  // the pair's epipolar geometry is not verified photometrically: not matched
        }
      }
      pair_n_from_r[i].push_back(n_from_r);
      pair_neighbour[i].push_back(n);
      moved.push_back(views[n]);  // shares the images; only the pose differs
      moved.back().world_from_camera = poses[i] * n_from_r.inverse();
    }
    if (static_cast<int>(moved.size()) < required) return;
    std::vector<const DenseView*> matched;
    for (const DenseView& view : moved) matched.push_back(&view);
    absl::StatusOr<DenseDepthMap> map =
        PlaneSweepDepth(views[i], matched, options.sweep, &workspaces[thread], match_masks[i]);
    if (map.ok()) {
      raw_maps[i] = *std::move(map);
    } else {
      statuses[i] = map.status();
    }
    cpu_seconds[i] = CpuSeconds(CLOCK_THREAD_CPUTIME_ID) - t0;
  });
  for (const absl::Status& status : statuses) RETURN_IF_ERROR(status);
  result.stats.seconds_matching = Seconds(matching_start);
  result.neighbours = pair_neighbour;
  double cpu_total = 0.0, planes_total = 0.0;
  for (int i = 0; i < count; ++i) {
    if (raw_maps[i].depth.empty()) continue;
    ++result.stats.matched_key_frames;
    result.stats.matched_pixels += raw_maps[i].matched_pixels;
    cpu_total += cpu_seconds[i];
    planes_total += raw_maps[i].planes;
    result.stats.matched_share +=
        match_masks[i].empty() ? 1.0 : static_cast<double>(cv::countNonZero(match_masks[i])) / (width * height);
  }
  if (result.stats.matched_key_frames > 0) result.stats.matched_share /= result.stats.matched_key_frames;
  double rotation_change_total = 0.0;
  for (int i = 0; i < count; ++i) {
    result.stats.refined_pairs += refined_pairs[i];
    result.stats.matched_pairs += static_cast<int>(pair_n_from_r[i].size());
    rotation_change_total += rotation_changes[i];
  }
  if (result.stats.refined_pairs > 0) {
    result.stats.mean_rotation_change_deg = rotation_change_total / result.stats.refined_pairs;
  }
  if (result.stats.matched_key_frames > 0) {
    result.stats.matching_cpu_seconds_per_key_frame = cpu_total / result.stats.matched_key_frames;
    result.stats.mean_planes = planes_total / result.stats.matched_key_frames;
  }

  // 4. Geometric consistency against the neighbours' depth maps: what each view offers is its
  // matched depth and, with match_only_unexplained, the known depth (sensor, else model) elsewhere.
  const auto consistency_start = std::chrono::steady_clock::now();
  // The depth neighbour n offers at a pixel (and its sigma): its matched depth, else (with
  // match_only_unexplained) the sensor's, else the depth model's; 0 = none.
  auto offered = [&](int n, int u, int v, float* sigma) -> float {
    if (!raw_maps[n].depth.empty()) {
      const float z = raw_maps[n].depth.at<float>(v, u);
      if (z > 0.0f) {
        *sigma = raw_maps[n].sigma.at<float>(v, u);
        return z;
      }
    }
    if (!options.match_only_unexplained) return 0.0f;
    float z = views[n].sensor_depth.at<float>(v, u);
    if (z <= 0.0f && !model_depth[n].empty()) z = model_depth[n].at<float>(v, u);
    *sigma = static_cast<float>(kSensorSigmaAt1m * z * z);
    return z;
  };
  std::vector<DenseDepthMap> maps(count);
  std::vector<long> region_removed(count, 0);
  ParallelFor(count, options.threads, [&](int i, int) {
    if (raw_maps[i].depth.empty()) return;
    DenseDepthMap& out = maps[i];
    out.planes = raw_maps[i].planes;
    out.depth = cv::Mat(height, width, CV_32FC1, cv::Scalar(0));
    out.sigma = cv::Mat(height, width, CV_32FC1, cv::Scalar(0));
    out.cost = raw_maps[i].cost.clone();
    out.cost_ratio = raw_maps[i].cost_ratio.clone();
    out.views = cv::Mat(height, width, CV_8UC1, cv::Scalar(0));
    std::vector<Rigid3d> n_from_r, r_from_n;
    std::vector<int> others;
    for (size_t j = 0; j < pair_neighbour[i].size(); ++j) {
      const int n = pair_neighbour[i][j];
      if (raw_maps[n].depth.empty() && !options.match_only_unexplained) continue;
      others.push_back(n);
      n_from_r.push_back(pair_n_from_r[i][j]);
      r_from_n.push_back(n_from_r.back().inverse());
    }
    for (int v = 0; v < height; ++v) {
      const float* depth = raw_maps[i].depth.ptr<float>(v);
      const float* sigma = raw_maps[i].sigma.ptr<float>(v);
      const float* ratio = raw_maps[i].cost_ratio.ptr<float>(v);
      for (int u = 0; u < width; ++u) {
        if (depth[u] <= 0.0f || ratio[u] > options.max_cost_ratio) continue;
        const Eigen::Vector3d point = UnprojectPinhole(camera, u, v, depth[u]);
        double weight_sum = 1.0 / (sigma[u] * sigma[u]);
        double depth_sum = depth[u] * weight_sum;
        int agreeing = 0;
        for (size_t j = 0; j < others.size(); ++j) {
          const Eigen::Vector3d in_n = n_from_r[j] * point;
          if (in_n.z() <= 0.0) continue;
          const Eigen::Vector2d pixel = ProjectPinhole(camera, in_n);
          const int pu = static_cast<int>(std::lround(pixel.x())), pv = static_cast<int>(std::lround(pixel.y()));
          if (pu < 0 || pv < 0 || pu >= width || pv >= height) continue;
          float sigma_n = 0.0f;
          const float z_n = offered(others[j], pu, pv, &sigma_n);
          if (z_n <= 0.0f) continue;
          const double bound =
              options.consistency_sigmas * std::hypot(sigma[u], sigma_n) + options.consistency_floor * z_n;
          if (std::abs(in_n.z() - z_n) > bound) continue;
          ++agreeing;
          // The neighbour's point back in the reference frame gives its depth
          // estimate here.
          const double z_back = (r_from_n[j] * UnprojectPinhole(camera, pu, pv, z_n)).z();
          const double w = 1.0 / (static_cast<double>(sigma_n) * sigma_n);
          weight_sum += w;
          depth_sum += z_back * w;
        }
        if (agreeing < options.min_consistent_views - 1) continue;
        const double fused_depth = depth_sum / weight_sum, fused_sigma = 1.0 / std::sqrt(weight_sum);
        if (fused_sigma > options.max_relative_sigma * fused_depth) continue;
        out.depth.at<float>(v, u) = static_cast<float>(fused_depth);
        out.sigma.at<float>(v, u) = static_cast<float>(fused_sigma);
        out.views.at<uint8_t>(v, u) = static_cast<uint8_t>(std::min(255, agreeing + 1));
        ++out.matched_pixels;
      }
    }
    const long removed = RemoveSmallDepthRegions(&out.depth, {&out.sigma, &out.views}, options.min_region_pixels,
                                                 options.region_max_relative_step);
    out.matched_pixels -= static_cast<int>(removed);
    region_removed[i] = removed;
  });
  for (int i = 0; i < count; ++i) {
    result.stats.consistent_pixels += maps[i].matched_pixels;
    result.stats.region_removed_pixels += region_removed[i];
  }
  result.stats.seconds_consistency = Seconds(consistency_start);

  // 5. Fusion where the sensor has nothing and the depth model shows nothing.
  const auto fusion_start = std::chrono::steady_clock::now();
  TsdfOptions far_options;
  far_options.voxel_size = options.far_voxel_size;
  far_options.truncation = options.far_voxel_size * options.far_truncation_voxels;
  far_options.depth_min = options.sweep.depth_min;
  far_options.depth_max = options.sweep.depth_max * 1.1;
  far_options.threads = options.threads;
  far_options.allocation_pixel_stride = 1;
  TsdfVolume far_volume(far_options);
  const bool fuse_near = options.fuse_near && depth_model != nullptr;
  const double near_limit = options.sensor_depth_max - options.near_margin;
  std::vector<float> fused_ranges;
  cv::Mat near_depth(height, width, CV_32FC1), near_weight(height, width, CV_32FC1);
  cv::Mat far_depth(height, width, CV_32FC1), far_weight(height, width, CV_32FC1);
  cv::Mat far_splat_depth, far_splat_weight;
  if (options.keep_depth_maps) result.fused_masks.resize(count);
  for (int i = 0; i < count; ++i) {
    if (maps[i].depth.empty()) continue;
    near_depth.setTo(0.0f);
    near_weight.setTo(0.0f);
    far_depth.setTo(0.0f);
    far_weight.setTo(0.0f);
    // Pixels within a ZNCC window of a sensor-measured pixel: their window straddles what the sensor
    // saw, so at a depth edge their RGB depth is the foreground's (foreground fattening).
    cv::Mat near_sensor;
    if (options.sensor_edge_guard) cv::dilate(views[i].sensor_depth > 0.0f, near_sensor, edge_kernel);
    cv::Mat fused_mask;
    if (options.keep_depth_maps) fused_mask = cv::Mat(height, width, CV_8UC1, cv::Scalar(0));
    long near_count = 0, far_count = 0;
    for (int v = 0; v < height; ++v) {
      const float* depth = maps[i].depth.ptr<float>(v);
      const float* sigma = maps[i].sigma.ptr<float>(v);
      const float* sensor = views[i].sensor_depth.ptr<float>(v);
      const uint8_t* guard = near_sensor.empty() ? nullptr : near_sensor.ptr<uint8_t>(v);
      const float* model = model_depth[i].empty() ? nullptr : model_depth[i].ptr<float>(v);
      for (int u = 0; u < width; ++u) {
        const float z = depth[u];
        if (z <= 0.0f || sensor[u] > 0.0f) continue;
        if (guard != nullptr && guard[u] != 0) continue;             // next to sensor depth: fattening risk
        if (model != nullptr && model[u] > 0.0f) continue;           // the depth model has it
        fused_ranges.push_back(static_cast<float>(UnprojectPinhole(camera, u, v, z).norm()));
        if (fuse_near && z < near_limit) {
          const double sensor_sigma = kSensorSigmaAt1m * z * z;
          near_depth.at<float>(v, u) = z;
          near_weight.at<float>(v, u) =
              static_cast<float>(std::min<double>(options.near_weight_max, std::pow(sensor_sigma / sigma[u], 2)));
          ++near_count;
          if (!fused_mask.empty()) fused_mask.at<uint8_t>(v, u) = 1;
        } else {
          far_depth.at<float>(v, u) = z;
          far_weight.at<float>(v, u) =
              static_cast<float>(std::min(1.0, std::pow(options.far_voxel_size / sigma[u], 2)));
          ++far_count;
          if (!fused_mask.empty()) fused_mask.at<uint8_t>(v, u) = 2;
        }
      }
    }
    if (near_count > 0) depth_model->Integrate(near_depth, views[i].color, camera, poses[i], near_weight);
    if (far_count > 0) {
      // The coarse volume reads one pixel per voxel centre: at 4 cm voxels and a few metres a voxel
      // spans several pixels, so isolated RGB depths would almost never be read and the far mesh
      // would stay empty. Each is spread over its voxel's footprint first (not onto sensor pixels).
      const long splat = SplatSparseDepth(far_depth, far_weight, views[i].sensor_depth > 0.0f, camera.fx,
                                          options.far_voxel_size, &far_splat_depth, &far_splat_weight);
      result.stats.far_pixels_splatted += splat;
      far_volume.Integrate(far_splat_depth, views[i].color, camera, poses[i], far_splat_weight);
    }
    result.stats.near_pixels_fused += near_count;
    result.stats.far_pixels_fused += far_count;
    if (options.keep_depth_maps) result.fused_masks[i] = fused_mask;
  }
  if (!fused_ranges.empty()) {
    const size_t k = static_cast<size_t>(0.999 * (fused_ranges.size() - 1));
    std::nth_element(fused_ranges.begin(), fused_ranges.begin() + k, fused_ranges.end());
    result.stats.rgb_max_range_m = fused_ranges[k];
  }
  if (result.stats.far_pixels_fused > 0) {
    MeshingOptions meshing;
    meshing.threads = options.threads;
    result.far_mesh = ExtractMesh(far_volume, meshing);
    ComponentOptions components;
    components.min_triangles = options.far_min_triangles;
    RemoveSmallComponents(&result.far_mesh, components);
  }
  result.stats.far_vertices = result.far_mesh.num_vertices();
  result.stats.seconds_fusion = Seconds(fusion_start);
  result.stats.cpu_seconds = CpuSeconds(CLOCK_PROCESS_CPUTIME_ID) - process_cpu_start;
  if (options.keep_depth_maps) result.depth_maps = std::move(maps);
  return result;
}

}  // namespace rgbd
