#include "worker/sfm/two_view.h"

#include <Eigen/Dense>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/core/eigen.hpp>

#include "absl/strings/str_format.h"
#include "worker/sfm/bundle_adjustment.h"

namespace rgbd {
namespace {

constexpr double kRadToDeg = 180.0 / M_PI;

Eigen::Vector2d Normalized(const PinholeCamera& camera, const Eigen::Vector2d& pixel) {
  return {(pixel.x() - camera.cx) / camera.fx, (pixel.y() - camera.cy) / camera.fy};
}

double RayAngleDeg(const Eigen::Vector3d& point, const Eigen::Vector3d& centre_a, const Eigen::Vector3d& centre_b) {
  const Eigen::Vector3d ray_a = point - centre_a;
  const Eigen::Vector3d ray_b = point - centre_b;
  const double norms = ray_a.norm() * ray_b.norm();
  if (norms <= 0.0) return 0.0;
  return std::atan2(ray_a.cross(ray_b).norm(), ray_a.dot(ray_b)) * kRadToDeg;
}

double Median(std::vector<double> values) {
  if (values.empty()) return 0.0;
  const size_t mid = values.size() / 2;
  std::nth_element(values.begin(), values.begin() + mid, values.end());
  return values[mid];
}

}  // namespace

bool TriangulationOptions::Check(std::string* why) const {
  if (!(max_reprojection_error_px > 0.0)) {
    if (why) *why = "triangulation.max_reprojection_error_px must be > 0";
    return false;
  }
  if (!(min_triangulation_angle_deg >= 0.0 && min_triangulation_angle_deg < 90.0)) {
    if (why) *why = "triangulation.min_triangulation_angle_deg must be in [0, 90)";
    return false;
  }
  return true;
}

const char* ToString(TriangulationStatus status) {
  switch (status) {
    case TriangulationStatus::kOk:
      return "ok";
    case TriangulationStatus::kTooFewViews:
      return "too few views";
    case TriangulationStatus::kDegenerate:
      return "degenerate";
    case TriangulationStatus::kBehindCamera:
      return "behind a camera";
    case TriangulationStatus::kLargeReprojectionError:
      return "large reprojection error";
    case TriangulationStatus::kSmallAngle:
      return "small triangulation angle";
  }
  return "unknown";
}

Eigen::Vector2d ProjectIdeal(const PinholeCamera& camera, const Eigen::Vector3d& p) {
  return {camera.fx * p.x() / p.z() + camera.cx, camera.fy * p.y() / p.z() + camera.cy};
}

TriangulationResult TriangulateMultiView(const std::vector<Rigid3d>& camera_from_sfm,
                                         const std::vector<Eigen::Vector2d>& pixels, const PinholeCamera& camera,
                                         const TriangulationOptions& options) {
  TriangulationResult result;
  const size_t n = std::min(camera_from_sfm.size(), pixels.size());
  if (n < 2) return result;
  Eigen::MatrixXd design(2 * n, 4);
  for (size_t k = 0; k < n; ++k) {
    const Eigen::Matrix<double, 3, 4> projection = camera_from_sfm[k].matrix().topRows<3>();
    const Eigen::Vector2d x = Normalized(camera, pixels[k]);
    design.row(2 * k) = x.x() * projection.row(2) - projection.row(0);
    design.row(2 * k + 1) = x.y() * projection.row(2) - projection.row(1);
  }
  const Eigen::JacobiSVD<Eigen::MatrixXd> svd(design, Eigen::ComputeFullV);
  const Eigen::Vector4d homogeneous = svd.matrixV().col(3);
  if (!(std::abs(homogeneous.w()) > 1e-12 * homogeneous.head<3>().norm()) || !homogeneous.allFinite()) {
    result.status = TriangulationStatus::kDegenerate;
    return result;
  }
  result.point = homogeneous.head<3>() / homogeneous.w();
  bool behind = false;
  std::vector<Eigen::Vector3d> centres(n);
  for (size_t k = 0; k < n; ++k) {
    const Eigen::Vector3d p = camera_from_sfm[k] * result.point;
    centres[k] = camera_from_sfm[k].inverse().translation();
    if (!(p.z() > 0.0)) {
      behind = true;
      continue;
    }
    result.max_reprojection_error_px =
        std::max(result.max_reprojection_error_px, (ProjectIdeal(camera, p) - pixels[k]).norm());
  }
  for (size_t a = 0; a < n; ++a) {
    for (size_t b = a + 1; b < n; ++b) {
      result.max_angle_deg = std::max(result.max_angle_deg, RayAngleDeg(result.point, centres[a], centres[b]));
    }
  }
  if (behind) {
    result.status = TriangulationStatus::kBehindCamera;
  } else if (result.max_reprojection_error_px > options.max_reprojection_error_px) {
    result.status = TriangulationStatus::kLargeReprojectionError;
  } else if (result.max_angle_deg < options.min_triangulation_angle_deg) {
    result.status = TriangulationStatus::kSmallAngle;
  } else {
    result.status = TriangulationStatus::kOk;
  }
  return result;
}

bool RelativePoseOptions::Check(std::string* why) const {
  auto fail = [why](const char* message) {
    if (why) *why = message;
    return false;
  };
  if (min_num_points < 5) return fail("relative_pose.min_num_points must be >= 5");
  if (min_num_inliers < 5) return fail("relative_pose.min_num_inliers must be >= 5");
  if (!(ransac_threshold_px > 0.0)) return fail("relative_pose.ransac_threshold_px must be > 0");
  if (!(ransac_confidence > 0.0 && ransac_confidence < 1.0))
    return fail("relative_pose.ransac_confidence must be in (0, 1)");
  if (ransac_max_iterations < 1) return fail("relative_pose.ransac_max_iterations must be >= 1");
  if (!(min_median_parallax_deg >= 0.0)) return fail("relative_pose.min_median_parallax_deg must be >= 0");
  if (!(collinearity_tolerance >= 0.0 && collinearity_tolerance < 1.0))
    return fail("relative_pose.collinearity_tolerance must be in [0, 1)");
  if (!(huber_loss_px > 0.0)) return fail("relative_pose.huber_loss_px must be > 0");
  if (max_refinement_iterations < 0) return fail("relative_pose.max_refinement_iterations must be >= 0");
  return triangulation.Check(why);
}

const char* ToString(RelativePoseStatus status) {
  switch (status) {
    case RelativePoseStatus::kOk:
      return "ok";
    case RelativePoseStatus::kTooFewPoints:
      return "too few points";
    case RelativePoseStatus::kCollinearPoints:
      return "collinear points";
    case RelativePoseStatus::kNoModel:
      return "no essential matrix";
    case RelativePoseStatus::kTooFewInliers:
      return "too few inliers";
    case RelativePoseStatus::kNoParallax:
      return "no parallax";
  }
  return "unknown";
}

std::string RelativePoseResult::BriefReport() const {
  return absl::StrFormat(
      "relative pose: %s, %d points, %d RANSAC inliers, %d inliers, median parallax %.2f deg, rmse %.3f px, "
      "rotation %.3f deg%s",
      ToString(status), num_points, num_ransac_inliers, num_inliers, median_parallax_deg, rmse_px,
      RotationAngleDeg(b_from_a), refined ? ", refined" : "");
}

bool PixelsAreCollinear(const std::vector<Eigen::Vector2d>& pixels, double tolerance) {
  if (pixels.size() < 3) return true;
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  for (const Eigen::Vector2d& p : pixels) mean += p;
  mean /= static_cast<double>(pixels.size());
  Eigen::Matrix2d scatter = Eigen::Matrix2d::Zero();
  for (const Eigen::Vector2d& p : pixels) scatter += (p - mean) * (p - mean).transpose();
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eigen(scatter);
  const double larger = std::sqrt(std::max(0.0, eigen.eigenvalues()(1)));
  const double smaller = std::sqrt(std::max(0.0, eigen.eigenvalues()(0)));
  return !(larger > 0.0) || smaller < tolerance * larger;
}

namespace {

// Triangulates the inliers of `mask` under b_from_a, applies the gates, updates mask/points and
// returns the triangulation angles of the accepted points.
std::vector<double> TriangulateInliers(const std::vector<Eigen::Vector2d>& pixels_a,
                                       const std::vector<Eigen::Vector2d>& pixels_b, const PinholeCamera& camera,
                                       const Rigid3d& b_from_a, const TriangulationOptions& gates,
                                       std::vector<bool>* mask, std::vector<Eigen::Vector3d>* points) {
  // The parallax gate is applied to the set (median), not per point, here: a per-point angle gate
  // would remove exactly the evidence of a pure rotation.
  TriangulationOptions per_point = gates;
  per_point.min_triangulation_angle_deg = 0.0;
  const std::vector<Rigid3d> poses = {Rigid3d::Identity(), b_from_a};
  std::vector<double> angles;
  for (size_t i = 0; i < pixels_a.size(); ++i) {
    if (!(*mask)[i]) continue;
    const TriangulationResult t = TriangulateMultiView(poses, {pixels_a[i], pixels_b[i]}, camera, per_point);
    (*points)[i] = t.point;
    if (!t.ok()) {
      (*mask)[i] = false;
      continue;
    }
    angles.push_back(t.max_angle_deg);
  }
  return angles;
}

}  // namespace

RelativePoseResult EstimateRelativePose(const std::vector<Eigen::Vector2d>& pixels_a,
                                        const std::vector<Eigen::Vector2d>& pixels_b, const PinholeCamera& camera,
                                        const RelativePoseOptions& options) {
  RelativePoseResult result;
  const int n = static_cast<int>(std::min(pixels_a.size(), pixels_b.size()));
  result.num_points = n;
  result.inlier_mask.assign(n, false);
  result.points_in_a.assign(n, Eigen::Vector3d::Zero());
  if (n < options.min_num_points) {
    result.status = RelativePoseStatus::kTooFewPoints;
    return result;
  }
  if (PixelsAreCollinear(pixels_a, options.collinearity_tolerance) ||
      PixelsAreCollinear(pixels_b, options.collinearity_tolerance)) {
    result.status = RelativePoseStatus::kCollinearPoints;
    return result;
  }
  std::vector<cv::Point2d> cv_a(n), cv_b(n);
  for (int i = 0; i < n; ++i) {
    cv_a[i] = cv::Point2d(pixels_a[i].x(), pixels_a[i].y());
    cv_b[i] = cv::Point2d(pixels_b[i].x(), pixels_b[i].y());
  }
  const cv::Matx33d intrinsics(camera.fx, 0, camera.cx, 0, camera.fy, camera.cy, 0, 0, 1);
  cv::Mat ransac_mask;
  cv::Mat essential;
  cv::theRNG().state = options.random_seed;
  try {
    essential = cv::findEssentialMat(cv_a, cv_b, intrinsics, cv::RANSAC, options.ransac_confidence,
                                     options.ransac_threshold_px, options.ransac_max_iterations, ransac_mask);
  } catch (const cv::Exception&) {
    essential.release();
  }
  if (essential.empty() || essential.rows < 3) {
    result.status = RelativePoseStatus::kNoModel;
    return result;
  }
  // Several solutions may be stacked (3k x 3): the first is OpenCV's best.
  const cv::Mat best_essential = essential.rowRange(0, 3).clone();
  result.num_ransac_inliers = cv::countNonZero(ransac_mask);
  cv::Mat rotation_cv, translation_cv;
  cv::Mat pose_mask = ransac_mask.clone();
  try {
    cv::recoverPose(best_essential, cv_a, cv_b, intrinsics, rotation_cv, translation_cv, pose_mask);
  } catch (const cv::Exception&) {
    result.status = RelativePoseStatus::kNoModel;
    return result;
  }
  Eigen::Matrix3d rotation;
  Eigen::Vector3d translation;
  cv::cv2eigen(rotation_cv, rotation);
  cv::cv2eigen(translation_cv, translation);
  if (!(translation.norm() > 0.0)) {
    result.status = RelativePoseStatus::kNoModel;
    return result;
  }
  result.b_from_a.linear() = rotation;
  result.b_from_a.translation() = translation.normalized();
  for (int i = 0; i < n; ++i) result.inlier_mask[i] = pose_mask.at<uchar>(i) != 0;

  // Parallax independent of the (possibly meaningless) translation: the angle between the ray in b
  // and the ray of a rotated into b, over the essential matrix's inliers. Pure rotation gives the
  // noise level (about 0.1 deg at 1 px), whatever t the RANSAC picked.
  std::vector<double> flow_angles;
  for (int i = 0; i < n; ++i) {
    if (ransac_mask.at<uchar>(i) == 0) continue;
    const Eigen::Vector3d ray_a = rotation * Normalized(camera, pixels_a[i]).homogeneous();
    const Eigen::Vector3d ray_b = Normalized(camera, pixels_b[i]).homogeneous();
    flow_angles.push_back(std::atan2(ray_a.cross(ray_b).norm(), ray_a.dot(ray_b)) * kRadToDeg);
  }
  result.median_parallax_deg = Median(flow_angles);
  if (result.median_parallax_deg < options.min_median_parallax_deg) {
    result.status = RelativePoseStatus::kNoParallax;
    return result;
  }

  std::vector<double> angles = TriangulateInliers(pixels_a, pixels_b, camera, result.b_from_a, options.triangulation,
                                                  &result.inlier_mask, &result.points_in_a);
  // LM refinement (two-view bundle adjustment), then every correspondence (not only the RANSAC's
  // inliers, whose threshold is tight) is re-classified by the triangulation gates under the
  // refined pose; two rounds.
  for (int round = 0; options.refine && round < 2; ++round) {
    if (static_cast<int>(angles.size()) < options.min_num_inliers) break;
    std::vector<Rigid3d> poses = {Rigid3d::Identity(), result.b_from_a};
    std::vector<Eigen::Vector3d> points;
    std::vector<BundleObservation> observations;
    for (int i = 0; i < n; ++i) {
      if (!result.inlier_mask[i]) continue;
      const int index = static_cast<int>(points.size());
      points.push_back(result.points_in_a[i]);
      observations.push_back({0, index, pixels_a[i]});
      observations.push_back({1, index, pixels_b[i]});
    }
    BundleAdjustmentOptions ba;
    ba.huber_loss_px = options.huber_loss_px;
    ba.max_num_iterations = options.max_refinement_iterations;
    const BundleAdjustmentReport report = BundleAdjust(observations, camera, {0, 1}, ba, &poses, &points);
    if (!report.success) break;
    result.refined = true;
    result.b_from_a = poses[1];
    result.inlier_mask.assign(n, true);
    angles = TriangulateInliers(pixels_a, pixels_b, camera, result.b_from_a, options.triangulation, &result.inlier_mask,
                                &result.points_in_a);
  }
  result.num_inliers = static_cast<int>(angles.size());
  double squared = 0.0;
  for (int i = 0; i < n; ++i) {
    if (!result.inlier_mask[i]) continue;
    squared += (ProjectIdeal(camera, result.points_in_a[i]) - pixels_a[i]).squaredNorm() +
               (ProjectIdeal(camera, result.b_from_a * result.points_in_a[i]) - pixels_b[i]).squaredNorm();
  }
  result.rmse_px = result.num_inliers > 0 ? std::sqrt(squared / (2.0 * result.num_inliers)) : 0.0;
  if (result.num_inliers < options.min_num_inliers) {
    result.status = RelativePoseStatus::kTooFewInliers;
    return result;
  }
  result.status = RelativePoseStatus::kOk;
  result.success = true;
  return result;
}

}  // namespace rgbd
