// Depth-to-colour pixel correction (Tang et al. 2016, §3.3.1, after Khoshelham and Elberink 2012).
//
// Markers measured both in the IR (depth) image, at (u_d, v_d), and in the colour image, at
// (u_c, v_c), give correspondences; the correction is the affine map
//   (u_c, v_c)^T = A (u_d, v_d, 1)^T,  A = [a00 a01 a02; a10 a11 a12]  (pixels)
// fitted by linear least squares, min sum |A (u_d, v_d, 1) - (u_c, v_c)|^2. Each row of A is an
// independent 3-unknown problem with the same design matrix [u_d v_d 1], solved by column-pivoted
// QR. A is what RgbdCalibration::depth_to_color_affine stores (row-major).
#pragma once

#include <array>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "absl/status/statusor.h"

namespace rgbd::calibration {

struct AffineCorrection {
  std::array<double, 6> affine = {1, 0, 0, 0, 1, 0};  // row-major 2x3 A
  double rms_px = 0.0;       // RMS of |A p_d - p_c| over the correspondences, pixels
  double max_error_px = 0.0;  // largest |A p_d - p_c|, pixels
  int num_points = 0;

  Eigen::Vector2d Apply(const Eigen::Vector2d& depth_pixel) const;
};

// Fits A from >= 3 correspondences (depth_pixels[i] <-> color_pixels[i]) that are not collinear;
// InvalidArgument otherwise.
absl::StatusOr<AffineCorrection> FitDepthToColorAffine(const std::vector<Eigen::Vector2d>& depth_pixels,
                                                       const std::vector<Eigen::Vector2d>& color_pixels);

}  // namespace rgbd::calibration
