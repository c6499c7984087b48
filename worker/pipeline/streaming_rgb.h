// The RGB front end and the sliding-window refinement while the frames are tracked (Tang et al.
// 2016, §3.3 and §3.4.2 "local then global"; issues 7 and 13; docs/optimization.md "Sliding window
// while frames arrive").
//
// The depth tracker hands over each frame once it is tracked (its ICP pose, Hessian and alignment).
// Two background threads then work behind it:
//  - the extraction thread loads the frame from the source a second time and extracts its SIFT
//    features (at most `extraction_lookahead` frames ahead of the matcher), for the frames that
//    the front end's frame_selection describes (by the odometry's motion);
//  - the matching thread feeds IncrementalRgbFrontEnd in frame order and, every
//    `window_every_key_frames` new key frames, takes a snapshot of the tracks and refines the last
//    `window_key_frames` key frames' frames (RefineSlidingWindow), starting from and holding the
//    frames before the window at the previous windows' result. The current estimate (the windows'
//    poses; the frames after the last window moved by its last frame's correction) is what the live
//    previews show, and what the final global solve starts from.
// Both threads run at a lower scheduling priority (nice +`niceness`) than the tracker and, while the
// tracker has frames waiting (a live session: SetTrackerBacklog), start no new work, so on a busy
// machine they fall behind rather than slow the tracking down. Results do not depend on timing: the
// windows are triggered by key-frame counts, the frames are matched in order.
#pragma once

#include <memory>
#include <vector>

#include "absl/status/statusor.h"
#include "common/dataset/dataset.h"
#include "common/geometry/rigid3.h"
#include "worker/features/front_end.h"
#include "worker/optimization/depth_refinement.h"
#include "worker/pipeline/pipeline.h"

namespace rgbd {

struct StreamingRgbOptions {
  RgbFrontEndOptions front_end;
  // The windows' refinement (RefineSlidingWindow); its window_first_frame and
  // initial_world_from_depth are set per window. A local solve: few iterations, no outlier round.
  RefinementOptions window;
  bool refine_windows = true;
  int window_key_frames = 6;           // key frames in a window (the frames from the first of them on are free)
  int window_every_key_frames = 3;     // a window after every this many new key frames
  bool icp_information_priors = true;  // the windows' ICP priors with the alignments' information
  int niceness = 10;
  // The threads start no new frame (SIFT, matching) or window while the tracker reports at least
  // this many frames waiting (SetTrackerBacklog); 0: never wait. Nice alone does not protect the
  // tracker: OpenCV runs SIFT's parallel loops on its own worker threads, at their own priority
  // (the pipeline also makes OpenCV serial during a live frame loop).
  int yield_backlog_frames = 1;
  StreamingRgbOptions();
  bool Check(std::string* why) const;
};

// Per window: what report.json "optimization.sliding_window" summarises.
struct WindowSolve {
  int last_key_frame = 0;  // the newest key frame when the window ran
  int first_free_frame = 0;
  int free_frames = 0;
  int iterations = 0;
  double median_reprojection_px_before = 0.0;
  double median_reprojection_px_after = 0.0;
  double seconds = 0.0;
  bool applied = false;  // improved the reprojection, so its poses were taken
};

struct StreamingRgbResult {
  RgbFrontEndResult front_end;            // over every frame, as RunRgbFrontEnd gives it
  std::vector<Rigid3d> world_from_depth;  // the windows' estimate per frame (the odometry's without windows)
  std::vector<WindowSolve> windows;
  double extraction_seconds = 0.0;  // load + SIFT, on the extraction thread
  double front_end_seconds = 0.0;   // matching + key frames, on the matching thread
  double window_seconds = 0.0;      // snapshots + window solves
};

class StreamingRgbSide {
 public:
  // `source` must allow LoadFrame from this object's thread while the pipeline reads it too.
  StreamingRgbSide(FrameSource& source, const RgbdCalibration& calibration, StreamingRgbOptions options);
  ~StreamingRgbSide();  // stops the threads (what was not finished is dropped)
  StreamingRgbSide(const StreamingRgbSide&) = delete;
  StreamingRgbSide& operator=(const StreamingRgbSide&) = delete;

  // Frame `pose`'s index is the number pushed so far: tracked, with its odometry pose (the depth
  // camera at its depth instant, stamped as trajectory.txt is: with the colour timestamp), its depth
  // image's timestamp, the ICP's Hessian and target_from_source (zero / identity without an
  // alignment). A frame that options.front_end.frame_selection leaves out is never loaded again.
  // Never blocks.
  void Push(const StampedPose& pose, double depth_timestamp, const Eigen::Matrix<double, 6, 6>& icp_hessian,
            const Rigid3d& icp_target_from_source);
  // Frames received but not yet tracked (a live source); see yield_backlog_frames. Never blocks.
  void SetTrackerBacklog(size_t frames);
  int frames_matched() const;  // frames fed to the front end so far. Thread-safe.
  // The trajectory `odometry` (the frames tracked so far) corrected by the windows so far: for
  // previews. Thread-safe.
  std::vector<StampedPose> Corrected(const std::vector<StampedPose>& odometry) const;
  // No more frames: waits until every pushed frame is matched (and its windows solved), calling
  // `progress(frames_done, frames_pushed)` about twice a second while it waits (a non-OK status from
  // it cancels the rest and is returned). Fails with the first error of the threads (a frame that
  // does not load or describe, a failed snapshot). Call once.
  absl::StatusOr<StreamingRgbResult> Finish(const std::function<absl::Status(int, int)>& progress);

 private:
  struct State;
  std::unique_ptr<State> state_;
};

}  // namespace rgbd
