// The enhanced model of the paper (Tang et al. 2016, §3.4.4 end, Figures 9-10): dense geometry from
// the registered colour key frames, fused with the depth model where the depth sensor has none.
//
// Steps (docs/dense.md has the maths, the measured numbers and the commands):
//  1. Views. Each key frame's colour image is undistorted (calibration.color, eq. 2) and scaled by
//     2^-pyramid_level; its depth (possibly cut) is carried into the colour camera's undistorted
//     grid (eq. 9 back-projection through calibration.depth, color_from_depth and the key frame's
//     color_from_depth_motion; nearest depth per pixel), so "the sensor measured this pixel" is
//     known on the matching grid. The depth model is ray-cast from the key frame; with
//     match_only_unexplained only the pixels that neither explains are matched in step 3, and a
//     key frame with none that step 5 could fuse is skipped.
//  2. Neighbours. For each reference key frame, the `neighbours` other key frames with baseline
//     >= min_baseline and an angle between the optical axes <= max_viewing_angle_deg that give
//     the best triangulation angles at the depth to resolve (the depth cut or the reference's
//     median sensor depth, whichever is farther) over the part of the view they share
//     (SelectNeighbours).
//  2b. Optionally (refine_poses), each neighbour's pose relative to the reference is refined by
//     direct photometric alignment through the reference's sensor depth (pose_refinement.h).
//  3. Dense matching by plane sweep with ZNCC (worker/dense/plane_sweep.h), the sensor's depth
//     bounding the search where it exists; per pixel a uniqueness ratio and a predicted sigma_z
//     (the stereo error model of plane_sweep.h: epipolar gradient energy, ZNCC residual, disparity
//     rate). With rolling_shutter_readout_s and a key frame's angular_velocity, each image's rows
//     are first rotated to the middle row's time.
//  4. Geometric consistency. A reference depth survives when at least min_consistent_views - 1
//     neighbours' depth maps agree: the point, moved into the neighbour, has depth z_n' and the
//     neighbour's map has z_n at the projected pixel with
//       |z_n' - z_n| <= consistency_sigmas * sqrt(sigma_r^2 + sigma_n^2) + consistency_floor * z_n.
//     The surviving depth is the inverse-variance mean of the agreeing depths (in the reference
//     frame), its sigma 1 / sqrt(sum of the inverse variances). It is kept only when its match is
//     unique (cost_ratio <= max_cost_ratio) and sigma_z / z <= max_relative_sigma (the gates),
//     and only in a connected region of at least min_region_pixels kept depths (the small-region
//     filter, RemoveSmallDepthRegions).
//  5. Fusion, never over good depth. A pixel's RGB depth is used only where the sensor has no
//     measurement at that pixel (a hole, or beyond sensor_depth_max) AND the depth model, ray-cast
//     from the key frame, shows no surface there, AND no sensor-measured pixel lies within a ZNCC
//     window of it (sensor_edge_guard: foreground fattening at depth edges). Such pixels nearer
//     than sensor_depth_max - near_margin
//     are integrated into the depth model's TSDF (`depth_model`) with the per-pixel weight
//     min(near_weight_max, (sigma_sensor(z) / sigma_z)^2), sigma_sensor = 1.43e-3 z^2 (Khoshelham
//     & Elberink's Kinect model; a sensor pixel has weight 1). The rest (far geometry the 1 cm
//     TSDF cannot hold) goes into a coarse TSDF (far_voxel_size) with weight
//     min(1, (far_voxel_size / sigma_z)^2), meshed by marching cubes, small pieces removed.
// The enhanced mesh is the depth model's mesh (re-extracted after the near fill) merged with
// `far_mesh` (MergeMeshes).
//
// Threads: views, matching and consistency run on `threads` std::threads (one reference key frame
// at a time each, one PlaneSweepWorkspace per thread); the TSDFs parallelise internally.
#pragma once

#include <Eigen/Core>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "common/geometry/camera.h"
#include "common/geometry/rigid3.h"
#include "worker/dense/plane_sweep.h"
#include "worker/dense/pose_refinement.h"
#include "worker/fusion/tsdf_volume.h"
#include "worker/meshing/triangle_mesh.h"

namespace rgbd {

// One registered key frame as the pipeline hands it over.
struct KeyFrameView {
  double timestamp = 0.0;
  cv::Mat color;  // CV_8UC3 BGR as captured (distorted), calibration.color's size
  // CV_16UC1 raw depth (calibration.depth_units_per_metre; 0 = none), possibly
  // cut at a range; calibration.depth's size. May be empty (no sensor depth for
  // this frame).
  cv::Mat depth;
  // The colour camera in the depth model's world frame (registered RGB pose,
  // eq. 19, or the depth odometry's pose times depth_from_color).
  Rigid3d world_from_camera = Rigid3d::Identity();
  // Motion of the sensor between the depth and the colour capture (TUM's images are up to 20 ms
  // apart, a degree under fast rotation): colour camera at its capture time from the depth
  // camera's frame (after calibration.color_from_depth) at the depth capture time. Identity when
  // the two are simultaneous or the motion is unknown.
  Rigid3d color_from_depth_motion = Rigid3d::Identity();
  // Angular velocity of the colour camera at its capture time, in its own frame (rad/s), for the
  // rolling-shutter correction (DenseOptions::rolling_shutter_readout_s); zero = unknown.
  Eigen::Vector3d angular_velocity = Eigen::Vector3d::Zero();
};

struct DenseOptions {
  int pyramid_level = 1;  // matching at 2^-level of the colour resolution
  // Rolling shutter of the colour camera: the time from its first to its last row (seconds; 0 =
  // global shutter). With a key frame's angular_velocity, each row is rotated to the middle row's
  // time before matching (the rotation only: in a hand-held sequence it dominates the row motion).
  double rolling_shutter_readout_s = 0.0;
  PlaneSweepOptions sweep;  // hypotheses, cost, depth prior, sigma model
  // Photometric refinement of each (reference, neighbour) relative pose before matching
  // (worker/dense/pose_refinement.h), using the reference's sensor depth; the given poses stay the
  // key frames' poses in the world (fusion uses them).
  bool refine_poses = true;
  PoseRefinementOptions pose_refinement;
  // With refine_poses: match only the neighbours whose refinement was accepted (the others' relative
  // pose is not verified to the fraction of a pixel the sweep needs).
  bool require_refined_pose = false;
  int neighbours = 4;                   // matched neighbours per reference (>= 2 for consistency)
  double min_baseline = 0.03;           // metres
  double max_viewing_angle_deg = 30.0;  // between the optical axes (and the triangulation angle)
  // Neighbour ranking by triangulation angle at the depth to resolve (SelectNeighbours): the angle
  // at which the score peaks. At level 1 (f ~ 260 px) and 0.25-0.5 px of disparity error, the
  // relative depth error is sigma_px / (f theta): 1 % needs theta ~ 5-11 deg; ZNCC on
  // fronto-parallel windows still matches there. 0 = rank by baseline (the first version).
  double good_triangulation_deg = 10.0;
  int min_consistent_views = 3;      // views agreeing on a depth, the reference included
  double consistency_sigmas = 2.0;   // agreement bound in combined sigmas ...
  double consistency_floor = 0.005;  // ... plus this share of the depth
  // Small-region (speckle) filter after the consistency step: a kept depth survives only in a
  // 4-connected region of at least min_region_pixels kept depths whose neighbours differ by at most
  // region_max_relative_step of the depth (2 %: a surface up to 79 deg from the view ray at level 1,
  // where a pixel spans z / 262). Consistent depths that stand alone are coincidences of views that
  // agree on a wrong surface (on fr1/rpy: single pixels 1-4 m off, docs/dense.md "Isolated
  // survivors"); the same post-processing as OpenCV's filterSpeckles for SGM disparities, which
  // takes only 8- or 16-bit disparities with an absolute step, hence our own on float depths with a
  // relative one (RemoveSmallDepthRegions). 0 or 1 = off.
  int min_region_pixels = 12;
  double region_max_relative_step = 0.02;
  // Confidence gates of a kept (consistent) RGB depth, the same for every sequence (docs/dense.md,
  // "Confidence"): the uniqueness ratio of its match (PlaneSweepOptions, cost_ratio) and its
  // predicted sigma after the consistency merge.
  double max_cost_ratio = 0.8;         // best / second-best minimum cost; 1 = no uniqueness gate
  double max_relative_sigma = 0.02;    // predicted sigma_z / z
  double sensor_depth_max = 4.0;       // metres: the depth model's range (its TSDF depth_max)
  double near_margin = 0.1;            // metres below sensor_depth_max that stay in the fine TSDF
  float near_weight_max = 0.5;         // RGB weight cap in the depth TSDF (a sensor pixel is 1)
  double far_voxel_size = 0.04;        // metres, the coarse TSDF for far geometry
  double far_truncation_voxels = 5.0;  // its truncation in voxels
  size_t far_min_triangles = 50;       // far mesh pieces smaller than this are removed
  // Skip RGB pixels within a ZNCC window (window_radius) of a sensor-measured pixel: at depth edges
  // their windows straddle the edge and take the foreground's depth (foreground fattening).
  bool sensor_edge_guard = true;
  // Match only what the depth model does not explain (issue 24, "dense matching only where the
  // depth model has no surface"): a pixel is matched only where the sensor has no depth and the
  // depth model, ray-cast from the key frame, shows no surface; elsewhere the view offers that known
  // depth (sigma of the sensor model) to its neighbours' consistency check (step 4). A key frame
  // with fewer than max(1, min_region_pixels) pixels that step 5 could fuse (matchable and outside
  // the edge guard) is not matched at all (DenseStats::skipped_key_frames). Nothing that step 5
  // fuses is lost: it fuses only such pixels. false: every pixel is matched (the tools' RGB-against-
  // sensor measurements within the sensor's range).
  bool match_only_unexplained = true;
  bool fuse_near = true;         // integrate near RGB depth into depth_model (when given)
  int threads = 2;               // std::threads for views, matching and consistency
  bool keep_depth_maps = false;  // return the consistent depth maps (tools, tests)
  bool Check(std::string* why) const;
};

struct DenseStats {
  int key_frames = 0;
  int matched_key_frames = 0;             // key frames with enough neighbours to be matched
  int skipped_key_frames = 0;             // not matched: nothing the depth model lacks (match_only_unexplained)
  double matched_share = 0.0;             // mean share of a matched key frame's pixels that were swept
  int matched_pairs = 0;                  // (reference, neighbour) pairs swept
  int refined_pairs = 0;                  // ... whose relative pose the photometric refinement changed
  double mean_rotation_change_deg = 0.0;  // mean rotation correction of the refined pairs
  long matched_pixels = 0;                // plane-sweep depths (before consistency)
  long consistent_pixels = 0;             // after the >= min_consistent_views check and the region filter
  long region_removed_pixels = 0;         // consistent depths the small-region filter removed
  long near_pixels_fused = 0;             // into the depth model's TSDF
  long far_pixels_fused = 0;              // into the coarse TSDF
  long far_pixels_splatted = 0;           // empty pixels the far depths were spread onto (SplatSparseDepth)
  size_t far_vertices = 0;
  double rgb_max_range_m = 0.0;  // 99.9th percentile distance of fused RGB points to their camera
  double seconds_views = 0.0;    // wall seconds per step
  double seconds_matching = 0.0;
  double seconds_consistency = 0.0;
  double seconds_fusion = 0.0;
  double matching_cpu_seconds_per_key_frame = 0.0;  // CPU of one reference's refinement + sweep
  double cpu_seconds = 0.0;                         // process CPU during RunDenseEnhancement (all threads, all steps)
  double mean_planes = 0.0;
  std::string BriefReport() const;
};

struct DenseResult {
  TriangleMesh far_mesh;  // world metres, coloured, from the coarse TSDF
  PinholeCamera camera;   // the working-level pinhole camera of the depth maps
  // With keep_depth_maps: per key frame (input order), the consistent depth map
  // (CV_32FC1 metres, 0 = none), its sigma and whether the pixel was fused
  // (CV_8UC1: 0 no, 1 near, 2 far).
  std::vector<DenseDepthMap> depth_maps;
  std::vector<cv::Mat> fused_masks;
  std::vector<std::vector<int>> neighbours;  // per key frame (input order), the neighbours it was matched with
  DenseStats stats;
};

// Runs steps 1-5 above. `depth_model` (may be null) is the depth TSDF in the
// key frames' world frame: it masks the pixels it already explains and receives
// the near RGB depth. Fails on inconsistent inputs (image sizes or types
// against the calibration, bad options).
absl::StatusOr<DenseResult> RunDenseEnhancement(const std::vector<KeyFrameView>& key_frames,
                                                const RgbdCalibration& calibration, const DenseOptions& options,
                                                TsdfVolume* depth_model = nullptr);

// The views of step 1 (exposed for tests and tools): undistorted, scaled, the
// sensor depth carried into the colour grid.
absl::StatusOr<DenseView> PrepareDenseView(const KeyFrameView& key_frame, const RgbdCalibration& calibration,
                                           int pyramid_level, double sensor_depth_max,
                                           double rolling_shutter_readout_s = 0.0);

// The small-region filter of step 4 (DenseOptions::min_region_pixels): clears, in place, the
// depths (and the same pixels of `others`, e.g. sigma and views maps of the same size) of every
// 4-connected region of positive depths smaller than min_pixels, two pixels being connected when
// their depths differ by at most max_relative_step times the smaller. Returns the pixels cleared.
long RemoveSmallDepthRegions(cv::Mat* depth, const std::vector<cv::Mat*>& others, int min_pixels,
                             double max_relative_step);

// Step 5's far fusion: spreads each positive depth of `depth` (CV_32FC1, with its `weight`) over the
// square of pixels that a cell of `cell_m` at that depth covers (radius ceil(f cell / 2z)), onto
// pixels that have no depth of their own and are not `blocked` (CV_8UC1, may be empty); where
// spreads overlap, the nearest depth wins. A TSDF integrates a depth image by projecting each voxel
// centre to one pixel, so sparse depths (a few per voxel footprint) are otherwise never read.
// Returns the pixels filled.
long SplatSparseDepth(const cv::Mat& depth, const cv::Mat& weight, const cv::Mat& blocked, double focal_px,
                      double cell_m, cv::Mat* splat_depth, cv::Mat* splat_weight);

// Indices of the neighbours of key frame `reference` (step 2), best first. With a camera and a
// target depth (and good_triangulation_deg > 0), candidates are ranked by the triangulation angle
// they give at 9 probe points of the reference's view at that depth, as COLMAP's and OpenMVS's
// view selection rank by triangulation angle: theta / good below the good angle, good / theta
// above it, 0 where the candidate does not see the probe or theta > max_viewing_angle_deg; a
// candidate that sees fewer than a third of the probes is not taken. Without them, by
// baseline * cos(angle between the optical axes) (the first version).
std::vector<int> SelectNeighbours(const std::vector<Rigid3d>& world_from_cameras, int reference,
                                  const DenseOptions& options, const PinholeCamera* camera = nullptr,
                                  double target_depth = 0.0);

// One mesh with both meshes' vertices and triangles; normals and colours are
// kept when both have them.
TriangleMesh MergeMeshes(const TriangleMesh& a, const TriangleMesh& b);

// The model's range as report.json's "mesh.max_range_m": the 99.9th percentile
// over the vertices of the distance to the nearest camera centre (metres); 0
// for an empty mesh or no centres.
double MeshMaxRange(const TriangleMesh& mesh, const std::vector<Eigen::Vector3d>& camera_centres);

}  // namespace rgbd
