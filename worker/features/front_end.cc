#include "worker/features/front_end.h"

#include <chrono>
#include <cmath>
#include <map>
#include <unordered_map>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "common/util/status_macros.h"

namespace rgbd {

bool RgbFrontEndOptions::Check(std::string* why) const {
  if (!sift.Check(why) || !match.Check(why) || !verification.Check(why) || !rejection.Check(why) ||
      !key_frames.Check(why)) {
    return false;
  }
  if (match_window < 1) return *why = "match_window must be >= 1", false;
  return true;
}

std::vector<Track> RgbFrontEndResult::KeyFrameTracks(int min_views) const {
  std::vector<char> is_key;
  for (int k : key_frames) {
    if (k >= static_cast<int>(is_key.size())) is_key.resize(k + 1, 0);
    is_key[k] = 1;
  }
  std::vector<Track> out;
  for (const Track& track : tracks) {
    Track restricted = track;
    restricted.observations.clear();
    for (const TrackObservation& o : track.observations) {
      if (o.frame < static_cast<int>(is_key.size()) && is_key[o.frame]) restricted.observations.push_back(o);
    }
    if (static_cast<int>(restricted.observations.size()) >= min_views) out.push_back(std::move(restricted));
  }
  return out;
}

std::string RgbFrontEndResult::BriefReport() const {
  int64_t features = 0;
  for (const RgbFrameStats& f : frames) features += f.num_features;
  return absl::StrCat("frames=", frames.size(), " key_frames=", key_frames.size(), " features/frame=",
                      frames.empty() ? 0 : features / static_cast<int64_t>(frames.size()),
                      " pairs=", matched_pairs, " matches_in=", rejection.matches_in,
                      " rejected_ransac=", rejection.rejected_ransac,
                      " rejected_depth_aided=", rejection.rejected_depth_aided,
                      " tracks_in=", false_match_stats.tracks_in, " tracks_kept=", false_match_stats.tracks_kept,
                      " tracks_without_depth=", false_match_stats.tracks_without_depth,
                      " conflicting=", track_stats.num_conflicting_tracks);
}

namespace {

using Clock = std::chrono::steady_clock;
double Seconds(Clock::time_point since) {
  return std::chrono::duration<double>(Clock::now() - since).count();
}

// What is kept of a frame once it has been described.
struct FrameData {
  FrameFeatures features;                    // descriptors released when no longer needed
  std::vector<char> has_point;               // per key point: valid depth within range
  std::vector<Eigen::Vector3d> point_in_camera;
};

uint64_t ObservationKey(int frame, int keypoint) {
  return (static_cast<uint64_t>(static_cast<uint32_t>(frame)) << 32) | static_cast<uint32_t>(keypoint);
}

struct PairMatch {
  int frame_a, keypoint_a, frame_b, keypoint_b;
};

}  // namespace

absl::StatusOr<RgbFrontEndResult> RunRgbFrontEnd(int num_frames, const FrameLoader& load_frame,
                                                 const RgbdCalibration& calibration,
                                                 const std::vector<Rigid3d>& world_from_camera,
                                                 const RgbFrontEndOptions& options) {
  std::string why;
  if (!options.Check(&why)) return absl::InvalidArgumentError(why);
  if (num_frames < 0 || static_cast<int>(world_from_camera.size()) != num_frames) {
    return absl::InvalidArgumentError(absl::StrCat("RGB front end: ", num_frames, " frames but ",
                                                   world_from_camera.size(), " poses"));
  }
  const Clock::time_point start = Clock::now();
  RgbFrontEndResult result;
  result.camera = calibration.color.WithoutDistortion();
  result.frames.resize(num_frames);
  std::vector<FrameData> data(num_frames);
  TrackBuilder track_builder;
  std::vector<PairMatch> verified;
  int previous_key = -1;

  auto match_pair = [&](int a, int b) -> int {
    const Clock::time_point t = Clock::now();
    const std::vector<FeatureMatch> matches = MatchFeatures(data[a].features, data[b].features, options.match);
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
  };

  const bool use_depth = calibration.depth_registered_to_color && calibration.depth_units_per_metre > 0;
  for (int i = 0; i < num_frames; ++i) {
    const Clock::time_point frame_start = Clock::now();
    ASSIGN_OR_RETURN(RgbdFrame frame, load_frame(i));
    Clock::time_point t = Clock::now();
    ASSIGN_OR_RETURN(data[i].features, ExtractSiftFeatures(frame.color, calibration.color, options.sift));
    BuildMatchIndex(&data[i].features, options.match);
    result.seconds_features += Seconds(t);
    FrameData& current = data[i];
    const int n = current.features.size();
    current.has_point.assign(n, 0);
    current.point_in_camera.assign(n, Eigen::Vector3d::Zero());
    if (use_depth && !frame.depth.empty() && frame.depth.type() == CV_16UC1) {
      for (int k = 0; k < n; ++k) {
        const Eigen::Vector2d& raw = current.features.raw_pixels[k];
        const int u = static_cast<int>(std::lround(raw.x())), v = static_cast<int>(std::lround(raw.y()));
        if (u < 0 || v < 0 || u >= frame.depth.cols || v >= frame.depth.rows) continue;
        const double z = frame.depth.at<uint16_t>(v, u) / calibration.depth_units_per_metre;
        if (!(z > 0) || z > options.rejection.max_depth_m) continue;  // no depth / out of range
        current.has_point[k] = 1;
        current.point_in_camera[k] = calibration.color.Unproject(raw, z);  // eq. 9
      }
    }
    frame = RgbdFrame();  // the images are not needed any more

    RgbFrameStats& stats = result.frames[i];
    stats.num_features = n;
    int matches_with_previous_key = 0;
    for (int d = 1; d <= options.match_window && i - d >= 0; ++d) {
      const int verified_count = match_pair(i - d, i);
      if (d == 1) stats.num_matches_previous = verified_count;
      if (i - d == previous_key) matches_with_previous_key = verified_count;
    }
    if (previous_key >= 0 && i - previous_key > options.match_window) {
      matches_with_previous_key = match_pair(previous_key, i);
    }
    // Eq. 8.
    if (previous_key < 0) {
      stats.is_key_frame = true;
    } else {
      const KeyFrameDecision decision = DecideKeyFrame(world_from_camera[previous_key], world_from_camera[i], n,
                                                       matches_with_previous_key, options.key_frames);
      stats.is_key_frame = decision.is_key_frame;
      stats.baseline_m = decision.baseline_m;
      stats.correspondence_ratio = decision.correspondence_ratio;
    }
    const int old_key = previous_key;
    if (stats.is_key_frame) {
      result.key_frames.push_back(i);
      previous_key = i;
    }
    // Release descriptors no longer needed: the frame leaving the window (unless it is the key
    // frame) and the key frame that was just replaced (unless it is still in the window).
    const int leaving = i - options.match_window;
    if (leaving >= 0 && leaving != previous_key) data[leaving].features.ReleaseDescriptors();
    if (old_key >= 0 && old_key != previous_key && old_key <= leaving) data[old_key].features.ReleaseDescriptors();
    stats.seconds = Seconds(frame_start);
  }

  // Tracks with their depth points, then Algorithm 1.
  const Clock::time_point t = Clock::now();
  const std::vector<std::vector<TrackElement>> elements = track_builder.Build(&result.track_stats);
  std::vector<Track> tracks(elements.size());
  for (size_t i = 0; i < elements.size(); ++i) {
    tracks[i].observations.reserve(elements[i].size());
    for (const TrackElement& e : elements[i]) {
      TrackObservation o;
      o.frame = e.frame;
      o.keypoint = e.keypoint;
      o.pixel = data[e.frame].features.undistorted_pixels[e.keypoint];
      if (data[e.frame].has_point[e.keypoint]) {
        o.has_point = true;
        o.point_in_world = world_from_camera[e.frame] * data[e.frame].point_in_camera[e.keypoint];  // eq. 10
      }
      tracks[i].observations.push_back(o);
    }
  }
  ASSIGN_OR_RETURN(FalseMatchResult rejection,
                   RejectFalseMatches(tracks, result.camera, world_from_camera, options.rejection));
  result.false_match_stats = rejection.stats;
  result.tracks = std::move(rejection.tracks);

  // A verified match survives when both its observations are kept in one track.
  std::unordered_map<uint64_t, int> kept_track_of;
  for (size_t i = 0; i < result.tracks.size(); ++i) {
    for (const TrackObservation& o : result.tracks[i].observations) {
      kept_track_of[ObservationKey(o.frame, o.keypoint)] = static_cast<int>(i);
    }
  }
  for (const PairMatch& m : verified) {
    const auto a = kept_track_of.find(ObservationKey(m.frame_a, m.keypoint_a));
    const auto b = kept_track_of.find(ObservationKey(m.frame_b, m.keypoint_b));
    if (a == kept_track_of.end() || b == kept_track_of.end() || a->second != b->second) {
      ++result.rejection.rejected_depth_aided;
    }
  }
  result.seconds_rejection = Seconds(t);
  result.seconds_total = Seconds(start);
  return result;
}

}  // namespace rgbd
