#include "worker/calibration/homography.h"

#include <cmath>

#include <Eigen/Geometry>
#include <Eigen/SVD>

namespace rgbd::calibration {
namespace {

// Similarity T with T * (x, 1) centred on the centroid and mean distance sqrt(2) (Hartley).
Eigen::Matrix3d NormalizingTransform(const std::vector<Eigen::Vector2d>& points) {
  Eigen::Vector2d centroid = Eigen::Vector2d::Zero();
  for (const Eigen::Vector2d& p : points) centroid += p;
  centroid /= static_cast<double>(points.size());
  double mean_distance = 0.0;
  for (const Eigen::Vector2d& p : points) mean_distance += (p - centroid).norm();
  mean_distance /= static_cast<double>(points.size());
  const double scale = mean_distance > 0.0 ? std::sqrt(2.0) / mean_distance : 1.0;
  Eigen::Matrix3d transform = Eigen::Matrix3d::Identity();
  transform(0, 0) = transform(1, 1) = scale;
  transform.block<2, 1>(0, 2) = -scale * centroid;
  return transform;
}

}  // namespace

Eigen::Vector2d ApplyHomography(const Eigen::Matrix3d& homography, const Eigen::Vector2d& plane_point) {
  return (homography * plane_point.homogeneous()).hnormalized();
}

absl::StatusOr<Eigen::Matrix3d> EstimateHomographyDlt(const std::vector<Eigen::Vector2d>& plane_points,
                                                      const std::vector<Eigen::Vector2d>& image_points) {
  const int n = static_cast<int>(plane_points.size());
  if (n != static_cast<int>(image_points.size())) {
    return absl::InvalidArgumentError("homography: plane and image point counts differ");
  }
  if (n < 4) return absl::InvalidArgumentError("homography: needs at least 4 correspondences");
  const Eigen::Matrix3d plane_normalizer = NormalizingTransform(plane_points);
  const Eigen::Matrix3d image_normalizer = NormalizingTransform(image_points);

  // Eq. 5: two rows of the cross-product constraint per correspondence.
  Eigen::MatrixXd design(2 * n, 9);
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d plane = plane_normalizer * plane_points[i].homogeneous();
    const Eigen::Vector2d image = (image_normalizer * image_points[i].homogeneous()).hnormalized();
    const double u = image.x(), v = image.y();
    design.row(2 * i) << 0, 0, 0, -plane.transpose(), v * plane.transpose();
    design.row(2 * i + 1) << plane.transpose(), 0, 0, 0, -u * plane.transpose();
  }
  const Eigen::JacobiSVD<Eigen::MatrixXd> svd(design, Eigen::ComputeFullV);
  const Eigen::VectorXd& singular = svd.singularValues();
  // A unique solution needs rank 8: the second smallest singular value must be clearly non-zero
  // (it vanishes when the plane points are collinear).
  if (singular(7) < 1e-9 * singular(0)) {
    return absl::InvalidArgumentError("homography: degenerate configuration (collinear points)");
  }
  const Eigen::VectorXd h = svd.matrixV().col(8);
  Eigen::Matrix3d normalized_homography;
  normalized_homography << h(0), h(1), h(2), h(3), h(4), h(5), h(6), h(7), h(8);
  Eigen::Matrix3d homography = image_normalizer.inverse() * normalized_homography * plane_normalizer;
  if (std::abs(homography(2, 2)) > 1e-12 * homography.norm()) {
    homography /= homography(2, 2);
  } else {
    homography /= homography.norm();
  }
  return homography;
}

}  // namespace rgbd::calibration
