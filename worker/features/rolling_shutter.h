// The colour camera's rolling shutter for the RGB model (§3.3.2 SfM, §3.4 registration).
//
// The Kinect v1's colour camera reads its rows one after another: row v is exposed
// s = (v - cy) / height * readout seconds after the frame's timestamp (the convention of the joint
// refinement's ColorReprojectionError, worker/optimization/cost_functions.h). At fr1/rpy's
// 50-60 deg/s and the ~22 ms readout the joint refinement estimates, the top and bottom rows see the
// scene through cameras about 1.2 deg apart: +-5-6 px, as large as the parallax error budget of the
// 4 deg rays that place the SfM points (docs/rgb_side.md). The joint refinement models it; the SfM's
// bundle adjustment is a global-shutter model, so its key-frame observations are "unrolled" to the
// frame's timestamp first:
//
//   the ray seen at row v,  x_row = K^-1 (u, v, 1),  was taken by the camera moved by Exp(s xi)
//   from the camera at the timestamp (R(t + s) = R(t) Exp(s omega), c(t + s) = c(t) + s R(t) vel,
//   omega and vel in the camera's own axes), so the point is  p = R(s omega) lambda x_row + s vel
//   in the camera at the timestamp, and the unrolled pixel is  pi(p).
//
// The rotation needs no depth: it is undone for every observation. The translation does (lambda):
// it is undone where the observation has a depth point or its track a point, with that point's
// depth; at fr1/rpy's 8 cm/s (median) it moves a 1 m point by up to ~0.5 px at the top and bottom
// rows, a tenth of the rotation's share but a percent of a 4 deg ray's parallax.
// With a zero twist or a zero readout the pixels are unchanged.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "common/dataset/dataset.h"
#include "common/geometry/camera.h"
#include "worker/features/false_match_rejection.h"

namespace rgbd {

// The twist per second (angular velocity, velocity; in the camera's own axes) of frame i's camera,
// by central differences of its neighbours' poses (one-sided at the ends; zero for a single pose or
// equal timestamps).
void CameraTwist(const std::vector<StampedPose>& poses, int i, Eigen::Vector3d* angular_velocity,
                 Eigen::Vector3d* velocity);

// The twist of every pose's camera (CameraTwist): angular velocities and velocities, parallel to
// `poses`.
struct CameraTwists {
  std::vector<Eigen::Vector3d> angular_velocity;  // rad/s, camera axes
  std::vector<Eigen::Vector3d> velocity;          // m/s, camera axes
};
CameraTwists TwistsOf(const std::vector<StampedPose>& poses);

// The pixel `pixel` (undistorted, ideal camera `camera`) observed by a rolling shutter of readout
// `readout_s` while the camera turned at `angular_velocity` (rad/s) and moved at `velocity` (m/s,
// both in camera axes), moved to where a global shutter at the frame's timestamp would have seen
// it. `depth_m` is the point's depth in that camera; <= 0 (unknown) undoes the rotation only.
Eigen::Vector2d UnrollPixel(const Eigen::Vector2d& pixel, const PinholeCamera& camera, double readout_s,
                            const Eigen::Vector3d& angular_velocity,
                            const Eigen::Vector3d& velocity = Eigen::Vector3d::Zero(), double depth_m = 0.0);

// UnrollPixel on every observation of `tracks` with frame f's twists.angular_velocity[f] and
// velocity[f] (frames without an entry are left as they are). The depth for the translation: the
// observation's depth point, else its track's point, seen from world_from_camera[f] (the camera
// at the frame's timestamp; frames without a pose, or points without either, are unrolled for
// the rotation only). Depth points and track points are not touched: they come from the depth
// images, a global-shutter sensor here.
void UnrollTracks(const PinholeCamera& camera, double readout_s, const CameraTwists& twists,
                  const std::vector<Rigid3d>& world_from_camera, std::vector<Track>* tracks);

}  // namespace rgbd
