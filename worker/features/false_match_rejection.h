// False-match rejection combining depth and the initial camera poses (Tang et al. 2016, §3.3.1,
// Algorithm 1), read as docs/PAPER_NOTES.md reads it.
//
// Input per track i: its observations p_j^i (undistorted pixels, one per frame j) and, where the
// registered depth has a measurement within range, the observation's 3D point q_j^i in the world
// frame (eq. 9-10: q = world_from_camera_j * Unproject(p_j, z_j)).
//
//  1. Object-space RANSAC (steps 3-18): repeatedly sample min(sample_size, n) of the track's n 3D
//     points, take their mean q', count the points within R.E._XYZ (`xyz_threshold_m`) of it; keep
//     the largest such set G and return its mean as the track's point q'^i. (With n <= sample_size
//     there is only one sample, all points.) If even the best set is empty the mean of all 3D
//     points is used and step 2 decides.
//  2. Image-space test (steps 19-29): back-project q'^i into every frame j of the track with the
//     initial pose (p1_j = Project(camera_j_from_world q'^i)); an observation is an image inlier when
//     ||p_j - p1_j|| < R.E._uv (`uv_threshold_px`). The track is kept when it has >= 3
//     (`min_image_inliers`) image inliers, and only those observations are kept.
//
// Observations without depth (hole, beyond `max_depth_m`: the paper's 8 m range) contribute no 3D
// point but take part in the back-projection test. A track with no 3D point at all skips the depth
// test: its point is triangulated from the initial poses (robustly: the best of the two-view DLT
// points by image inliers, re-triangulated from its inliers) and the back-projection test alone decides (`triangulate_without_depth`; otherwise such tracks are kept
// unchanged, without a point, and counted).
//
// Two-view tracks can never reach 3 image inliers. The paper's rule (accept_two_view_tracks =
// false) rejects them all; by default they are instead kept when BOTH observations pass the
// back-projection test (2 of 2 image inliers), because on 30 Hz video about half of the true
// sequential matches form two-view tracks, and dropping them says nothing about their being false
// (docs/rgb_side.md). Tracks of >= 3 views always need min_image_inliers (3).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "absl/status/statusor.h"

#include "common/geometry/camera.h"
#include "common/geometry/rigid3.h"

namespace rgbd {

struct FalseMatchOptions {
  double uv_threshold_px = 10.0;  // R.E._uv, image-space threshold (paper: 10 px or 3 px)
  double xyz_threshold_m = 0.2;   // R.E._XYZ, object-space threshold (paper: 0.2 m or 0.05 m)
  int sample_size = 5;            // 3D points per RANSAC sample (paper: 5)
  int max_iterations = 100;       // RANSAC iterations per track (early exit when all are inliers)
  int min_image_inliers = 3;      // n2DInlier needed to keep a track (paper: 3)
  bool accept_two_view_tracks = true;    // keep two-view tracks whose 2 observations pass step 2
                                         // (false: the paper's strict >= 3 rule)
  bool triangulate_without_depth = true; // tracks without any 3D point: triangulate, then step 2
  double max_depth_m = 8.0;       // depth beyond this is no measurement (paper: 8 m); used by
                                  // callers that compute q_j from depth (RunRgbFrontEnd)
  uint64_t random_seed = 42;      // the RANSAC's sampling, so runs repeat

  bool Check(std::string* why) const;
};

// One observation of a track.
struct TrackObservation {
  int frame = 0;                 // index into world_from_camera
  int keypoint = 0;              // key point index in that frame (caller's bookkeeping)
  Eigen::Vector2d pixel{0, 0};   // undistorted pixel (ideal pinhole camera), pixels
  bool has_point = false;        // the depth gave a 3D point
  Eigen::Vector3d point_in_world{0, 0, 0};  // q_j^i, metres, world frame (valid when has_point)
};

struct Track {
  std::vector<TrackObservation> observations;  // one per frame, any order
  bool has_point = false;                      // point_in_world is set
  bool point_from_depth = false;               // the point is Algorithm 1's depth mean (not triangulated)
  Eigen::Vector3d point_in_world{0, 0, 0};     // q'^i, metres, world frame
};

struct FalseMatchStats {
  int tracks_in = 0;
  int tracks_kept = 0;
  int tracks_rejected = 0;            // fewer than min_image_inliers image inliers (all causes)
  int tracks_too_short = 0;           // of those: fewer observations than needed (e.g. two-view)
  int tracks_without_depth = 0;       // no observation had depth: the depth test was skipped
  int tracks_untriangulable = 0;      // no depth and no triangulation possible (rejected, or kept
                                      // unchanged without triangulate_without_depth)
  int observations_in = 0;
  int observations_kept = 0;          // image inliers of the kept tracks
  int observations_removed() const { return observations_in - observations_kept; }
};

struct FalseMatchResult {
  std::vector<Track> tracks;   // the kept tracks with their image inliers and point q'^i
  std::vector<int> source;     // source[k]: index in the input of tracks[k]
  FalseMatchStats stats;
};

// Algorithm 1 on all tracks. `camera` is the ideal (undistorted) colour camera the pixels live in;
// `world_from_camera[j]` the initial pose of frame j. Observations whose frame has no pose are an
// InvalidArgument error; empty input gives an empty result.
absl::StatusOr<FalseMatchResult> RejectFalseMatches(const std::vector<Track>& tracks,
                                                    const PinholeCamera& camera,
                                                    const std::vector<Rigid3d>& world_from_camera,
                                                    const FalseMatchOptions& options = {});

// Linear multi-view triangulation (DLT on normalised coordinates) of one track from known poses.
// Returns false when fewer than 2 observations or the system is degenerate, or the point lies
// behind a camera.
bool TriangulateTrack(const std::vector<TrackObservation>& observations, const PinholeCamera& camera,
                      const std::vector<Rigid3d>& world_from_camera, Eigen::Vector3d* point_in_world);

}  // namespace rgbd
