// A synthetic RGB-D scene with exact ground truth, for unit tests of every stage.
//
// The scene is a closed room (an axis-aligned box seen from inside) with optional boxes standing in
// it; every surface carries a procedural texture fixed in world coordinates (so the same point has
// the same colour in every view, as SIFT and photometric terms need). Frames are rendered by exact
// ray casting from a pinhole camera, so depth is exact up to the optional noise model.
#pragma once

#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "common/dataset/frame.h"
#include "common/geometry/camera.h"
#include "common/geometry/rigid3.h"

namespace rgbd::testing {

struct SyntheticBox {
  Eigen::Vector3d min_corner;  // world metres
  Eigen::Vector3d max_corner;
};

struct SyntheticSceneOptions {
  // The room, seen from inside: an axis-aligned box in world metres. World frame: z up.
  Eigen::Vector3d room_min{-2.0, -2.0, 0.0};
  Eigen::Vector3d room_max{2.0, 2.0, 2.5};
  std::vector<SyntheticBox> boxes;     // solid boxes inside the room, seen from outside
  PinholeCamera camera;                // 640x480 fx=fy=525 by default
  double depth_units_per_metre = 5000.0;
  double depth_noise_sigma_at_1m = 0.0;  // Gaussian depth noise, sigma = this * z^2 (Kinect model)
  double max_depth = 0.0;              // depth beyond this (metres) is 0 (no measurement); 0 = none
  double hole_fraction = 0.0;          // share of depth pixels zeroed in random blobs
  double texture_scale = 0.15;         // metres per texture cell
  // Additive: octaves of hashed cells in the texture, each 0.37x the previous cell size and half
  // its amplitude. 2 (the default) is the original texture; more give fine detail everywhere
  // (dense photometric matching needs texture within a few pixels at every range).
  int texture_octaves = 2;
  uint64_t seed = 1;
};

class SyntheticScene {
 public:
  explicit SyntheticScene(SyntheticSceneOptions options);

  const SyntheticSceneOptions& options() const { return options_; }
  RgbdCalibration calibration() const;

  // Renders colour (CV_8UC3) and depth (CV_16UC1, options.depth_units_per_metre) seen from
  // `world_from_camera` (camera: x right, y down, z forward). `frame_index` seeds the noise.
  RgbdFrame Render(const Rigid3d& world_from_camera, int frame_index = 0, double timestamp = 0.0) const;

  // The exact distance along the ray from `origin` in direction `direction` (unit) to the first
  // surface, or a negative number when there is none.
  double CastRay(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction) const;
  // Distance from a world point to the nearest surface of the scene (for mesh accuracy tests).
  double DistanceToSurface(const Eigen::Vector3d& point_in_world) const;
  // The texture's colour (B, G, R in 0..255) at a world point on a surface.
  Eigen::Vector3d TextureAt(const Eigen::Vector3d& point_in_world) const;

 private:
  SyntheticSceneOptions options_;
};

// A smooth camera path inside the default room: positions on a circle of `radius` around the room's
// centre at height 1.4 m, looking outward-ish towards the walls with a gentle wobble, `frames` poses
// over `turns` turns. Returns world_from_camera poses.
std::vector<Rigid3d> CircularTrajectory(int frames, double radius = 0.5, double turns = 0.25);

}  // namespace rgbd::testing
