// The RGB front end of the pipeline (Tang et al. 2016, §3.3.1-3.3.2, up to the SfM): SIFT features
// of every frame, sequential matching, F/H RANSAC, tracks, Algorithm 1 with the registered depth and
// the initial (depth odometry) poses, and key frames by eq. 8.
//
// Frames are loaded one at a time through a callback; only key-point positions, their depth points
// and the descriptors of the frames still to be matched against (the last `match_window` frames and
// the previous key frame) are held, so 200 frames cost a few tens of MB.
//
// Matching: frame i is matched with frames i-1 ... i-match_window and with the previous key frame;
// every pair's matches pass the ratio + symmetric test and the F/H RANSAC (matching.h) and are joined
// into tracks (tracks.h), which Algorithm 1 (false_match_rejection.h) then filters.
//
// Counts for report.json "rejection" (in pairwise matches, summed over all matched pairs):
//   matches_in:           matches after the ratio and symmetric tests,
//   rejected_ransac:      of those, rejected by the F/H RANSAC,
//   rejected_depth_aided: of the RANSAC inliers, those whose two observations are not both kept in
//                         one track by Algorithm 1 (including tracks dropped as contradictory).
//
// Depth: the depth is read at the key point's raw (distorted) position rounded to the nearest
// pixel: in the depth image itself when it is registered to the colour image (RgbdCalibration::
// depth_registered_to_color), otherwise in the depth mapped into the colour camera through both
// intrinsics and color_from_depth (worker/depth/depth_registration.h), so that a two-camera rig's
// tracks get their depth points and depth test too.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "common/dataset/dataset.h"
#include "common/dataset/frame.h"
#include "common/geometry/camera.h"
#include "common/geometry/rigid3.h"
#include "worker/features/false_match_rejection.h"
#include "worker/features/keyframes.h"
#include "worker/features/matching.h"
#include "worker/features/sift.h"
#include "worker/features/tracks.h"

namespace rgbd {

// The instant the initial poses describe. A depth odometry gives frame i's pose at its DEPTH image's
// time (world_from_depth_i * depth_from_color is then the colour camera where it was when the depth
// image was taken); ground truth (TUM) gives the colour camera at its COLOUR image's time. The two
// images of a TUM frame are up to 20 ms apart (fr1/rpy: median 7 ms), i.e. 0.3 deg median and up to
// 1.2 deg of rotation on fr1/rpy, 3-10 px: far more than the SfM's pixel noise.
enum class InitialPoseTime {
  kDepthTimestamp,  // world_from_camera[i] is the colour camera at frame i's depth timestamp
  kColorTimestamp,  // world_from_camera[i] is the colour camera at frame i's colour timestamp
};

// One key frame's features with their depth points, for loop closure (worker/optimization/
// loop_closure.h).
struct KeyFrameFeatures {
  int frame = 0;                                  // index into the pose vector
  FrameFeatures features;                         // with descriptors
  std::vector<Eigen::Vector3d> points_in_camera;  // per key point, metres, colour camera (eq. 9)
  std::vector<bool> has_point;                    // per key point: the depth gave a point
};

// Which frames the front end describes (SIFT, matching, key-frame test) and which it only records
// (timestamps and initial pose, no features): issue 24's "SIFT only on key-frame candidates chosen
// from the depth poses". Consecutive frames of a 30 Hz scan are 1-2 cm and 1-2 degrees apart; their
// tracks add views but almost no baseline (eq. 8 rejects them as key frames anyway), and the solve
// ties an undescribed frame to its neighbours through its ICP constraint. A frame is described when
// its initial pose has turned by at least min_rotation_deg or moved by at least min_translation_m
// since the last described frame, or max_interval_s has passed since then; frame 0 always is. The
// thresholds are physical, so a 15 Hz scan and a 30 Hz scan of the same motion describe the same
// views. All zero (the default): every frame is described, as the paper does.
struct FrameSelectionOptions {
  double min_rotation_deg = 0.0;
  double min_translation_m = 0.0;
  double max_interval_s = 0.0;
  bool Check(std::string* why) const;
  bool DescribesEveryFrame() const {
    return min_rotation_deg <= 0.0 && min_translation_m <= 0.0 && max_interval_s <= 0.0;
  }
};

// FrameSelectionOptions applied to frames in order. Deterministic: it sees only the poses and times.
class FrameSelector {
 public:
  explicit FrameSelector(const FrameSelectionOptions& options) : options_(options) {}
  // Whether the next frame (initial pose, colour timestamp) is described.
  bool Next(const Rigid3d& world_from_camera, double timestamp);

 private:
  FrameSelectionOptions options_;
  bool any_ = false;
  Rigid3d last_pose_ = Rigid3d::Identity();
  double last_time_ = 0.0;
};

struct RgbFrontEndOptions {
  FrameSelectionOptions frame_selection;
  SiftOptions sift;
  MatchOptions match;
  // Search by projection (matching.h, MatchFeaturesGuided) with the initial poses instead of
  // FLANN over whole frames: every pair this front end matches (the sequential window, the previous
  // key frame, the earlier key frames) has the depth odometry's relative pose. false: FLANN.
  bool guided_matching = true;
  GuidedMatchOptions guided;
  VerificationOptions verification;
  FalseMatchOptions rejection;  // Algorithm 1, including the 8 m depth range
  KeyFrameOptions key_frames;
  int match_window = 2;  // a described frame is matched with the previous match_window described frames (>= 1)
  // Key-frame matching (beyond the paper's sequential matching): a new key frame is also matched
  // with up to key_frame_match_count earlier key frames (other than the previous one) whose initial
  // viewing directions lie within key_frame_match_max_angle_deg of its own, the closest directions
  // first. On a camera that turns back and forth (fr1/rpy) this joins the tracks of a revisited
  // scene part across key frames far apart in time, i.e. across the camera's whole baseline, which
  // sequential tracks (a few frames of the same 1-3 cm) never reach. 0 turns it off. Key frames then
  // keep their descriptors (~1 MB each).
  int key_frame_match_count = 10;
  double key_frame_match_max_angle_deg = 40.0;
  // Re-timing (off when the frames carry no distinct colour / depth timestamps, e.g. synthetic
  // data): the poses are interpolated (translation linearly, rotation by slerp, between the frames
  // bracketing the instant) to each frame's colour time, for Algorithm 1 and the SfM
  // (RgbFrontEndResult::world_from_camera), and to its depth time for eq. 10; and the depth of a
  // key point is read where the colour pixel's ray lay at the depth image's time (the rotation
  // between the two instants applied to the ray; their < 2 mm translation is ignored).
  InitialPoseTime pose_time = InitialPoseTime::kDepthTimestamp;
  bool retime_poses = true;
  // Keep every key frame's features (descriptors, ~1 MB each) and depth points in
  // RgbFrontEndResult::key_frame_features, for loop closure.
  bool keep_key_frame_features = false;
  // RunRgbFrontEnd: threads that load frames and extract their SIFT features ahead of the
  // (sequential) matching loop, at most extraction_lookahead frames ahead of it (the streaming side,
  // worker/pipeline/streaming_rgb.h, uses one extraction thread and the same lookahead). The loader
  // is called by one thread at a time (it need not be thread-safe), possibly slightly out of frame
  // order. Results do not depend on the thread count.
  int extraction_threads = 2;
  int extraction_lookahead = 6;

  bool Check(std::string* why) const;
};

// report.json "rejection".
struct RejectionCounts {
  int64_t matches_in = 0;
  int64_t rejected_ransac = 0;
  int64_t rejected_depth_aided = 0;
};

struct RgbFrameStats {
  bool described = true;  // FrameSelectionOptions chose it (else it has no features)
  int num_features = 0;
  int num_matches_previous = 0;  // verified matches with the previous described frame (i-1 without a selection)
  bool is_key_frame = false;
  double baseline_m = 0.0;            // B_l to the previous key frame (eq. 8)
  double correspondence_ratio = 0.0;  // R_c with the previous key frame (eq. 8)
  double seconds = 0.0;               // load + features + matching of this frame
};

struct RgbFrontEndResult {
  std::vector<int> key_frames;  // frame indices, ascending; frame 0 first
  std::vector<Track> tracks;    // Algorithm 1's kept tracks: undistorted pixels in all frames,
                                // point_in_world in the initial poses' world frame
  PinholeCamera camera;         // the ideal (undistorted) colour camera of the tracks' pixels
  // The colour camera's pose at each frame's colour timestamp (the input poses re-timed, or the
  // input poses themselves without re-timing): the poses the tracks' pixels belong to. Pass these
  // (not the input poses) to RunSfmAndRegister.
  std::vector<Rigid3d> world_from_camera;
  bool poses_retimed = false;  // the re-timing ran (distinct colour and depth timestamps)
  RejectionCounts rejection;
  TrackBuildStats track_stats;  // before Algorithm 1
  FalseMatchStats false_match_stats;
  std::vector<RgbFrameStats> frames;
  int described_frames = 0;  // frames with features (FrameSelectionOptions)
  // With keep_key_frame_features: per key frame (in key_frames' order), its features and depth
  // points, read as the tracks' are (at the re-timed pixel, in the colour camera at the depth
  // image's instant).
  std::vector<KeyFrameFeatures> key_frame_features;
  int64_t matched_pairs = 0;
  int64_t pairs_without_model = 0;     // pairs rejected as a whole (too few matches / no model)
  int64_t key_frame_pairs = 0;         // of matched_pairs: the extra key-frame pairs (key_frame_match_count)
  int64_t key_frame_pair_matches = 0;  // their verified matches
  double seconds_features = 0.0;       // SIFT (summed over the extraction threads) + match index
  double seconds_matching = 0.0;       // FLANN + F/H RANSAC
  double seconds_rejection = 0.0;      // tracks + Algorithm 1
  double seconds_total = 0.0;

  // Tracks restricted to the key frames, with >= min_views key-frame observations.
  std::vector<Track> KeyFrameTracks(int min_views = 2) const;
  // The tracks with >= min_views key-frame observations, with ALL their observations (the same
  // tracks as KeyFrameTracks, in the same order).
  std::vector<Track> TracksSeenInKeyFrames(int min_views = 2) const;
  std::string BriefReport() const;
};

// The pose at time t from poses[0..count) taken at ascending times[0..count): translation linear,
// rotation slerp on the bracketing segment; before the first or after the last time the end
// segment is extended (constant velocity), by at most one segment. A single pose is returned as
// is. The front end's re-timing (RgbFrontEndOptions::retime_poses) uses it.
Rigid3d PoseAtTime(const std::vector<double>& times, const std::vector<Rigid3d>& poses, int count, double t);

// The frames of `dataset` that `poses` cover (a pose within max_dt_s of the colour timestamp, in
// order) and their poses interpolated (PoseAtTime) to the colour timestamps. Ground truth (TUM: ~100
// Hz) taken at the nearest time instead would be up to 5 ms off, i.e. 0.25 deg at fr1/rpy's 50
// deg/s, about 2 px. A trajectory stamped with the frames' own colour timestamps (the pipeline's)
// is returned as is.
struct FramePoses {
  std::vector<size_t> frame_of;            // tool frame -> dataset record
  std::vector<Rigid3d> world_from_camera;  // parallel: the pose at that record's colour timestamp
};
FramePoses PosesAtColorTimes(const Dataset& dataset, const std::vector<StampedPose>& poses, double max_dt_s = 0.02);

using FrameLoader = std::function<absl::StatusOr<RgbdFrame>(int index)>;

// ExtractSiftFeatures on frame `frame`'s colour image, with an OpenCV exception (an unusable image)
// turned into an InternalError naming the frame.
absl::StatusOr<FrameFeatures> DescribeFrame(const cv::Mat& color, const PinholeCamera& camera,
                                            const SiftOptions& options, int frame);

// The front end fed one frame at a time, as frames are tracked (the pipeline's frame loop, live
// sessions): frame i comes with its SIFT features and its initial pose, which only frames 0..i's
// poses may have decided. Snapshot() gives the result over the frames so far at any time, so a
// sliding-window refinement can run while the scan goes on. RunRgbFrontEnd is this class fed by a
// loader; fed the same frames and poses, the two give the same result.
//
// Cost: AddFrame is the per-frame matching (FLANN + F/H RANSAC against match_window frames, the
// previous key frame and, for a key frame, key_frame_match_count earlier ones); Snapshot rebuilds
// the tracks and runs Algorithm 1 over every match so far (0.1 s for 200 frames of fr1/rpy).
// Not thread-safe: one thread feeds it and takes its snapshots.
class IncrementalRgbFrontEnd {
 public:
  // Bad options make status() and every later call fail.
  IncrementalRgbFrontEnd(const RgbdCalibration& calibration, const RgbFrontEndOptions& options);
  ~IncrementalRgbFrontEnd();
  IncrementalRgbFrontEnd(IncrementalRgbFrontEnd&&) noexcept;
  IncrementalRgbFrontEnd& operator=(IncrementalRgbFrontEnd&&) noexcept;

  absl::Status status() const;
  // Frame num_frames(): its depth image is read (the colour is not used), `features` are its colour
  // image's (ExtractSiftFeatures with options.sift and the calibration's colour camera; the match
  // index is built here, in frame order, so results do not depend on threads), and
  // `world_from_camera` its initial pose (colour camera, at the options.pose_time instant).
  // `extraction_seconds` is added to seconds_features.
  absl::Status AddFrame(const RgbdFrame& frame, FrameFeatures features, const Rigid3d& world_from_camera,
                        double extraction_seconds = 0.0);
  // Frame num_frames() without features (FrameSelectionOptions left it out): its times and initial
  // pose keep the re-timing's interpolation and the result's per-frame vectors whole; it is matched
  // with nothing and is never a key frame.
  absl::Status AddUndescribedFrame(double color_timestamp, double depth_timestamp, const Rigid3d& world_from_camera);
  int num_frames() const;
  const std::vector<int>& key_frames() const;  // so far, ascending
  // The result over the frames so far. key_frame_features is filled only with
  // options.keep_key_frame_features and with_key_frame_features (the descriptors are shared, not
  // copied).
  absl::StatusOr<RgbFrontEndResult> Snapshot(bool with_key_frame_features = true) const;

 private:
  struct State;
  std::unique_ptr<State> state_;
};

// Runs the front end over frames 0 .. num_frames-1. `world_from_camera[i]` is frame i's initial
// pose (colour camera); options.frame_selection picks the frames that are described (the others
// are still loaded, for their timestamps, but not described). Fails on bad options, a pose count
// that differs from num_frames, or a frame that cannot be loaded or described.
absl::StatusOr<RgbFrontEndResult> RunRgbFrontEnd(int num_frames, const FrameLoader& load_frame,
                                                 const RgbdCalibration& calibration,
                                                 const std::vector<Rigid3d>& world_from_camera,
                                                 const RgbFrontEndOptions& options = {});

}  // namespace rgbd
