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
//   the ray seen at row v,  x_row = K^-1 (u, v, 1),  was taken by the camera rotated by Exp(s omega)
//   from the camera at the timestamp (R(t + s) = R(t) Exp(s omega), omega in the camera's own axes),
//   so in that camera it is  x_t = Exp(s omega) x_row,  and the unrolled pixel is  pi(x_t).
//
// Only the rotation is undone: the translation during s needs the point's depth, and at fr1/rpy's
// 8 cm/s it moves a 1 m point by ~0.5 px across the whole readout, a tenth of the rotation's share.
// With omega = 0 or readout = 0 the pixels are unchanged.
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

// The angular velocity of every pose's camera (CameraTwist).
std::vector<Eigen::Vector3d> AngularVelocities(const std::vector<StampedPose>& poses);

// The pixel `pixel` (undistorted, ideal camera `camera`) observed by a rolling shutter of readout
// `readout_s` while the camera turned at `angular_velocity` (rad/s, camera axes), moved to where a
// global shutter at the frame's timestamp would have seen it.
Eigen::Vector2d UnrollPixel(const Eigen::Vector2d& pixel, const PinholeCamera& camera, double readout_s,
                            const Eigen::Vector3d& angular_velocity);

// UnrollPixel on every observation of `tracks`, with angular_velocity[observation.frame] (frames
// without an entry are left as they are). Depth points and track points are not touched: they come
// from the depth images, a global-shutter sensor here.
void UnrollTracks(const PinholeCamera& camera, double readout_s, const std::vector<Eigen::Vector3d>& angular_velocity,
                  std::vector<Track>* tracks);

}  // namespace rgbd
