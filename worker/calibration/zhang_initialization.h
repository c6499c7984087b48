// Closed-form camera intrinsics and board poses from plane homographies (Zhang 2000), the
// initialisation of the paper's calibration (Tang et al. 2016, §3.2, eq. 6).
//
// With H = [h1 h2 h3] = lambda K [r1 r2 t] (eq. 4 for Z = 0) and r1, r2 orthonormal:
//   h1^T B h2 = 0,   h1^T B h1 = h2^T B h2,   B = K^-T K^-1 (symmetric, 6 unknowns
//   b = (B11, B12, B22, B13, B23, B33)).
// Each constraint h_o^T B h_s is linear in b, L_os^T b (eq. 6) with
//   L_os = (ho1 hs1, ho1 hs2 + ho2 hs1, ho2 hs2, ho3 hs1 + ho1 hs3, ho3 hs2 + ho2 hs3, ho3 hs3),
// so every view contributes L_12^T b = 0 and (L_11 - L_22)^T b = 0. Our model has no skew, which
// adds B12 = 0 as one more row; b is then the smallest right singular vector of the stack (SVD) and
// K follows from B by Zhang's closed form. Per view, r1 = K^-1 h1 / ||K^-1 h1||,
// r2 = K^-1 h2 / ||K^-1 h1||, r3 = r1 x r2, t = K^-1 h3 / ||K^-1 h1||, with R projected to the nearest
// rotation (SVD) and the sign chosen so that the board lies in front of the camera (t_z > 0).
// Distortion is ignored here (taken as zero); Levenberg-Marquardt estimates it afterwards (eq. 7).
#pragma once

#include <vector>

#include <Eigen/Core>

#include "absl/status/statusor.h"
#include "common/geometry/rigid3.h"

namespace rgbd::calibration {

struct PinholeIntrinsics {
  double fx = 0.0;  // focal length, pixels
  double fy = 0.0;
  double cx = 0.0;  // principal point, pixels
  double cy = 0.0;

  Eigen::Matrix3d Matrix() const;  // K of eq. 1
};

// K from >= 2 homographies (>= 3 recommended) of views of one plane in different orientations,
// each mapping board (X, Y, 1) to pixels. For conditioning, pixels are first mapped to roughly
// [-1, 1] with the image size (width, height in pixels, > 0), K is solved there and mapped back.
// Fails (InvalidArgument) for too few views or a degenerate set (e.g. all boards parallel), where
// B is not positive definite.
absl::StatusOr<PinholeIntrinsics> IntrinsicsFromHomographies(const std::vector<Eigen::Matrix3d>& homographies,
                                                             int image_width, int image_height);

// The board's pose in the camera frame (camera_from_board) from its homography and K.
Rigid3d CameraFromBoardFromHomography(const Eigen::Matrix3d& homography, const PinholeIntrinsics& intrinsics);

}  // namespace rgbd::calibration
