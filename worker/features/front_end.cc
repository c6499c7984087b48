#include "worker/features/front_end.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <map>
#include <mutex>
#include <optional>
#include <thread>
#include <unordered_map>
#include <utility>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "common/dataset/associate.h"
#include "common/util/status_macros.h"
#include "worker/depth/depth_registration.h"

namespace rgbd {

bool FrameSelectionOptions::Check(std::string* why) const {
  if (!(min_rotation_deg >= 0.0) || !(min_translation_m >= 0.0) || !(max_interval_s >= 0.0)) {
    return *why = "frame selection thresholds must be >= 0", false;
  }
  return true;
}

bool FrameSelector::Next(const Rigid3d& world_from_camera, double timestamp) {
  bool describe = !any_ || options_.DescribesEveryFrame();
  if (!describe) {
    const Rigid3d motion = last_pose_.inverse() * world_from_camera;
    describe = (options_.min_rotation_deg > 0.0 && RotationAngleDeg(motion) >= options_.min_rotation_deg) ||
               (options_.min_translation_m > 0.0 && motion.translation().norm() >= options_.min_translation_m) ||
               (options_.max_interval_s > 0.0 && timestamp - last_time_ >= options_.max_interval_s - 1e-6);
  }
  if (describe) {
    any_ = true;
    last_pose_ = world_from_camera;
    last_time_ = timestamp;
  }
  return describe;
}

bool RgbFrontEndOptions::Check(std::string* why) const {
  if (!frame_selection.Check(why)) return false;
  if (!sift.Check(why) || !match.Check(why) || !guided.Check(why) || !verification.Check(why) ||
      !rejection.Check(why) || !key_frames.Check(why)) {
    return false;
  }
  if (match_window < 1) return *why = "match_window must be >= 1", false;
  if (extraction_threads < 1) return *why = "extraction_threads must be >= 1", false;
  if (extraction_lookahead < 1) return *why = "extraction_lookahead must be >= 1", false;
  if (key_frame_match_count < 0) return *why = "key_frame_match_count must be >= 0", false;
  if (!(key_frame_match_max_angle_deg > 0.0 && key_frame_match_max_angle_deg <= 180.0)) {
    return *why = "key_frame_match_max_angle_deg must be in (0, 180]", false;
  }
  return true;
}

namespace {

// Tracks with >= min_views observations in key frames: restricted to those observations, or whole.
std::vector<Track> TracksInKeyFrames(const RgbFrontEndResult& result, int min_views, bool restrict) {
  std::vector<char> is_key;
  for (int k : result.key_frames) {
    if (k >= static_cast<int>(is_key.size())) is_key.resize(k + 1, 0);
    is_key[k] = 1;
  }
  std::vector<Track> out;
  for (const Track& track : result.tracks) {
    Track restricted = track;
    restricted.observations.clear();
    for (const TrackObservation& o : track.observations) {
      if (o.frame < static_cast<int>(is_key.size()) && is_key[o.frame]) restricted.observations.push_back(o);
    }
    if (static_cast<int>(restricted.observations.size()) < min_views) continue;
    out.push_back(restrict ? std::move(restricted) : track);
  }
  return out;
}

}  // namespace

std::vector<Track> RgbFrontEndResult::KeyFrameTracks(int min_views) const {
  return TracksInKeyFrames(*this, min_views, true);
}

std::vector<Track> RgbFrontEndResult::TracksSeenInKeyFrames(int min_views) const {
  return TracksInKeyFrames(*this, min_views, false);
}

std::string RgbFrontEndResult::BriefReport() const {
  int64_t features = 0;
  for (const RgbFrameStats& f : frames) features += f.num_features;
  return absl::StrCat(
      "frames=", frames.size(), " described=", described_frames, " key_frames=", key_frames.size(),
      " features/frame=", described_frames == 0 ? 0 : features / described_frames, " pairs=", matched_pairs,
      " key_frame_pairs=", key_frame_pairs, " key_frame_pair_matches=", key_frame_pair_matches,
      " matches_in=", rejection.matches_in, " rejected_ransac=", rejection.rejected_ransac,
      " rejected_depth_aided=", rejection.rejected_depth_aided, " tracks_in=", false_match_stats.tracks_in,
      " tracks_kept=", false_match_stats.tracks_kept, " tracks_without_depth=", false_match_stats.tracks_without_depth,
      " conflicting=", track_stats.num_conflicting_tracks,
      absl::StrFormat(" seconds: sift=%.1f matching=%.1f rejection=%.1f total=%.1f", seconds_features, seconds_matching,
                      seconds_rejection, seconds_total));
}

absl::StatusOr<FrameFeatures> DescribeFrame(const cv::Mat& color, const PinholeCamera& camera,
                                            const SiftOptions& options, int frame) {
  try {
    return ExtractSiftFeatures(color, camera, options);
  } catch (const std::exception& e) {  // cv::Exception from OpenCV on an unusable image
    return absl::InternalError(absl::StrCat("SIFT on frame ", frame, ": ", e.what()));
  }
}

namespace {

using Clock = std::chrono::steady_clock;
double Seconds(Clock::time_point since) { return std::chrono::duration<double>(Clock::now() - since).count(); }

// Loads frames and extracts their SIFT features on `threads` threads, ahead
// of a consumer that takes them in frame order, at most `lookahead` frames ahead of it. SIFT is
// most of the front end's time and independent per frame; the matching that follows depends on
// the frames before, so it stays on the caller's thread. Calls to `load` are serialised.
class AheadExtractor {
 public:
  // options.frame_selection decides, from world_from_camera and the loaded frames' colour
  // timestamps, in frame order, which frames are described; the others are loaded (the caller
  // needs their timestamps) but not described.
  AheadExtractor(int num_frames, const FrameLoader& load, const PinholeCamera& camera,
                 const RgbFrontEndOptions& options, const std::vector<Rigid3d>& world_from_camera)
      : num_frames_(num_frames),
        world_from_camera_(world_from_camera),
        selector_(options.frame_selection),
        lookahead_(options.extraction_lookahead),
        load_(load),
        camera_(camera),
        options_(options),
        slots_(static_cast<size_t>(num_frames)) {
    for (int t = 0; t < std::min(options.extraction_threads, std::max(num_frames, 1)); ++t) {
      threads_.emplace_back([this] { Run(); });
    }
  }
  ~AheadExtractor() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stop_ = true;
    }
    changed_.notify_all();
    for (std::thread& thread : threads_) thread.join();
  }
  AheadExtractor(const AheadExtractor&) = delete;
  AheadExtractor& operator=(const AheadExtractor&) = delete;

  // Frame i (the next in order) with its features (none when it is not described); blocks until
  // they are ready.
  absl::Status Take(int i, RgbdFrame* frame, FrameFeatures* features, bool* described, double* seconds) {
    Slot slot;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      changed_.wait(lock, [&] { return slots_[static_cast<size_t>(i)].has_value(); });
      slot = std::move(*slots_[static_cast<size_t>(i)]);
      slots_[static_cast<size_t>(i)].reset();
      taken_ = i + 1;
    }
    changed_.notify_all();
    RETURN_IF_ERROR(slot.status);
    *frame = std::move(slot.frame);
    *features = std::move(slot.features);
    *described = slot.described;
    *seconds = slot.seconds;
    return absl::OkStatus();
  }

 private:
  struct Slot {
    absl::Status status;
    RgbdFrame frame;
    FrameFeatures features;
    bool described = false;
    double seconds = 0.0;
  };

  void Run() {
    while (true) {
      int i = 0;
      Slot slot;
      {
        // Frames are taken and loaded under load_mutex_, so they are loaded, and selected, in order.
        std::lock_guard<std::mutex> load_lock(load_mutex_);
        {
          std::unique_lock<std::mutex> lock(mutex_);
          changed_.wait(lock, [&] { return stop_ || next_ >= num_frames_ || next_ < taken_ + lookahead_; });
          if (stop_ || next_ >= num_frames_) return;
          i = next_++;
        }
        absl::StatusOr<RgbdFrame> frame = load_(i);
        if (frame.ok()) {
          slot.frame = *std::move(frame);
          slot.described = selector_.Next(world_from_camera_[static_cast<size_t>(i)], slot.frame.color_timestamp);
        } else {
          slot.status = frame.status();
        }
      }
      if (slot.status.ok() && slot.described) {
        const Clock::time_point t = Clock::now();
        absl::StatusOr<FrameFeatures> features = DescribeFrame(slot.frame.color, camera_, options_.sift, i);
        if (features.ok()) {
          slot.features = *std::move(features);
        } else {
          slot.status = features.status();
        }
        slot.seconds = Seconds(t);
      }
      {
        std::lock_guard<std::mutex> lock(mutex_);
        slots_[static_cast<size_t>(i)] = std::move(slot);
      }
      changed_.notify_all();
    }
  }

  const int num_frames_;
  const std::vector<Rigid3d>& world_from_camera_;
  FrameSelector selector_;  // guarded by load_mutex_
  const int lookahead_;
  const FrameLoader& load_;
  const PinholeCamera camera_;
  const RgbFrontEndOptions& options_;
  std::mutex load_mutex_;
  std::mutex mutex_;
  std::condition_variable changed_;
  std::vector<std::optional<Slot>> slots_;
  int next_ = 0;   // the next frame to extract
  int taken_ = 0;  // frames the consumer has taken
  bool stop_ = false;
  std::vector<std::thread> threads_;
};

// What is kept of a frame once it has been described.
struct FrameData {
  FrameFeatures features;       // descriptors released when no longer needed
  std::vector<char> has_point;  // per key point: valid depth within range
  std::vector<Eigen::Vector3d> point_in_camera;
};

uint64_t ObservationKey(int frame, int keypoint) {
  return (static_cast<uint64_t>(static_cast<uint32_t>(frame)) << 32) | static_cast<uint32_t>(keypoint);
}

struct PairMatch {
  int frame_a, keypoint_a, frame_b, keypoint_b;
};

}  // namespace

Rigid3d PoseAtTime(const std::vector<double>& times, const std::vector<Rigid3d>& poses, int count, double t) {
  if (count <= 1) return poses[0];
  int j = 0;
  while (j + 2 < count && times[j + 1] < t) ++j;
  const double span = times[j + 1] - times[j];
  if (!(span > 0.0)) return poses[t < times[j + 1] ? j : j + 1];
  const double w = std::clamp((t - times[j]) / span, -1.0, 2.0);
  const Eigen::Quaterniond a(poses[j].rotation()), b(poses[j + 1].rotation());
  Rigid3d out = Rigid3d::Identity();
  out.linear() = a.slerp(w, b).normalized().toRotationMatrix();
  out.translation() = (1.0 - w) * poses[j].translation() + w * poses[j + 1].translation();
  return out;
}

FramePoses PosesAtColorTimes(const Dataset& dataset, const std::vector<StampedPose>& poses, double max_dt_s) {
  std::vector<double> frame_times, pose_times;
  std::vector<Rigid3d> pose_values;
  for (const FrameRecord& r : dataset.records()) frame_times.push_back(r.color_timestamp);
  for (const StampedPose& p : poses) {
    pose_times.push_back(p.timestamp);
    pose_values.push_back(p.world_from_camera);
  }
  FramePoses out;
  for (const TimestampMatch& m : AssociateTimestamps(frame_times, pose_times, max_dt_s)) {
    out.frame_of.push_back(m.first);
    // The segment around the colour time (PoseAtTime searches from its start).
    const size_t first = m.second > 0 ? m.second - 1 : 0;
    const size_t count = std::min<size_t>(3, poses.size() - first);
    const std::vector<double> times(pose_times.begin() + first, pose_times.begin() + first + count);
    const std::vector<Rigid3d> values(pose_values.begin() + first, pose_values.begin() + first + count);
    out.world_from_camera.push_back(PoseAtTime(times, values, static_cast<int>(count), frame_times[m.first]));
  }
  return out;
}

struct IncrementalRgbFrontEnd::State {
  RgbdCalibration calibration;
  RgbFrontEndOptions options;
  absl::Status status;
  bool use_depth = false;
  // A two-camera rig's depth is looked up after mapping it into the colour camera (each frame's map
  // reuses depth_in_color's buffer); a registered sensor's depth is read at the colour pixel.
  std::optional<DepthToColorMapper> depth_to_color;
  cv::Mat depth_in_color;
  RgbFrontEndResult result;  // the counts, frame stats and key frames so far (no tracks)
  std::vector<FrameData> data;
  std::vector<Rigid3d> world_from_camera;  // the initial poses so far
  // Re-timing (options.pose_time): the instants of the input poses and of each frame's images.
  std::vector<double> pose_times, color_times, depth_times;
  bool distinct_times = false;
  TrackBuilder track_builder;
  std::vector<PairMatch> verified;
  int previous_key = -1;
  std::vector<int> described;  // the described frames so far, ascending
  double seconds = 0.0;        // spent in AddFrame and Snapshot

  // The frame's times and pose, and its (empty) place in the per-frame vectors.
  void Record(double color_timestamp, double depth_timestamp, const Rigid3d& pose) {
    data.emplace_back();
    world_from_camera.push_back(pose);
    result.frames.emplace_back();
    color_times.push_back(color_timestamp);
    depth_times.push_back(depth_timestamp);
    pose_times.push_back(options.pose_time == InitialPoseTime::kDepthTimestamp ? depth_timestamp : color_timestamp);
    distinct_times |= color_timestamp != depth_timestamp;
  }

  int MatchPair(int a, int b) {
    const Clock::time_point t = Clock::now();
    const std::vector<FeatureMatch> matches =
        options.guided_matching
            ? MatchFeaturesGuided(data[a].features, data[b].features, {&data[a].has_point, &data[a].point_in_camera},
                                  {&data[b].has_point, &data[b].point_in_camera},
                                  world_from_camera[b].inverse() * world_from_camera[a], result.camera, options.match,
                                  options.guided)
            : MatchFeatures(data[a].features, data[b].features, options.match);
    const VerificationResult verification =
        VerifyMatches(data[a].features, data[b].features, matches, options.verification);
    ++result.matched_pairs;
    if (verification.model == TwoViewModel::kNone) ++result.pairs_without_model;
    result.rejection.matches_in += verification.num_input;
    result.rejection.rejected_ransac += verification.num_rejected();
    track_builder.AddMatches(a, b, verification.inliers);
    for (const FeatureMatch& m : verification.inliers) verified.push_back({a, m.index_a, b, m.index_b});
    result.seconds_matching += Seconds(t);
    return static_cast<int>(verification.inliers.size());
  }
};

IncrementalRgbFrontEnd::IncrementalRgbFrontEnd(const RgbdCalibration& calibration, const RgbFrontEndOptions& options)
    : state_(std::make_unique<State>()) {
  State& s = *state_;
  s.calibration = calibration;
  s.options = options;
  std::string why;
  if (!options.Check(&why)) s.status = absl::InvalidArgumentError(why);
  s.use_depth = calibration.depth_units_per_metre > 0;
  if (s.use_depth && !calibration.depth_registered_to_color) s.depth_to_color.emplace(calibration);
  s.result.camera = calibration.color.WithoutDistortion();
}

IncrementalRgbFrontEnd::~IncrementalRgbFrontEnd() = default;
IncrementalRgbFrontEnd::IncrementalRgbFrontEnd(IncrementalRgbFrontEnd&&) noexcept = default;
IncrementalRgbFrontEnd& IncrementalRgbFrontEnd::operator=(IncrementalRgbFrontEnd&&) noexcept = default;

absl::Status IncrementalRgbFrontEnd::status() const { return state_->status; }
int IncrementalRgbFrontEnd::num_frames() const { return static_cast<int>(state_->data.size()); }
const std::vector<int>& IncrementalRgbFrontEnd::key_frames() const { return state_->result.key_frames; }

absl::Status IncrementalRgbFrontEnd::AddFrame(const RgbdFrame& frame, FrameFeatures features,
                                              const Rigid3d& world_from_camera, double extraction_seconds) {
  State& s = *state_;
  RETURN_IF_ERROR(s.status);
  const RgbFrontEndOptions& options = s.options;
  const RgbdCalibration& calibration = s.calibration;
  RgbFrontEndResult& result = s.result;
  const Clock::time_point frame_start = Clock::now();
  const int i = num_frames();
  s.Record(frame.color_timestamp, frame.depth_timestamp, world_from_camera);
  s.data[i].features = std::move(features);
  // The described frames this one is matched with in sequence (the last match_window before it).
  const std::vector<int> window(s.described.end() - std::min<ptrdiff_t>(options.match_window, s.described.size()),
                                s.described.end());
  s.described.push_back(i);
  ++result.described_frames;
  const auto in_window = [&window](int k) { return std::find(window.begin(), window.end(), k) != window.end(); };
  // The FLANN index (seeded per index: BuildMatchIndex) is built on the matching thread.
  const Clock::time_point index_start = Clock::now();
  if (!options.guided_matching) BuildMatchIndex(&s.data[i].features, options.match);
  result.seconds_features += extraction_seconds + Seconds(index_start);
  FrameData& current = s.data[i];
  const int n = current.features.size();
  current.has_point.assign(n, 0);
  current.point_in_camera.assign(n, Eigen::Vector3d::Zero());
  const std::vector<double>& pose_times = s.pose_times;
  // The depth image was taken while the camera was turned by depth_from_color_time against the
  // colour image (from the poses so far: the last segment is extended when the other instant is
  // still ahead); a key point's ray is turned by it to find its depth pixel.
  Eigen::Matrix3d depth_from_color_time = Eigen::Matrix3d::Identity();
  const bool retime_here = options.retime_poses && frame.color_timestamp != frame.depth_timestamp && i > 0 &&
                           pose_times[i] > pose_times[i - 1];
  if (retime_here) {
    const Rigid3d at_color = PoseAtTime(pose_times, s.world_from_camera, i + 1, frame.color_timestamp);
    const Rigid3d at_depth = PoseAtTime(pose_times, s.world_from_camera, i + 1, frame.depth_timestamp);
    depth_from_color_time = at_depth.rotation().transpose() * at_color.rotation();
  }
  if (s.use_depth && !frame.depth.empty() && frame.depth.type() == CV_16UC1) {
    // The depth in the colour camera's raw pixels, metres (a registered sensor's own image, or the
    // two-camera rig's depth mapped through color_from_depth: depth_registration.h).
    if (s.depth_to_color) s.depth_to_color->Map(frame.depth, 0.0, options.rejection.max_depth_m, &s.depth_in_color);
    const cv::Mat& depth_image = s.depth_to_color ? s.depth_in_color : frame.depth;
    for (int k = 0; k < n; ++k) {
      Eigen::Vector2d raw = current.features.raw_pixels[k];
      if (retime_here) {
        const Eigen::Vector2d& ideal = current.features.undistorted_pixels[k];
        const Eigen::Vector3d ray((ideal.x() - result.camera.cx) / result.camera.fx,
                                  (ideal.y() - result.camera.cy) / result.camera.fy, 1.0);
        const Eigen::Vector3d turned = depth_from_color_time * ray;
        if (!(turned.z() > 0)) continue;
        raw = calibration.color.Project(turned);
      }
      const int u = static_cast<int>(std::lround(raw.x())), v = static_cast<int>(std::lround(raw.y()));
      if (u < 0 || v < 0 || u >= depth_image.cols || v >= depth_image.rows) continue;
      const double z = s.depth_to_color ? static_cast<double>(depth_image.at<float>(v, u))
                                        : depth_image.at<uint16_t>(v, u) / calibration.depth_units_per_metre;
      if (!(z > 0) || z > options.rejection.max_depth_m) continue;  // no depth / out of range
      current.has_point[k] = 1;
      // eq. 9, in the camera at the depth image's time (the same as the colour time without re-timing)
      current.point_in_camera[k] = calibration.color.Unproject(raw, z);
    }
  }

  RgbFrameStats& stats = result.frames[i];
  stats.num_features = n;
  int& previous_key = s.previous_key;
  int matches_with_previous_key = 0;
  for (auto it = window.rbegin(); it != window.rend(); ++it) {
    const int verified_count = s.MatchPair(*it, i);
    if (it == window.rbegin()) stats.num_matches_previous = verified_count;
    if (*it == previous_key) matches_with_previous_key = verified_count;
  }
  if (previous_key >= 0 && !in_window(previous_key)) {
    matches_with_previous_key = s.MatchPair(previous_key, i);
  }
  // Eq. 8.
  if (previous_key < 0) {
    stats.is_key_frame = true;
  } else {
    const KeyFrameDecision decision = DecideKeyFrame(s.world_from_camera[previous_key], s.world_from_camera[i], n,
                                                     matches_with_previous_key, options.key_frames);
    stats.is_key_frame = decision.is_key_frame;
    stats.baseline_m = decision.baseline_m;
    stats.correspondence_ratio = decision.correspondence_ratio;
  }
  const int old_key = previous_key;
  if (stats.is_key_frame) {
    if (options.key_frame_match_count > 0 && previous_key >= 0) {
      // Earlier key frames looking the same way (initial poses), closest direction first; the
      // previous key frame and the sequential window are matched already.
      const Eigen::Vector3d axis = s.world_from_camera[i].rotation() * Eigen::Vector3d::UnitZ();
      std::vector<std::pair<double, int>> candidates;
      for (int k : result.key_frames) {
        if (k == previous_key || in_window(k)) continue;
        const Eigen::Vector3d other = s.world_from_camera[k].rotation() * Eigen::Vector3d::UnitZ();
        const double angle = std::acos(std::clamp(axis.dot(other), -1.0, 1.0)) * 180.0 / M_PI;
        if (angle <= options.key_frame_match_max_angle_deg) candidates.push_back({angle, k});
      }
      std::sort(candidates.begin(), candidates.end());
      if (static_cast<int>(candidates.size()) > options.key_frame_match_count) {
        candidates.resize(options.key_frame_match_count);
      }
      for (const auto& [angle, k] : candidates) {
        ++result.key_frame_pairs;
        result.key_frame_pair_matches += s.MatchPair(k, i);
      }
    }
    result.key_frames.push_back(i);
    previous_key = i;
  }
  // Release descriptors no longer needed: the frame leaving the window (unless it is a key frame
  // still to be matched) and the key frame that was just replaced (unless it is still in the
  // window or key frames keep theirs).
  const bool keep_key_descriptors = options.key_frame_match_count > 0 || options.keep_key_frame_features;
  const int leaving = static_cast<int>(window.size()) == options.match_window ? window.front() : -1;
  if (leaving >= 0 && leaving != previous_key && !(keep_key_descriptors && result.frames[leaving].is_key_frame)) {
    s.data[leaving].features.ReleaseDescriptors();
  }
  if (old_key >= 0 && old_key != previous_key && old_key <= leaving && !keep_key_descriptors) {
    s.data[old_key].features.ReleaseDescriptors();
  }
  stats.seconds = Seconds(frame_start);
  s.seconds += stats.seconds;
  return absl::OkStatus();
}

absl::Status IncrementalRgbFrontEnd::AddUndescribedFrame(double color_timestamp, double depth_timestamp,
                                                         const Rigid3d& world_from_camera) {
  State& s = *state_;
  RETURN_IF_ERROR(s.status);
  if (s.described.empty()) return absl::FailedPreconditionError("RGB front end: frame 0 must be described");
  s.Record(color_timestamp, depth_timestamp, world_from_camera);
  s.result.frames.back().described = false;
  return absl::OkStatus();
}

absl::StatusOr<RgbFrontEndResult> IncrementalRgbFrontEnd::Snapshot(bool with_key_frame_features) const {
  const State& s = *state_;
  RETURN_IF_ERROR(s.status);
  const Clock::time_point start = Clock::now();
  const int num_frames = this->num_frames();
  RgbFrontEndResult result = s.result;
  if (s.options.keep_key_frame_features && with_key_frame_features) {
    for (int k : result.key_frames) {
      KeyFrameFeatures key_frame;
      key_frame.frame = k;
      key_frame.features = s.data[k].features;  // shares the descriptors
      key_frame.points_in_camera = s.data[k].point_in_camera;
      key_frame.has_point.assign(s.data[k].has_point.begin(), s.data[k].has_point.end());
      result.key_frame_features.push_back(std::move(key_frame));
    }
  }

  // The poses at the colour times (the tracks' pixels) and at the depth times (eq. 10).
  bool increasing = num_frames > 1;
  for (int i = 1; i < num_frames; ++i) increasing &= s.pose_times[i] > s.pose_times[i - 1];
  result.poses_retimed = s.options.retime_poses && s.distinct_times && increasing;
  result.world_from_camera = s.world_from_camera;
  std::vector<Rigid3d> world_from_depth_time = s.world_from_camera;
  if (result.poses_retimed) {
    for (int i = 0; i < num_frames; ++i) {
      result.world_from_camera[i] = PoseAtTime(s.pose_times, s.world_from_camera, num_frames, s.color_times[i]);
      world_from_depth_time[i] = PoseAtTime(s.pose_times, s.world_from_camera, num_frames, s.depth_times[i]);
    }
  }

  // Tracks with their depth points, then Algorithm 1.
  const Clock::time_point t = Clock::now();
  const std::vector<std::vector<TrackElement>> elements = s.track_builder.Build(&result.track_stats);
  std::vector<Track> tracks(elements.size());
  for (size_t i = 0; i < elements.size(); ++i) {
    tracks[i].observations.reserve(elements[i].size());
    for (const TrackElement& e : elements[i]) {
      TrackObservation o;
      o.frame = e.frame;
      o.keypoint = e.keypoint;
      o.pixel = s.data[e.frame].features.undistorted_pixels[e.keypoint];
      if (s.data[e.frame].has_point[e.keypoint]) {
        o.has_point = true;
        o.point_in_world = world_from_depth_time[e.frame] * s.data[e.frame].point_in_camera[e.keypoint];  // eq. 10
      }
      tracks[i].observations.push_back(o);
    }
  }
  ASSIGN_OR_RETURN(FalseMatchResult rejection,
                   RejectFalseMatches(tracks, result.camera, result.world_from_camera, s.options.rejection));
  result.false_match_stats = rejection.stats;
  result.tracks = std::move(rejection.tracks);

  // A verified match survives when both its observations are kept in one track.
  std::unordered_map<uint64_t, int> kept_track_of;
  for (size_t i = 0; i < result.tracks.size(); ++i) {
    for (const TrackObservation& o : result.tracks[i].observations) {
      kept_track_of[ObservationKey(o.frame, o.keypoint)] = static_cast<int>(i);
    }
  }
  for (const PairMatch& m : s.verified) {
    const auto a = kept_track_of.find(ObservationKey(m.frame_a, m.keypoint_a));
    const auto b = kept_track_of.find(ObservationKey(m.frame_b, m.keypoint_b));
    if (a == kept_track_of.end() || b == kept_track_of.end() || a->second != b->second) {
      ++result.rejection.rejected_depth_aided;
    }
  }
  result.seconds_rejection = Seconds(t);
  result.seconds_total = s.seconds + Seconds(start);
  return result;
}

absl::StatusOr<RgbFrontEndResult> RunRgbFrontEnd(int num_frames, const FrameLoader& load_frame,
                                                 const RgbdCalibration& calibration,
                                                 const std::vector<Rigid3d>& world_from_camera,
                                                 const RgbFrontEndOptions& options) {
  std::string why;
  if (!options.Check(&why)) return absl::InvalidArgumentError(why);
  if (num_frames < 0 || static_cast<int>(world_from_camera.size()) != num_frames) {
    return absl::InvalidArgumentError(
        absl::StrCat("RGB front end: ", num_frames, " frames but ", world_from_camera.size(), " poses"));
  }
  const Clock::time_point start = Clock::now();
  IncrementalRgbFrontEnd front_end(calibration, options);
  AheadExtractor extractor(num_frames, load_frame, calibration.color, options, world_from_camera);
  for (int i = 0; i < num_frames; ++i) {
    RgbdFrame frame;
    FrameFeatures features;
    bool described = false;
    double extraction_seconds = 0.0;
    RETURN_IF_ERROR(extractor.Take(i, &frame, &features, &described, &extraction_seconds));
    if (!described) {
      RETURN_IF_ERROR(
          front_end.AddUndescribedFrame(frame.color_timestamp, frame.depth_timestamp, world_from_camera[i]));
      continue;
    }
    RETURN_IF_ERROR(front_end.AddFrame(frame, std::move(features), world_from_camera[i], extraction_seconds));
  }
  ASSIGN_OR_RETURN(RgbFrontEndResult result, front_end.Snapshot());
  result.seconds_total = Seconds(start);
  return result;
}

}  // namespace rgbd
