// The reconstruction pipeline as one call: what `rgbd reconstruct` runs
// in-process and what a worker runs for a job. Stages (docs/pipeline.md):
// decode -> odometry -> fusion -> meshing -> export, then the paper's RGB
// stages as they land.
#pragma once

#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "common/dataset/dataset.h"
#include "common/dataset/frame.h"
#include "common/geometry/camera.h"

namespace rgbd {

// Where the pipeline's frames come from: a dataset on disk, or a session
// streamed from the server.
class FrameSource {
 public:
  virtual ~FrameSource() = default;
  virtual const RgbdCalibration& calibration() const = 0;
  // The number of frames; for a live source, the number known so far. The pipeline reads frames
  // (WaitForFrame, LoadFrame) on its prefetch thread while it asks size() on its own for the
  // progress, so a growing source must answer size() thread-safely. With the RGB side, LoadFrame is
  // also called from its extraction thread (streaming_rgb.h), concurrently with the prefetch thread.
  virtual size_t size() const = 0;
  virtual absl::StatusOr<RgbdFrame> LoadFrame(size_t index) = 0;
  // Blocks until frame `index` can be loaded (true) or the sequence is complete without it
  // (false). The pipeline's frame loop asks for each frame in order before loading it, so a source
  // that is still growing (a live session) is consumed as its frames arrive. A source that knows
  // all its frames answers at once.
  virtual absl::StatusOr<bool> WaitForFrame(size_t index) { return index < size(); }
  // True while frames arrive in real time (a live session): the pipeline then keeps its background
  // work (the RGB side) from taking the CPU while the tracker has frames waiting.
  virtual bool live() const { return false; }
};

// A FrameSource over a Dataset on disk.
class DatasetFrameSource : public FrameSource {
 public:
  explicit DatasetFrameSource(Dataset dataset) : dataset_(std::move(dataset)) {}
  const RgbdCalibration& calibration() const override { return dataset_.calibration(); }
  size_t size() const override { return dataset_.size(); }
  absl::StatusOr<RgbdFrame> LoadFrame(size_t index) override { return dataset_.LoadFrame(index); }

 private:
  Dataset dataset_;
};

struct PipelineOptions {
  double depth_min = 0.1;    // metres; nearer depth is ignored
  double depth_max = 4.0;    // metres; further depth is ignored (the range-extension experiment)
  bool no_rgb = false;       // run the depth side alone
  double voxel_size = 0.01;  // TSDF voxel edge, metres
  double truncation = 0.04;  // TSDF truncation distance, metres
  int threads = 0;           // worker threads; 0 = hardware concurrency
  // What the odometry aligns each frame to: "model" (the TSDF ray-cast at the
  // last pose, frame-to-model), "keyframe" or "frame" (the previous frame).
  // docs/odometry.md measures them.
  std::string odometry_target = "model";
  // Frame-to-model: the model is ray-cast at 2^-level of the image resolution
  // (0 = full).
  int model_raycast_level = 2;  // measured: ATE 2.66 vs 2.61 cm (level 1), 7 s
                                // less CPU (docs/pipeline.md)
  // Frame-to-model: the model is ray-cast every N-th frame; the frames in
  // between align to the last prediction (a model key frame), which costs a
  // pyramid build instead of a ray cast.
  int model_raycast_every = 3;  // measured: ATE 2.54 vs 2.66 cm (every frame), 3 s less CPU
  // Gauss-Newton iterations of the ICP per pyramid level, finest first (each
  // level stops early once its update is below 1e-4 rad / 0.1 mm). Measured on fr1/rpy
  // (docs/benchmarks.md): {4, 5, 5} gives ATE 2.53 cm for 0.8 s less CPU than {6, 8, 10} (2.54 cm).
  std::vector<int> icp_iterations = {4, 5, 5};
  // The ICP weighs its residuals by the depth noise model (IcpOptions::depth_noise_weights; the
  // floor is the TSDF's voxel_size / sqrt(12)). Measured on fr1/rpy: ATE 1.83-2.05 cm over five
  // iteration settings, against 2.49-2.65 cm with equal weights (docs/odometry.md).
  bool icp_depth_noise_weights = true;
  // Seed a weak or failed alignment from the colour features (DepthOdometryOptions::feature_seed).
  bool odometry_feature_seed = true;
  // Quadric decimation bound (metres) on the mesh's deviation; 0 = no decimation. Off by default:
  // on fr1/rpy it costs ~1.5 s of a ~9.5 s run, and the undecimated mesh compresses better in
  // Draco (1/12.9 of its PLY vs 1/11.9); 0.005 (half a voxel) gives a 2.4x smaller mesh.drc.
  double decimation_error = 0.0;
  // A calibration that came from the dataset or from defaults (not a file, not a sensor's
  // published values) is checked against the depth images' occluding contours, and the colour
  // camera estimated there replaces it when its edge score is color_camera_adopt_ratio times better
  // (color_camera_check.h; report.json calibration.edge_check). The depth side needs it too: the
  // ICP's colour term reads colour at the depth pixels only when they are registered (on chess
  // seq-01 the 585 px guess as registered costs the depth odometry 3.39 against 2.58 cm ATE). Not
  // for live sources.
  bool color_camera_check = true;
  double color_camera_adopt_ratio = 1.25;
  // The joint optimization of the depth poses with the RGB tracks (§3.4.2, worker/optimization
  // RefineDepthTrajectory), with the RGB side only. On fr1/rpy 1.87 -> 1.22 cm ATE (1.07 cm without
  // loop edges; docs/optimization.md, docs/benchmarks.md).
  bool optimize = true;
  // Explicit loop edges in that optimization (worker/optimization/loop_closure.h): the front end's
  // key frames matched against earlier ones near them, verified by rigid RANSAC on their depth
  // points, added as switchable eq. 12 point pairs. See docs/optimization.md "Loop edges" for what
  // they do on fr1/rpy.
  bool loop_closure = true;
  // The refinement's ICP priors with the shape of each alignment's Hessian (IcpPriorInformation,
  // docs/optimization.md "ICP priors with their information"); false: fixed sigmas.
  bool icp_information_priors = true;
  // The sliding-window refinement while frames are tracked (worker/pipeline/streaming_rgb.h): after
  // every sliding_window_every new key frames, the frames of the last sliding_window_key_frames key
  // frames are refined (10 iterations, earlier frames held); the live previews show its poses and
  // the final solve starts from them. With optimize only.
  bool sliding_window = true;
  int sliding_window_key_frames = 6;
  int sliding_window_every = 3;
  // SIFT key points kept per colour frame (the strongest; SiftOptions::max_features): the RGB
  // front end's matching and the joint solve's size follow it.
  int rgb_max_features = 4000;
  // SIFT's finest octave (SiftOptions::first_octave): -1 doubles the colour image first (Lowe's
  // and OpenCV's default), 0 starts at its own resolution: less than half of SIFT's time, a third
  // of the key points (the smallest), and on fr1/rpy the same trajectory (docs/rgb_side.md, "SIFT's
  // first octave"). A phone's 1920x1440 colour doubled would be 11 megapixels a frame.
  int rgb_sift_first_octave = 0;
  // SIFT's DoG contrast threshold (SiftOptions::contrast_threshold; OpenCV's default 0.04).
  double rgb_sift_contrast_threshold = 0.01;
  // FLANN leaves visited per descriptor query when frames are matched (MatchOptions::checks).
  int rgb_match_checks = 64;
  // The frames the RGB front end describes (FrameSelectionOptions, worker/features/front_end.h): a
  // frame gets SIFT and matching when the odometry has turned it by rgb_frame_min_rotation_deg or
  // moved it by rgb_frame_min_translation_m since the last described frame, or
  // rgb_frame_max_interval_s has passed; the others enter the solve through their ICP constraints
  // only. All 0: every frame, as the paper does. The defaults: 2 deg is about one frame of a
  // hand-held scan's median turn at 30 Hz (fr1/rpy 2.2, chess 1.6), 2 cm a fifth of eq. 8's key-frame
  // baseline, and at least 5 frames a second are described. Measured (docs/benchmarks.md "Frame
  // selection"): fr1/rpy 132 of 200 frames described, 112.7 -> 76.9 s, ATE 1.23 -> 1.22 cm; chess
  // 300 of 1000, ATE unchanged; 5 deg / 5 cm / 0.5 s was faster but cost 0.2 cm on fr1/rpy.
  double rgb_frame_min_rotation_deg = 2.0;
  double rgb_frame_min_translation_m = 0.02;
  double rgb_frame_max_interval_s = 0.2;
  // RgbFrontEndOptions::guided_matching: each pair's features are matched by projection with the
  // depth odometry's relative pose (worker/features/matching.h) instead of FLANN over whole frames
  // (docs/benchmarks.md "Session 17"). false: FLANN, as before session 17.
  bool rgb_guided_matching = true;
  // The final joint solve (RefinementOptions): Levenberg-Marquardt iterations per solve. It starts from the sliding
  // windows' poses, near its optimum: 20 (of 50 before) left the ATE within 0.01 cm on fr1/rpy (1.212 -> 1.218 cm) and
  // chess's first 300 frames (2.099 -> 2.097 cm) and took 13 s (27 %) off fr1's optimization stage (docs/benchmarks.md,
  // "Profile of the whole pipeline").
  int refine_max_iterations = 20;
  // The refined trajectory is kept only if the depth images agree under it at most this many times
  // as badly as under the odometry's (median point-to-plane distance of frame pairs a second or
  // more apart, in sigmas of the depth noise; worker/evaluation/depth_consistency.h); 0: no check.
  double refine_gate_max_ratio = 3.0;
  // The SfM's key-frame observations unrolled to each frame's timestamp (worker/features/
  // rolling_shutter.h) with the readout the joint optimization estimated and the refined poses'
  // angular velocities, before the RGB model is built and registered (§3.3.2, §3.4). Only when the
  // optimization was applied; false: the global-shutter observations (docs/rgb_side.md).
  bool sfm_rolling_shutter = true;
  // The enhanced model (§3.4.4, worker/dense): dense matching of the key frames fused where the
  // depth sensor has none. Runs with the RGB side only.
  bool dense = true;
  // The dense matching uses the registered colour poses (eq. 19) when the registration's 3D
  // check-point RMSE is at most this (metres), the depth odometry's otherwise.
  double dense_max_checkpoint_rmse = 0.03;
  // Which frames the dense stage matches. 0: the SfM key frames, with their registered poses (eq.
  // 19) under the rule above. N >= 1: every Nth posed frame, with the refined odometry's colour
  // poses (the registration gives poses to the key frames only). Denser views give each reference
  // longer-baseline partners and, with dense_min_views = 5, views enough to agree on (docs/dense.md,
  // "Isolated survivors and the pipeline's dense frames").
  int dense_frame_stride = 2;
  // At most this many frames are matched: a longer scan gets a larger stride (the stage's time and
  // memory grow with its frames: ~0.4 s CPU and ~1.5 MB of images each at 640x480).
  int dense_max_frames = 300;
  // DenseOptions::min_consistent_views (the reference included; the neighbours matched are at least
  // this minus one, 4 otherwise) and DenseOptions::max_relative_sigma, the kept RGB depths'
  // predicted sigma_z / z.
  int dense_min_views = 5;
  double dense_max_relative_sigma = 0.01;
  // DenseOptions::match_only_unexplained: the dense stage matches only the pixels that neither the
  // sensor nor the depth model explains, and skips the frames with nothing to add (docs/dense.md,
  // "Matching only what the depth model lacks"). false: every pixel, as before session 17.
  bool dense_match_only_unexplained = true;
  // PoseRefinementOptions::refine_translation: the dense stage's photometric pair refinement fits
  // the translation too. false (default since session 18): the rotation only, which the near sensor
  // depth constrains for every depth (docs/dense.md "Session 18").
  bool dense_refine_translation = false;
  int draco_position_bits = 11;  // Draco position quantization
  int draco_normal_bits = 6;     // Draco normal quantization (octahedral), 6 bits = about 3 degrees
  // Draco encoder speed/ratio, 0 (fast) .. 10 (small). 4 (Draco's standard edgebreaker): mesh.drc
  // 1/12.3 of the PLY on fr1/rpy for ~1 s less CPU than 7 (valence edgebreaker, 1/12.9).
  int draco_compression_level = 4;
  uint64_t random_seed = 42;  // every randomized stage draws from this, so runs repeat
  // Live previews (PipelineHooks::preview): every this many seconds of the frame loop, the model so
  // far is meshed, simplified and published; 0 = never.
  double preview_interval_s = 0.0;
  double preview_cell_size = 0.03;  // metres: the preview mesh's vertex-clustering cell
  // When the frames have depth beyond depth_max (which no stage reads: depth_cut_source.h), the
  // enhanced mesh is held against that withheld depth after the export (worker/evaluation/
  // range_evaluation.h) and report.json "range_eval" gets the numbers `rgbd eval --mesh` prints.
  bool range_eval = true;

  bool Check(std::string* why) const;
  // JSON with the keys above (as sent with a job); unknown keys are an error.
  static absl::StatusOr<PipelineOptions> FromJson(const nlohmann::json& json);
  nlohmann::json ToJson() const;
};

// Called as the pipeline advances: the stage's name and its fraction done
// (0..1), and the overall fraction (monotonic). Returning false asks the
// pipeline to stop (cancel); it then returns absl::CancelledError at the next
// check.
using ProgressCallback = std::function<bool(const std::string& stage, double stage_fraction, double overall)>;

// A snapshot of a reconstruction in progress (live mode, issue 13).
struct PipelinePreview {
  int sequence = 0;                     // 1, 2, ... in publication order
  size_t frames_processed = 0;          // frames tracked and fused so far
  double newest_frame_timestamp = 0.0;  // colour timestamp of the newest frame tracked, seconds
  std::string trajectory_tum;           // the trajectory so far, TUM text (trajectory.txt's format)
  std::string mesh_drc;                 // the model so far: a vertex-clustered mesh, Draco
};
using PreviewCallback = std::function<void(const PipelinePreview& preview)>;
// Called after every tracked frame: frames processed so far and the frame's colour timestamp.
using FrameCallback = std::function<void(size_t frames_processed, double timestamp)>;

// Everything the caller may observe while the pipeline runs; every member may be empty.
struct PipelineHooks {
  ProgressCallback progress;
  FrameCallback frame_tracked;  // on the pipeline's thread: keep it cheap
  // Every options.preview_interval_s seconds of the frame loop (when > 0). Called on a background
  // thread of the pipeline, one preview at a time (a preview still being published when the next
  // is due makes the pipeline skip that one, so a slow callback never stalls tracking); the last
  // call returns before RunPipeline does.
  PreviewCallback preview;
};

struct PipelineResult {
  nlohmann::json report;   // what report.json holds (docs/CONTRACT.md)
  std::string output_dir;  // where the artifacts were written
};

// The frames the dense stage matches (PipelineOptions::dense_frame_stride, dense_max_frames): with
// stride 0 the key frames, otherwise every stride-th of the `posed` frames from the first; the
// stride is raised (for the key frames: every k-th of them is kept) until at most max_frames
// remain. *stride_used is the stride over the frames or the key frames that was applied.
std::vector<size_t> SelectDenseFrames(size_t posed, const std::vector<size_t>& keyframes, int stride, int max_frames,
                                      int* stride_used);

// Runs the whole pipeline over `source` and writes the artifacts of
// docs/CONTRACT.md into `output_dir` (created if needed): mesh.drc, mesh.ply,
// mesh_depth_only.drc, trajectory.txt, trajectory_rgb.txt, report.json. Bad
// input fails with a status; it never aborts the process.
absl::StatusOr<PipelineResult> RunPipeline(FrameSource& source, const PipelineOptions& options,
                                           const std::string& output_dir, const PipelineHooks& hooks);
absl::StatusOr<PipelineResult> RunPipeline(FrameSource& source, const PipelineOptions& options,
                                           const std::string& output_dir, const ProgressCallback& progress = nullptr);

}  // namespace rgbd
