#include "worker/calibration/zhang_initialization.h"

#include <cmath>

#include <Eigen/LU>
#include <Eigen/SVD>

namespace rgbd::calibration {
namespace {

// L_os of eq. 6 for columns o and s (0-based) of H.
Eigen::Matrix<double, 6, 1> ConstraintRow(const Eigen::Matrix3d& h, int o, int s) {
  Eigen::Matrix<double, 6, 1> row;
  row << h(0, o) * h(0, s), h(0, o) * h(1, s) + h(1, o) * h(0, s), h(1, o) * h(1, s),
      h(2, o) * h(0, s) + h(0, o) * h(2, s), h(2, o) * h(1, s) + h(1, o) * h(2, s), h(2, o) * h(2, s);
  return row;
}

}  // namespace

Eigen::Matrix3d PinholeIntrinsics::Matrix() const {
  Eigen::Matrix3d k;
  k << fx, 0, cx, 0, fy, cy, 0, 0, 1;
  return k;
}

absl::StatusOr<PinholeIntrinsics> IntrinsicsFromHomographies(const std::vector<Eigen::Matrix3d>& homographies,
                                                             int image_width, int image_height) {
  const int views = static_cast<int>(homographies.size());
  if (views < 2) return absl::InvalidArgumentError("closed-form intrinsics need at least 2 views");
  if (image_width <= 0 || image_height <= 0) {
    return absl::InvalidArgumentError("closed-form intrinsics need the image size");
  }
  // pixel_normalized = N * pixel: centred, scaled to about [-1, 1]. N keeps K upper triangular with
  // zero skew, so K = N^-1 K_normalized.
  const double scale = 2.0 / (image_width + image_height);
  const double half_width = 0.5 * image_width, half_height = 0.5 * image_height;
  Eigen::Matrix3d normalizer;
  normalizer << scale, 0, -scale * half_width, 0, scale, -scale * half_height, 0, 0, 1;
  Eigen::MatrixXd design(2 * views + 1, 6);
  for (int i = 0; i < views; ++i) {
    // Scale each homography to unit norm so that every view weighs the same.
    Eigen::Matrix3d h = normalizer * homographies[i];
    h /= h.norm();
    design.row(2 * i) = ConstraintRow(h, 0, 1).transpose();
    design.row(2 * i + 1) = (ConstraintRow(h, 0, 0) - ConstraintRow(h, 1, 1)).transpose();
  }
  // Zero skew: B12 = 0. Weighted like one view's constraints.
  design.row(2 * views) << 0, 1, 0, 0, 0, 0;
  design.row(2 * views) *= design.topRows(2 * views).rowwise().norm().mean();

  const Eigen::JacobiSVD<Eigen::MatrixXd> svd(design, Eigen::ComputeFullV);
  // b is unique (up to scale) only when the null space is one-dimensional.
  const Eigen::VectorXd& singular = svd.singularValues();
  if (singular.size() < 5 || singular(4) < 1e-9 * singular(0)) {
    return absl::InvalidArgumentError("closed-form intrinsics: degenerate views (e.g. all boards parallel)");
  }
  Eigen::Matrix<double, 6, 1> b = svd.matrixV().col(5);
  // B is defined up to scale and sign; B11 = 1 / fx^2 > 0 fixes the sign.
  if (b(0) < 0) b = -b;
  const double b11 = b(0), b12 = b(1), b22 = b(2), b13 = b(3), b23 = b(4), b33 = b(5);
  const double denominator = b11 * b22 - b12 * b12;
  if (!(b11 > 0.0) || !(denominator > 0.0)) {
    return absl::InvalidArgumentError("closed-form intrinsics: B is not positive definite (degenerate views)");
  }
  const double cy = (b12 * b13 - b11 * b23) / denominator;
  const double lambda = b33 - (b13 * b13 + cy * (b12 * b13 - b11 * b23)) / b11;
  if (!(lambda / b11 > 0.0)) {
    return absl::InvalidArgumentError("closed-form intrinsics: negative focal length squared (degenerate views)");
  }
  const double fx = std::sqrt(lambda / b11);
  const double fy = std::sqrt(lambda * b11 / denominator);
  const double skew = -b12 * fx * fx * fy / lambda;
  const double cx = skew * cy / fy - b13 * fx * fx / lambda;
  PinholeIntrinsics intrinsics;
  intrinsics.fx = fx / scale;
  intrinsics.fy = fy / scale;
  intrinsics.cx = cx / scale + half_width;
  intrinsics.cy = cy / scale + half_height;
  if (!std::isfinite(intrinsics.fx) || !std::isfinite(intrinsics.fy) || !std::isfinite(intrinsics.cx) ||
      !std::isfinite(intrinsics.cy)) {
    return absl::InvalidArgumentError("closed-form intrinsics: non-finite result");
  }
  return intrinsics;
}

Rigid3d CameraFromBoardFromHomography(const Eigen::Matrix3d& homography, const PinholeIntrinsics& intrinsics) {
  const Eigen::Matrix3d k_inverse = intrinsics.Matrix().inverse();
  const Eigen::Vector3d a1 = k_inverse * homography.col(0);
  const Eigen::Vector3d a2 = k_inverse * homography.col(1);
  const Eigen::Vector3d a3 = k_inverse * homography.col(2);
  double scale = 1.0 / a1.norm();
  // The board must be in front of the camera: its origin has positive depth.
  if (a3.z() * scale < 0.0) scale = -scale;
  Eigen::Matrix3d rotation;
  rotation.col(0) = scale * a1;
  rotation.col(1) = scale * a2;
  rotation.col(2) = rotation.col(0).cross(rotation.col(1));
  // Nearest rotation in the Frobenius norm.
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(rotation, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d nearest = svd.matrixU() * svd.matrixV().transpose();
  if (nearest.determinant() < 0) {
    Eigen::Matrix3d u = svd.matrixU();
    u.col(2) = -u.col(2);
    nearest = u * svd.matrixV().transpose();
  }
  Rigid3d camera_from_board = Rigid3d::Identity();
  camera_from_board.linear() = nearest;
  camera_from_board.translation() = scale * a3;
  return camera_from_board;
}

}  // namespace rgbd::calibration
