// Plane-to-image homography by the normalised direct linear transform (Tang et al. 2016, eq. 4-5).
//
// For a board point P = (X, Y, 0) and its pixel p = (u, v, 1), eq. 4 reads s p = H (X, Y, 1)^T.
// Eq. 5 removes the scale s with the cross product p x (H P) = 0, which gives two independent
// linear equations per correspondence in the nine entries h of H:
//   [ 0^T      -P^T     v P^T ] h = 0
//   [ P^T       0^T    -u P^T ] h = 0
// Stacked for n >= 4 points, h is the right singular vector of the smallest singular value (SVD).
// Both point sets are first normalised (Hartley): translated to their centroid and scaled so that
// the mean distance from it is sqrt(2); H is de-normalised afterwards. This conditioning is what
// makes the DLT accurate with pixel coordinates in the hundreds.
#pragma once

#include <vector>

#include <Eigen/Core>

#include "absl/status/statusor.h"

namespace rgbd::calibration {

// Estimates H with image_point ~ H * (plane_point, 1), normalised so that H(2, 2) = 1 when that entry
// is not near zero (otherwise ||H||_F = 1). Needs >= 4 correspondences, no three of the plane
// points collinear; returns InvalidArgument otherwise.
absl::StatusOr<Eigen::Matrix3d> EstimateHomographyDlt(const std::vector<Eigen::Vector2d>& plane_points,
                                                      const std::vector<Eigen::Vector2d>& image_points);

// Maps a plane point through H (with the perspective division).
Eigen::Vector2d ApplyHomography(const Eigen::Matrix3d& homography, const Eigen::Vector2d& plane_point);

}  // namespace rgbd::calibration
