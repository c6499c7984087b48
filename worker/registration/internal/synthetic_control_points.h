// Synthetic control-point pairs with a known similarity, shared by registration_test and
// registration_benchmark (test-only; not part of the library).
#pragma once

#include <cstdint>
#include <random>
#include <vector>

#include <Eigen/Geometry>

#include "worker/registration/registration.h"

namespace rgbd::internal {

struct SyntheticControlPoints {
  std::vector<Eigen::Vector3d> sfm, depth;
  std::vector<bool> is_inlier;
};

inline Sim3d TrueDepthworldFromSfm() {
  Sim3d sim;
  sim.scale = 2.7;  // metres per RGB-model unit
  sim.rotation = Eigen::AngleAxisd(1.1, Eigen::Vector3d(0.3, -1.0, 0.6).normalized()).toRotationMatrix();
  sim.translation = Eigen::Vector3d(1.5, -0.4, 0.8);
  return sim;
}

// Depth points in a 4 x 4 x 2.5 m room; the RGB model sees them through the inverse similarity.
// An outlier pair's depth point is moved 0.2-1.2 m in a random direction; `noise` is the
// per-axis Gaussian standard deviation (metres) added to the inliers' depth points.
inline SyntheticControlPoints MakeControlPoints(int n, double outlier_fraction, double noise, uint64_t seed) {
  const Sim3d depthworld_from_sfm = TrueDepthworldFromSfm();
  const Sim3d sfm_from_depthworld = depthworld_from_sfm.Inverse();
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::normal_distribution<double> gauss(0.0, 1.0);
  SyntheticControlPoints points;
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d in_depth(-2.0 + 4.0 * unit(rng), -2.0 + 4.0 * unit(rng), 2.5 * unit(rng));
    points.sfm.push_back(sfm_from_depthworld * in_depth);
    const bool inlier = unit(rng) >= outlier_fraction;
    Eigen::Vector3d measured = in_depth;
    if (inlier) {
      measured += noise * Eigen::Vector3d(gauss(rng), gauss(rng), gauss(rng));
    } else {
      measured += Eigen::Vector3d(gauss(rng), gauss(rng), gauss(rng)).normalized() * (0.2 + unit(rng));
    }
    points.depth.push_back(measured);
    points.is_inlier.push_back(inlier);
  }
  return points;
}

}  // namespace rgbd::internal
