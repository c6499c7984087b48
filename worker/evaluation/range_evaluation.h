// The enhanced model held against the depth the job did not use (issue 23, the paper's §3.4.4 and
// Figures 9-10): what the RGB side added beyond the depth cut, measured against the sensor's own
// depth beyond that cut.
//
// A job run with `depth_max = M` never reads depth beyond M (worker/pipeline/depth_cut_source.h),
// so every sensor pixel farther than M is a reference the reconstruction is independent of. This
// module measures, over frames sampled from the sequence and posed by the job's own trajectory:
//  - extra vertices: vertices of the enhanced mesh with no depth-only vertex within
//    `match_tolerance_m` (what the RGB side added);
//  - their error along the viewing ray against the sensor where a pixel beyond the cut sees them
//    (visible: no enhanced-mesh vertex in front of them at that pixel), signed (positive: the vertex
//    lies behind the surface the sensor measured) and absolute, and the share within 3 sigma of the
//    sensor's depth noise (sigma_z = noise_coefficient * z^2, Khoshelham & Elberink 2012);
//  - completeness: the share of the sensor's beyond-cut surface (pixels sampled on a grid of every
//    frame used) that lies within `completeness_radius_m` of the enhanced mesh, and of the
//    depth-only mesh for comparison;
//  - the range reached: the 99th percentile of the sensor depth over the beyond-cut samples that
//    the enhanced mesh reproduces (within the completeness radius);
//  - the same errors and completeness per band of sensor depth (`band_width_m` wide from the cut),
//    so a spread or a bias that grows with range shows where it starts.
#pragma once

#include <cstddef>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "common/dataset/dataset.h"
#include "common/dataset/frame.h"
#include "common/geometry/camera.h"
#include "common/geometry/rigid3.h"
#include "worker/meshing/triangle_mesh.h"

namespace rgbd {

struct RangeEvalOptions {
  double beyond_m = 4.0;             // the depth cut M: sensor depth beyond it is the reference
  double sensor_depth_max_m = 10.0;  // sensor depth beyond this is not trusted as a reference
  // A vertex of the enhanced mesh within this of a depth-only vertex is shared, not extra. Above the
  // meshes' Draco quantization (11 bits: ~3 mm over a 6 m box) and below the TSDF voxel.
  double match_tolerance_m = 0.005;
  double completeness_radius_m = 0.05;  // the "within 5 cm"
  // A vertex counts as visible at a pixel when it is at most this (plus 3 sigma of the sensor
  // noise at its depth) behind the nearest enhanced-mesh vertex projected into the same cell.
  double visibility_tolerance_m = 0.03;
  // Depth noise model of the sensor, sigma_z = noise_coefficient * z^2 (metres; Kinect v1).
  double noise_coefficient = 1.43e-3;
  int max_frames = 40;               // frames sampled evenly among those the trajectory poses
  int pixel_stride = 8;              // completeness: every Nth pixel in each direction
  int zbuffer_cell_px = 2;           // visibility: the enhanced mesh's z-buffer cell, pixels
  int max_observations = 8;          // per extra vertex: at most this many frames' errors (median taken)
  double band_width_m = 0.5;         // RangeEvalResult::bands: sensor depth bands this wide from the cut
  double max_association_dt = 0.02;  // a frame takes the trajectory pose nearest its colour time
  int threads = 0;                   // 0 = hardware concurrency

  bool Check(std::string* why) const;
};

// The errors and completeness of one band of sensor depth [from_m, to_m) beyond the cut.
struct RangeEvalBand {
  double from_m = 0.0, to_m = 0.0;
  size_t seen = 0;  // seen extra vertices whose sensor depth lies in the band
  double error_signed_median_m = 0.0, error_abs_median_m = 0.0, error_abs_p90_m = 0.0;
  size_t reference_samples = 0;  // beyond-cut sensor samples in the band
  double completeness_5cm = 0.0;
};

struct RangeEvalResult {
  double beyond_m = 0.0;
  int frames_used = 0;
  size_t extra_vertices = 0;   // enhanced-mesh vertices not in the depth-only mesh
  size_t seen_beyond_cut = 0;  // of these, the ones a visible beyond-cut sensor pixel sees
  // Over the seen extra vertices (each vertex: the median of its frames' errors along the ray),
  // metres; the relative ones divide each by the sensor depth at the pixel.
  double error_signed_median_m = 0.0;
  double error_abs_median_m = 0.0;
  double error_abs_p90_m = 0.0;
  double error_rel_signed_median = 0.0;
  double error_rel_abs_median = 0.0;
  double within_3_sigma = 0.0;               // share of the seen extra vertices with |error| <= 3 sigma_z
  size_t reference_samples = 0;              // beyond-cut sensor samples (completeness's denominator)
  double completeness_5cm = 0.0;             // share of them within the radius of the enhanced mesh
  double completeness_depth_only_5cm = 0.0;  // the same for the depth-only mesh
  double max_range_m = 0.0;                  // p99 of the sensor depth of the samples the enhanced mesh reproduces
  double reference_max_depth_m = 0.0;        // p99 of the sensor depth of all beyond-cut samples
  std::vector<RangeEvalBand> bands;          // by sensor depth, nearest first; bands with neither omitted

  nlohmann::json ToJson() const;  // the CONTRACT's keys and the rest above
  std::string ToText() const;
};

// One frame to evaluate: its index for the loader and the depth camera's pose in the job's world.
struct RangeEvalFrame {
  size_t index = 0;
  Rigid3d world_from_depth = Rigid3d::Identity();
};

// Loads frame `index` with its full, uncut depth.
using RangeEvalLoader = std::function<absl::StatusOr<RgbdFrame>(size_t index)>;

// The frames of a sequence (their colour timestamps, in order) that the trajectory poses within
// max_dt, at most max_frames of them spread evenly; each with its trajectory pose.
std::vector<RangeEvalFrame> SelectRangeEvalFrames(const std::vector<double>& color_timestamps,
                                                  const std::vector<StampedPose>& world_from_depth, int max_frames,
                                                  double max_dt);

// The measurement above. `calibration.depth` is the camera of the frames' depth images (with its
// distortion; the images are undistorted onto its pinhole grid as the pipeline does).
absl::StatusOr<RangeEvalResult> EvaluateRangeExtension(const TriangleMesh& enhanced, const TriangleMesh& depth_only,
                                                       const RgbdCalibration& calibration,
                                                       const std::vector<RangeEvalFrame>& frames,
                                                       const RangeEvalLoader& load, const RangeEvalOptions& options);

// `rgbd eval --mesh OUT_DIR --dataset DATASET [--beyond M]`: reads the job's mesh.ply (or
// mesh.drc), mesh_depth_only.drc, trajectory.txt and report.json (its options: depth_max for the
// default cut) from out_dir, and the dataset with `dataset_options`. beyond_m <= 0 takes the job's
// depth_max.
absl::StatusOr<RangeEvalResult> EvaluateJobOutput(const std::string& out_dir, const std::string& dataset_path,
                                                  const DatasetOptions& dataset_options, RangeEvalOptions options);

}  // namespace rgbd
