// Sub-pixel refinement of the tracks' key-frame observations by patch alignment, before the SfM
// (§3.3.2) triangulates them.
//
// Why: each observation of a track is its own SIFT detection, localised independently in each image
// to about a pixel (more at the coarse octaves). On fr1/rpy the key frames are 7-11 cm apart and the
// SfM points' rays meet at 4-6 deg, so 1 px of disagreement between two views is 2-5 cm along the
// ray at 1 m: that noise, not the depth, is what the check points of Algorithms 2-3 measure
// (docs/rgb_side.md). What matters for triangulation is that the views agree on the SAME scene
// point, not where on the blob the detector put its centre; so every key-frame observation of a
// track is aligned to one reference observation of it (the key frame in the middle of the track),
// the idea of COLMAP's / Pixel-Perfect SfM's keypoint refinement with image patches instead of
// learned features.
//
// The alignment: the reference patch T(u) = I_ref(x_ref + u) (u on a (2r+1)^2 grid) is compared with
// I_j(x_j + d + A u), where A is the local Jacobian of the infinite homography K R_j^T R_ref K^-1
// at x_ref (the two cameras' relative rotation, from the poses: fr1/rpy rolls tens of degrees between
// key frames, which a translation-only patch model does not survive), and Gauss-Newton solves for the
// shift d with an affine brightness model alpha T + beta (exposure changes between frames). A result
// is taken only if it converged, stayed within max_shift_px of the detection and its zero-mean
// normalised cross-correlation reaches min_zncc; otherwise the detection is kept as it was.
#pragma once

#include <Eigen/Core>
#include <map>
#include <opencv2/core.hpp>
#include <vector>

#include "common/geometry/camera.h"
#include "common/geometry/rigid3.h"
#include "worker/features/false_match_rejection.h"

namespace rgbd {

struct TrackRefinementOptions {
  int half_window = 6;           // patch of (2 half_window + 1)^2 pixels
  int max_iterations = 20;       // Gauss-Newton steps per observation
  double max_shift_px = 2.5;     // a refined pixel further than this from the detection is rejected
  double min_zncc = 0.85;        // after alignment, reference vs aligned patch
  bool rotation_prewarp = true;  // A from the relative rotation (else A = identity)
  int threads = 0;               // 0: hardware concurrency

  bool Check(std::string* why) const;
};

struct TrackRefinementStats {
  int tracks = 0;                // tracks with >= 2 observations in the given images
  int observations = 0;          // non-reference observations tried
  int refined = 0;               // moved to the aligned position
  int rejected = 0;              // kept as detected (no convergence, too far, low ZNCC, off image)
  double median_shift_px = 0.0;  // of the refined ones
  double seconds = 0.0;
};

// The colour image as a grey CV_32F image in the ideal (undistorted) camera `camera.WithoutDistortion()`,
// the camera the tracks' pixels are in (bilinear remap).
cv::Mat UndistortedGrey(const cv::Mat& color, const PinholeCamera& camera);

// Refines, in place, the observations of `tracks` whose frame has an image in `images` (undistorted
// grey, UndistortedGrey; keyed by the observations' frame index). `ideal` is the camera of the
// tracks' pixels; `world_from_camera[frame]` gives the rotations for the pre-warp. Tracks with fewer
// than two such observations are left alone; the reference observation of each track is not moved.
TrackRefinementStats RefineTrackObservations(const PinholeCamera& ideal, const std::map<int, cv::Mat>& images,
                                             const std::vector<Rigid3d>& world_from_camera,
                                             const TrackRefinementOptions& options, std::vector<Track>* tracks);

}  // namespace rgbd
