#include "worker/calibration/affine_correction.h"

#include <algorithm>
#include <cmath>

#include <Eigen/QR>

namespace rgbd::calibration {

Eigen::Vector2d AffineCorrection::Apply(const Eigen::Vector2d& p) const {
  return {affine[0] * p.x() + affine[1] * p.y() + affine[2], affine[3] * p.x() + affine[4] * p.y() + affine[5]};
}

absl::StatusOr<AffineCorrection> FitDepthToColorAffine(const std::vector<Eigen::Vector2d>& depth_pixels,
                                                       const std::vector<Eigen::Vector2d>& color_pixels) {
  const int n = static_cast<int>(depth_pixels.size());
  if (n != static_cast<int>(color_pixels.size())) {
    return absl::InvalidArgumentError("affine correction: depth and colour point counts differ");
  }
  if (n < 3) return absl::InvalidArgumentError("affine correction: needs at least 3 correspondences");
  // Centre the depth pixels for conditioning: A (p - mean) + b' = A p + (b' - A mean).
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  for (const Eigen::Vector2d& p : depth_pixels) mean += p;
  mean /= n;
  Eigen::MatrixXd design(n, 3);
  Eigen::MatrixXd targets(n, 2);
  for (int i = 0; i < n; ++i) {
    design.row(i) << depth_pixels[i].x() - mean.x(), depth_pixels[i].y() - mean.y(), 1.0;
    targets.row(i) = color_pixels[i].transpose();
  }
  Eigen::ColPivHouseholderQR<Eigen::MatrixXd> qr(design.rows(), design.cols());
  qr.setThreshold(1e-9);  // relative to the largest pivot
  qr.compute(design);
  if (qr.rank() < 3) {
    return absl::InvalidArgumentError("affine correction: degenerate (collinear or coincident) points");
  }
  const Eigen::MatrixXd solution = qr.solve(targets);  // 3x2: column c holds row c of A
  AffineCorrection result;
  for (int row = 0; row < 2; ++row) {
    const double a = solution(0, row), b = solution(1, row), centred_offset = solution(2, row);
    result.affine[3 * row + 0] = a;
    result.affine[3 * row + 1] = b;
    result.affine[3 * row + 2] = centred_offset - a * mean.x() - b * mean.y();
  }
  double squared = 0.0;
  for (int i = 0; i < n; ++i) {
    const double error = (result.Apply(depth_pixels[i]) - color_pixels[i]).norm();
    squared += error * error;
    result.max_error_px = std::max(result.max_error_px, error);
  }
  result.num_points = n;
  result.rms_px = std::sqrt(squared / n);
  return result;
}

}  // namespace rgbd::calibration
