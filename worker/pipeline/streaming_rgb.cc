#include "worker/pipeline/streaming_rgb.h"

#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <chrono>
#include <condition_variable>
#include <future>
#include <map>
#include <mutex>
#include <thread>
#include <utility>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "common/util/status_macros.h"

namespace rgbd {
namespace {

using Clock = std::chrono::steady_clock;
double Seconds(Clock::time_point since) { return std::chrono::duration<double>(Clock::now() - since).count(); }

// Lowers the calling thread's priority (Linux: nice is per thread, and threads it starts inherit it).
void LowerThreadPriority(int niceness) {
  if (niceness > 0) setpriority(PRIO_PROCESS, static_cast<id_t>(syscall(SYS_gettid)), niceness);
}

struct Extracted {
  absl::Status status;
  bool described = true;  // RgbFrontEndOptions::frame_selection chose it; else only its times are set
  RgbdFrame frame;        // timestamps and depth; the colour is released once described
  FrameFeatures features;
  double seconds = 0.0;
};

}  // namespace

StreamingRgbOptions::StreamingRgbOptions() {
  window.max_iterations = 10;
  window.outlier_rounds = 0;
  window.num_threads = 1;  // beside the matching and extraction threads: the core the matching leaves idle
}

bool StreamingRgbOptions::Check(std::string* why) const {
  if (!front_end.Check(why)) return false;
  if (!window.Check(why)) return false;
  if (window_key_frames < 2) return *why = "window_key_frames must be >= 2", false;
  if (window_every_key_frames < 1) return *why = "window_every_key_frames must be >= 1", false;
  if (niceness < 0 || niceness > 19) return *why = "niceness must be in [0, 19]", false;
  return true;
}

struct StreamingRgbSide::State {
  FrameSource& source;
  RgbdCalibration calibration;
  StreamingRgbOptions options;
  Rigid3d depth_from_color;
  IncrementalRgbFrontEnd front_end;

  mutable std::mutex mutex;
  std::condition_variable changed;
  // Guarded by mutex:
  std::vector<StampedPose> odometry;  // pushed so far
  std::vector<double> depth_times;    // parallel: each frame's depth timestamp
  std::vector<Eigen::Matrix<double, 6, 6>> hessians;
  std::vector<Rigid3d> target_from_source;
  std::map<int, Extracted> extracted;  // described, not yet matched
  int next_to_extract = 0;
  int matched = 0;                        // frames fed to the front end
  std::vector<Rigid3d> world_from_depth;  // the estimate, per matched frame
  size_t tracker_backlog = 0;             // frames waiting for the tracker (SetTrackerBacklog)
  bool no_more_frames = false;
  bool stop = false;
  bool matcher_done = false;
  absl::Status status;  // the first error of either thread
  StreamingRgbResult result;

  std::thread extraction_thread;
  std::thread matching_thread;
  std::future<void> window;  // the window being solved, on its own thread

  State(FrameSource& s, const RgbdCalibration& c, StreamingRgbOptions o)
      : source(s),
        calibration(c),
        options(std::move(o)),
        depth_from_color(c.color_from_depth.inverse()),
        front_end(c, options.front_end) {}

  // Whether new work may start (the caller holds `mutex`): not while the tracker has frames waiting,
  // unless the scan is over.
  bool MayWork() const {
    return no_more_frames || options.yield_backlog_frames <= 0 ||
           tracker_backlog < static_cast<size_t>(options.yield_backlog_frames);
  }

  void Fail(absl::Status error) {
    std::lock_guard<std::mutex> lock(mutex);
    if (status.ok()) status = std::move(error);
    stop = true;
    changed.notify_all();
  }

  void ExtractionLoop() {
    LowerThreadPriority(options.niceness);
    const int lookahead = options.front_end.extraction_lookahead;
    FrameSelector selector(options.front_end.frame_selection);  // frames are taken in order
    while (true) {
      int i = 0;
      Extracted item;
      Rigid3d world_from_color = Rigid3d::Identity();
      {
        std::unique_lock<std::mutex> lock(mutex);
        changed.wait(lock, [&] {
          return stop ||
                 (next_to_extract < static_cast<int>(odometry.size()) && next_to_extract < matched + lookahead &&
                  MayWork()) ||
                 (no_more_frames && next_to_extract >= static_cast<int>(odometry.size()));
        });
        if (stop || next_to_extract >= static_cast<int>(odometry.size())) return;
        i = next_to_extract++;
        item.frame.color_timestamp = odometry[static_cast<size_t>(i)].timestamp;
        item.frame.depth_timestamp = depth_times[static_cast<size_t>(i)];
        world_from_color = odometry[static_cast<size_t>(i)].world_from_camera * depth_from_color;
      }
      item.described = selector.Next(world_from_color, item.frame.color_timestamp);
      if (!item.described) {  // neither loaded nor described: its times are all the front end needs
        std::lock_guard<std::mutex> lock(mutex);
        extracted[i] = std::move(item);
        changed.notify_all();
        continue;
      }
      const Clock::time_point start = Clock::now();
      absl::StatusOr<RgbdFrame> frame = source.LoadFrame(static_cast<size_t>(i));
      if (frame.ok()) {
        item.frame = *std::move(frame);
        absl::StatusOr<FrameFeatures> features =
            DescribeFrame(item.frame.color, calibration.color, options.front_end.sift, i);
        if (features.ok()) {
          item.features = *std::move(features);
        } else {
          item.status = features.status();
        }
        item.frame.color.release();
      } else {
        item.status = frame.status();
      }
      item.seconds = Seconds(start);
      std::lock_guard<std::mutex> lock(mutex);
      result.extraction_seconds += item.seconds;
      extracted[i] = std::move(item);
      changed.notify_all();
    }
  }

  // Correction of the newest estimated frame (world side), identity before any.
  Rigid3d LastCorrection() const {
    if (world_from_depth.empty()) return Rigid3d::Identity();
    const size_t last = world_from_depth.size() - 1;
    return world_from_depth[last] * odometry[last].world_from_camera.inverse();
  }

  // Starts the window that ends at frame `newest_frame` (a new key frame) on its own thread, from a
  // snapshot of the tracks and the estimate so far; the matching goes on meanwhile. Windows are
  // solved one at a time, the next starting only after the last is applied, and the frames matched
  // while one solved are moved by its correction when it is applied, so the estimate does not depend
  // on how the threads interleave.
  absl::Status StartWindow(int newest_frame) {
    if (window.valid()) window.get();
    const Clock::time_point start = Clock::now();
    auto poses = std::make_shared<std::vector<StampedPose>>();
    RefinementOptions refinement = options.window;
    std::vector<Eigen::Matrix<double, 6, 6>> window_hessians;
    std::vector<Rigid3d> window_alignments;
    {
      std::lock_guard<std::mutex> lock(mutex);
      const size_t n = static_cast<size_t>(newest_frame) + 1;
      poses->assign(odometry.begin(), odometry.begin() + n);
      window_hessians.assign(hessians.begin(), hessians.begin() + n);
      window_alignments.assign(target_from_source.begin(), target_from_source.begin() + n);
      refinement.initial_world_from_depth.assign(world_from_depth.begin(), world_from_depth.begin() + n);
    }
    ASSIGN_OR_RETURN(RgbFrontEndResult snapshot, front_end.Snapshot(/*with_key_frame_features=*/false));
    if (options.icp_information_priors) {
      refinement.odometry_information = IcpPriorInformation(*poses, window_hessians, window_alignments, refinement);
    }
    const double snapshot_seconds = Seconds(start);
    window = std::async(std::launch::async, [this, newest_frame, poses, snapshot_seconds,
                                             snapshot = std::move(snapshot), refinement = std::move(refinement)] {
      LowerThreadPriority(options.niceness);
      const Clock::time_point solve_start = Clock::now();
      absl::StatusOr<TrajectoryRefinement> refined =
          RefineSlidingWindow(snapshot, *poses, calibration, options.window_key_frames, refinement);
      WindowSolve solve;
      solve.last_key_frame = newest_frame;
      if (refined.ok()) {
        const RefinementSummary& summary = refined->summary;
        solve.first_free_frame = summary.num_frames - summary.num_free_frames;
        solve.free_frames = summary.num_free_frames;
        solve.iterations = summary.num_iterations;
        solve.median_reprojection_px_before = summary.median_reprojection_px_before;
        solve.median_reprojection_px_after = summary.median_reprojection_px_after;
        // Taken only when it fits the features better (as the pipeline keeps the final solve).
        solve.applied = summary.median_reprojection_px_after < summary.median_reprojection_px_before;
      }
      solve.seconds = snapshot_seconds + Seconds(solve_start);
      std::lock_guard<std::mutex> lock(mutex);
      if (solve.applied) {
        const size_t newest = static_cast<size_t>(newest_frame);
        for (size_t f = static_cast<size_t>(solve.first_free_frame); f <= newest; ++f) {
          world_from_depth[f] = refined->world_from_depth[f].world_from_camera;
        }
        const Rigid3d correction = world_from_depth[newest] * odometry[newest].world_from_camera.inverse();
        for (size_t f = newest + 1; f < world_from_depth.size(); ++f) {
          world_from_depth[f] = correction * odometry[f].world_from_camera;
        }
      }
      result.windows.push_back(solve);
      result.window_seconds += solve.seconds;
    });
    return absl::OkStatus();
  }

  void MatchingLoop() {
    LowerThreadPriority(options.niceness);
    int windowed_key_frames = 1;  // key frames when the last window ran (the first key frame is frame 0)
    for (int i = 0;; ++i) {
      Extracted item;
      StampedPose pose;
      {
        std::unique_lock<std::mutex> lock(mutex);
        changed.wait(lock, [&] {
          return stop || (extracted.count(i) > 0 && MayWork()) ||
                 (no_more_frames && i >= static_cast<int>(odometry.size()));
        });
        if (stop) return;
        if (extracted.count(i) == 0) {  // every frame is matched
          lock.unlock();
          if (window.valid()) window.get();
          lock.lock();
          matcher_done = true;
          changed.notify_all();
          return;
        }
        item = std::move(extracted[i]);
        extracted.erase(i);
        pose = odometry[static_cast<size_t>(i)];
      }
      if (!item.status.ok()) return Fail(item.status);
      const Clock::time_point start = Clock::now();
      const size_t key_frames_before = front_end.key_frames().size();
      const Rigid3d world_from_color = pose.world_from_camera * depth_from_color;
      absl::Status added =
          item.described
              ? front_end.AddFrame(item.frame, std::move(item.features), world_from_color, item.seconds)
              : front_end.AddUndescribedFrame(item.frame.color_timestamp, item.frame.depth_timestamp, world_from_color);
      if (!added.ok()) return Fail(added);
      {
        std::lock_guard<std::mutex> lock(mutex);
        world_from_depth.push_back(LastCorrection() * pose.world_from_camera);
        matched = i + 1;
        result.front_end_seconds += Seconds(start);
        changed.notify_all();
      }
      const int key_frames = static_cast<int>(front_end.key_frames().size());
      if (options.refine_windows && static_cast<size_t>(key_frames) > key_frames_before &&
          key_frames - windowed_key_frames >= options.window_every_key_frames) {
        windowed_key_frames = key_frames;
        absl::Status started = StartWindow(i);
        if (!started.ok()) return Fail(started);
      }
    }
  }
};

StreamingRgbSide::StreamingRgbSide(FrameSource& source, const RgbdCalibration& calibration, StreamingRgbOptions options)
    : state_(std::make_unique<State>(source, calibration, std::move(options))) {
  State& s = *state_;
  std::string why;
  if (!s.options.Check(&why)) {
    s.status = absl::InvalidArgumentError(absl::StrCat("streaming RGB side: ", why));
    s.stop = true;  // no threads: Finish returns the status
    return;
  }
  s.extraction_thread = std::thread([&s] { s.ExtractionLoop(); });
  s.matching_thread = std::thread([&s] { s.MatchingLoop(); });
}

StreamingRgbSide::~StreamingRgbSide() {
  State& s = *state_;
  {
    std::lock_guard<std::mutex> lock(s.mutex);
    s.stop = true;
  }
  s.changed.notify_all();
  if (s.extraction_thread.joinable()) s.extraction_thread.join();
  if (s.matching_thread.joinable()) s.matching_thread.join();
}

void StreamingRgbSide::Push(const StampedPose& pose, double depth_timestamp,
                            const Eigen::Matrix<double, 6, 6>& icp_hessian, const Rigid3d& icp_target_from_source) {
  State& s = *state_;
  std::lock_guard<std::mutex> lock(s.mutex);
  s.odometry.push_back(pose);
  s.depth_times.push_back(depth_timestamp);
  s.hessians.push_back(icp_hessian);
  s.target_from_source.push_back(icp_target_from_source);
  s.changed.notify_all();
}

void StreamingRgbSide::SetTrackerBacklog(size_t frames) {
  State& s = *state_;
  std::lock_guard<std::mutex> lock(s.mutex);
  s.tracker_backlog = frames;
  s.changed.notify_all();
}

int StreamingRgbSide::frames_matched() const {
  const State& s = *state_;
  std::lock_guard<std::mutex> lock(s.mutex);
  return s.matched;
}

std::vector<StampedPose> StreamingRgbSide::Corrected(const std::vector<StampedPose>& odometry) const {
  const State& s = *state_;
  std::lock_guard<std::mutex> lock(s.mutex);
  std::vector<StampedPose> out = odometry;
  const Rigid3d correction = s.LastCorrection();
  for (size_t i = 0; i < out.size(); ++i) {
    out[i].world_from_camera =
        i < s.world_from_depth.size() ? s.world_from_depth[i] : correction * odometry[i].world_from_camera;
  }
  return out;
}

absl::StatusOr<StreamingRgbResult> StreamingRgbSide::Finish(const std::function<absl::Status(int, int)>& progress) {
  State& s = *state_;
  {
    std::unique_lock<std::mutex> lock(s.mutex);
    s.no_more_frames = true;
    s.changed.notify_all();
    while (!s.matcher_done && !s.stop) {
      s.changed.wait_for(lock, std::chrono::milliseconds(500));
      if (s.matcher_done || s.stop || !progress) continue;
      const int done = s.matched, total = static_cast<int>(s.odometry.size());
      lock.unlock();
      absl::Status reported = progress(done, total);
      lock.lock();
      if (!reported.ok()) {
        if (s.status.ok()) s.status = reported;
        s.stop = true;
        s.changed.notify_all();
      }
    }
  }
  if (s.extraction_thread.joinable()) s.extraction_thread.join();
  if (s.matching_thread.joinable()) s.matching_thread.join();
  RETURN_IF_ERROR(s.status);
  ASSIGN_OR_RETURN(s.result.front_end, s.front_end.Snapshot());
  s.result.world_from_depth = s.world_from_depth;
  return std::move(s.result);
}

}  // namespace rgbd
