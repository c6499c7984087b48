#include "worker/calibration/camera_calibration.h"

#include <cmath>
#include <limits>
#include <memory>
#include <utility>

#include <ceres/ceres.h>
#include <ceres/rotation.h>
#include <Eigen/Geometry>
#include <Eigen/SVD>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "common/util/status_macros.h"
#include "worker/calibration/homography.h"
#include "worker/calibration/reprojection_error.h"

namespace rgbd::calibration {
namespace {

using Pose6 = std::array<double, 6>;  // angle-axis (3) + translation (3), see reprojection_error.h

Pose6 ToPose6(const Rigid3d& transform) {
  Pose6 pose;
  const Eigen::Matrix3d rotation = transform.linear();
  ceres::RotationMatrixToAngleAxis(ceres::ColumnMajorAdapter3x3(rotation.data()), pose.data());
  pose[3] = transform.translation().x();
  pose[4] = transform.translation().y();
  pose[5] = transform.translation().z();
  return pose;
}

Rigid3d FromPose6(const Pose6& pose) {
  Eigen::Matrix3d rotation;
  ceres::AngleAxisToRotationMatrix(pose.data(), ceres::ColumnMajorAdapter3x3(rotation.data()));
  Rigid3d transform = Rigid3d::Identity();
  transform.linear() = rotation;
  transform.translation() = Eigen::Vector3d(pose[3], pose[4], pose[5]);
  return transform;
}

// The refined parameters of one camera, in the layout of reprojection_error.h.
struct CameraBlocks {
  std::array<double, 4> intrinsics{};  // fx, fy, cx, cy
  std::array<double, 5> distortion{};  // k1, k2, p1, p2, k3
};

CameraBlocks BlocksFromIntrinsics(const PinholeIntrinsics& k) {
  CameraBlocks blocks;
  blocks.intrinsics = {k.fx, k.fy, k.cx, k.cy};
  return blocks;
}

PinholeCamera CameraFromBlocks(const CameraBlocks& blocks, int width, int height) {
  PinholeCamera camera;
  camera.width = width;
  camera.height = height;
  camera.fx = blocks.intrinsics[0];
  camera.fy = blocks.intrinsics[1];
  camera.cx = blocks.intrinsics[2];
  camera.cy = blocks.intrinsics[3];
  for (int i = 0; i < 5; ++i) camera.distortion[i] = blocks.distortion[i];
  return camera;
}

Eigen::Vector2d ProjectCorner(const CameraBlocks& blocks, const Rigid3d& camera_from_board,
                              const Eigen::Vector3d& point_in_board) {
  const Eigen::Vector3d point_in_camera = camera_from_board * point_in_board;
  Eigen::Vector2d pixel;
  ProjectWithDistortion(blocks.intrinsics.data(), blocks.distortion.data(), point_in_camera.data(), pixel.data());
  return pixel;
}

// Sum of squared pixel errors of one view.
double ViewSquaredError(const CameraBlocks& blocks, const Rigid3d& camera_from_board,
                        const std::vector<Eigen::Vector3d>& corners_in_board,
                        const std::vector<Eigen::Vector2d>& pixels) {
  double sum = 0.0;
  for (size_t j = 0; j < pixels.size(); ++j) {
    sum += (ProjectCorner(blocks, camera_from_board, corners_in_board[j]) - pixels[j]).squaredNorm();
  }
  return sum;
}

// Holds the distortion coefficients the options do not estimate. Returns the number of free ones.
int ConfigureDistortion(ceres::Problem* problem, double* distortion, const CalibrationOptions& options) {
  std::vector<int> held;
  if (!options.estimate_tangential) {
    held.push_back(2);
    held.push_back(3);
  }
  if (!options.estimate_k3) held.push_back(4);
  if (!held.empty()) problem->SetManifold(distortion, new ceres::SubsetManifold(5, held));
  return 5 - static_cast<int>(held.size());
}

ceres::Solver::Options SolverOptions(const CalibrationOptions& options) {
  ceres::Solver::Options solver;
  solver.minimizer_type = ceres::TRUST_REGION;
  solver.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  solver.linear_solver_type = ceres::DENSE_SCHUR;
  solver.max_num_iterations = options.max_iterations;
  solver.function_tolerance = options.function_tolerance;
  solver.parameter_tolerance = options.parameter_tolerance;
  solver.gradient_tolerance = 1e-14;
  solver.num_threads = options.num_threads;
  solver.logging_type = ceres::SILENT;
  return solver;
}

// sigma^2 (J^T J)^-1 diagonal for the given blocks (each block's ambient size in `sizes`).
// Returns false when the covariance is singular.
bool CovarianceStdDevs(ceres::Problem* problem, const std::vector<const double*>& blocks,
                       const std::vector<int>& sizes, double sigma_squared, int num_threads,
                       std::vector<std::vector<double>>* std_devs) {
  ceres::Covariance::Options covariance_options;
  covariance_options.num_threads = num_threads;
  covariance_options.algorithm_type = ceres::DENSE_SVD;
  ceres::Covariance covariance(covariance_options);
  std::vector<std::pair<const double*, const double*>> pairs;
  for (const double* block : blocks) pairs.emplace_back(block, block);
  if (!covariance.Compute(pairs, problem)) return false;
  std_devs->clear();
  for (size_t b = 0; b < blocks.size(); ++b) {
    const int n = sizes[b];
    std::vector<double> matrix(n * n);
    if (!covariance.GetCovarianceBlock(blocks[b], blocks[b], matrix.data())) return false;
    std::vector<double> diagonal(n);
    for (int i = 0; i < n; ++i) diagonal[i] = std::sqrt(std::max(0.0, matrix[i * n + i] * sigma_squared));
    std_devs->push_back(std::move(diagonal));
  }
  return true;
}

void FillCameraStdDev(const std::vector<double>& intrinsics_std, const std::vector<double>& distortion_std,
                      std::array<double, kNumCameraParameters>* std_dev) {
  for (int i = 0; i < 4; ++i) (*std_dev)[i] = intrinsics_std[i];
  (*std_dev)[kK1] = distortion_std[0];
  (*std_dev)[kK2] = distortion_std[1];
  (*std_dev)[kP1] = distortion_std[2];
  (*std_dev)[kP2] = distortion_std[3];
  (*std_dev)[kK3] = distortion_std[4];
}

// Steps 1-3 of the method for one camera: homographies (eq. 4-5), closed-form K (eq. 6), poses.
struct CameraInitialization {
  PinholeIntrinsics intrinsics;
  std::vector<int> views;
  std::vector<Rigid3d> camera_from_board;  // per used view
};

absl::StatusOr<CameraInitialization> InitializeCamera(const BoardGeometry& board,
                                                      const std::vector<std::vector<Eigen::Vector2d>>& views,
                                                      int width, int height, int min_views) {
  std::vector<Eigen::Vector2d> board_xy;
  for (const Eigen::Vector3d& p : board.CornersInBoard()) board_xy.push_back(p.head<2>());
  CameraInitialization init;
  std::vector<Eigen::Matrix3d> homographies;
  for (size_t i = 0; i < views.size(); ++i) {
    if (views[i].empty()) continue;
    if (static_cast<int>(views[i].size()) != board.NumCorners()) {
      return absl::InvalidArgumentError(
          absl::StrCat("view ", i, " has ", views[i].size(), " corners, the board has ", board.NumCorners()));
    }
    ASSIGN_OR_RETURN(const Eigen::Matrix3d homography, EstimateHomographyDlt(board_xy, views[i]));
    homographies.push_back(homography);
    init.views.push_back(static_cast<int>(i));
  }
  if (static_cast<int>(init.views.size()) < min_views) {
    return absl::FailedPreconditionError(absl::StrCat("calibration needs at least ", min_views,
                                                      " views with the board found, got ", init.views.size()));
  }
  ASSIGN_OR_RETURN(init.intrinsics, IntrinsicsFromHomographies(homographies, width, height));
  for (const Eigen::Matrix3d& homography : homographies) {
    init.camera_from_board.push_back(CameraFromBoardFromHomography(homography, init.intrinsics));
  }
  return init;
}

double Rms(double squared_error, int count) { return count > 0 ? std::sqrt(squared_error / count) : 0.0; }

// Fills rms, per-view rms and poses of a camera's result.
void FillResiduals(const BoardGeometry& board, const std::vector<std::vector<Eigen::Vector2d>>& views,
                   const CameraBlocks& blocks, CameraCalibrationResult* result) {
  const std::vector<Eigen::Vector3d> corners = board.CornersInBoard();
  double total = 0.0;
  result->num_corners = 0;
  result->view_rms_px.clear();
  for (size_t k = 0; k < result->views.size(); ++k) {
    const std::vector<Eigen::Vector2d>& pixels = views[result->views[k]];
    const double error = ViewSquaredError(blocks, result->camera_from_board[k], corners, pixels);
    result->view_rms_px.push_back(Rms(error, static_cast<int>(pixels.size())));
    total += error;
    result->num_corners += static_cast<int>(pixels.size());
  }
  result->rms_px = Rms(total, result->num_corners);
}

std::string CameraReport(const CameraCalibrationResult& r) {
  std::string text = absl::StrFormat("%d views, %d corners, rms %.4f px (initial %.3f px), sigma %.4f px, %d iterations\n",
                                     static_cast<int>(r.views.size()), r.num_corners, r.rms_px, r.initial_rms_px,
                                     r.sigma_px, r.iterations);
  const double values[kNumCameraParameters] = {r.camera.fx,            r.camera.fy,           r.camera.cx,
                                               r.camera.cy,            r.camera.distortion[0], r.camera.distortion[1],
                                               r.camera.distortion[2], r.camera.distortion[3], r.camera.distortion[4]};
  for (int i = 0; i < kNumCameraParameters; ++i) {
    absl::StrAppendFormat(&text, "  %-2s = %12.6f +- %.6f\n", CameraParameterName(i), values[i], r.std_dev[i]);
  }
  return text;
}

}  // namespace

bool CalibrationOptions::Check(std::string* error) const {
  if (min_views < 2) {
    *error = "calibration: min_views must be >= 2";
    return false;
  }
  if (max_iterations < 1 || !(function_tolerance > 0) || !(parameter_tolerance > 0) || !(corner_sigma_px > 0) ||
      num_threads < 1) {
    *error = "calibration: iterations, tolerances, corner sigma and threads must be positive";
    return false;
  }
  return true;
}

const char* CameraParameterName(int parameter) {
  static const char* const kNames[kNumCameraParameters] = {"fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"};
  return parameter >= 0 && parameter < kNumCameraParameters ? kNames[parameter] : "?";
}

std::string CameraCalibrationResult::BriefReport() const { return CameraReport(*this); }

std::string StereoCalibrationResult::BriefReport() const {
  std::string text = absl::StrFormat("stereo: %d common views, rms %.4f px over both cameras, sigma %.4f px, %d iterations\n",
                                     num_common_views, rms_px, sigma_px, iterations);
  absl::StrAppend(&text, "first camera:\n", first.BriefReport(), "second camera:\n", second.BriefReport());
  const Pose6 pose = ToPose6(first_from_second);
  const char* names[6] = {"rx", "ry", "rz", "tx", "ty", "tz"};
  absl::StrAppend(&text, "first_from_second (angle-axis rad, translation board units):\n");
  for (int i = 0; i < 6; ++i) {
    absl::StrAppendFormat(&text, "  %s = %12.6f +- %.6f\n", names[i], pose[i], relative_pose_std_dev[i]);
  }
  return text;
}

absl::StatusOr<CameraCalibrationResult> CalibrateCamera(const BoardGeometry& board,
                                                        const std::vector<std::vector<Eigen::Vector2d>>& views,
                                                        int image_width, int image_height,
                                                        const CalibrationOptions& options) {
  std::string error;
  if (!board.Check(&error) || !options.Check(&error)) return absl::InvalidArgumentError(error);
  ASSIGN_OR_RETURN(const CameraInitialization init,
                   InitializeCamera(board, views, image_width, image_height, options.min_views));

  CameraCalibrationResult result;
  result.initial = init.intrinsics;
  result.views = init.views;
  result.camera_from_board = init.camera_from_board;
  CameraBlocks blocks = BlocksFromIntrinsics(init.intrinsics);
  FillResiduals(board, views, blocks, &result);
  result.initial_rms_px = result.rms_px;

  // Eq. 7 for one camera: every corner of every used view.
  const std::vector<Eigen::Vector3d> corners = board.CornersInBoard();
  std::vector<Pose6> poses;
  for (const Rigid3d& pose : init.camera_from_board) poses.push_back(ToPose6(pose));
  ceres::Problem problem;
  const double sqrt_information = 1.0 / options.corner_sigma_px;
  for (size_t k = 0; k < init.views.size(); ++k) {
    const std::vector<Eigen::Vector2d>& pixels = views[init.views[k]];
    for (size_t j = 0; j < pixels.size(); ++j) {
      problem.AddResidualBlock(BoardReprojectionError::Create(pixels[j], corners[j], sqrt_information), nullptr,
                               blocks.intrinsics.data(), blocks.distortion.data(), poses[k].data());
    }
  }
  const int free_distortion = ConfigureDistortion(&problem, blocks.distortion.data(), options);
  ceres::Solver::Summary summary;
  ceres::Solve(SolverOptions(options), &problem, &summary);
  if (!summary.IsSolutionUsable()) {
    return absl::InternalError(absl::StrCat("calibration solve failed: ", summary.BriefReport()));
  }
  result.iterations = static_cast<int>(summary.iterations.size()) - 1;
  result.camera = CameraFromBlocks(blocks, image_width, image_height);
  for (size_t k = 0; k < poses.size(); ++k) result.camera_from_board[k] = FromPose6(poses[k]);
  FillResiduals(board, views, blocks, &result);

  const int num_residuals = 2 * result.num_corners;
  const int num_free = 4 + free_distortion + 6 * static_cast<int>(poses.size());
  const double sigma_squared =
      num_residuals > num_free ? (result.rms_px * result.rms_px * result.num_corners) / (num_residuals - num_free) : 0;
  // sigma is in units of the whitened residual; convert back to pixels.
  result.sigma_px = std::sqrt(sigma_squared);
  result.std_dev.fill(std::numeric_limits<double>::quiet_NaN());
  if (options.compute_covariance) {
    std::vector<std::vector<double>> std_devs;
    // (J^T J)^-1 of the whitened problem is the covariance for sigma = corner_sigma_px; rescale
    // it by the estimated whitened variance.
    const double whitened_variance = sigma_squared * sqrt_information * sqrt_information;
    result.covariance_ok = CovarianceStdDevs(&problem, {blocks.intrinsics.data(), blocks.distortion.data()}, {4, 5},
                                             whitened_variance, options.num_threads, &std_devs);
    if (result.covariance_ok) FillCameraStdDev(std_devs[0], std_devs[1], &result.std_dev);
  }
  return result;
}

absl::StatusOr<StereoCalibrationResult> CalibrateStereo(
    const BoardGeometry& board, const std::vector<std::vector<Eigen::Vector2d>>& first_views, int first_width,
    int first_height, const std::vector<std::vector<Eigen::Vector2d>>& second_views, int second_width,
    int second_height, const CalibrationOptions& options) {
  std::string error;
  if (!board.Check(&error) || !options.Check(&error)) return absl::InvalidArgumentError(error);
  if (first_views.size() != second_views.size()) {
    return absl::InvalidArgumentError(absl::StrCat("stereo calibration: ", first_views.size(), " views of the first camera but ",
                                                   second_views.size(), " of the second; they must pair up"));
  }
  CalibrationOptions single = options;
  single.compute_covariance = false;
  ASSIGN_OR_RETURN(CameraCalibrationResult first,
                   CalibrateCamera(board, first_views, first_width, first_height, single));
  ASSIGN_OR_RETURN(CameraCalibrationResult second,
                   CalibrateCamera(board, second_views, second_width, second_height, single));

  // Initial relative pose: the chordal mean of first_from_board * second_from_board^-1 over the
  // views both cameras saw.
  const int num_views = static_cast<int>(first_views.size());
  std::vector<int> first_slot(num_views, -1), second_slot(num_views, -1);
  for (size_t k = 0; k < first.views.size(); ++k) first_slot[first.views[k]] = static_cast<int>(k);
  for (size_t k = 0; k < second.views.size(); ++k) second_slot[second.views[k]] = static_cast<int>(k);
  Eigen::Matrix3d rotation_sum = Eigen::Matrix3d::Zero();
  Eigen::Vector3d translation_sum = Eigen::Vector3d::Zero();
  int common = 0;
  for (int i = 0; i < num_views; ++i) {
    if (first_slot[i] < 0 || second_slot[i] < 0) continue;
    const Rigid3d first_from_second =
        first.camera_from_board[first_slot[i]] * second.camera_from_board[second_slot[i]].inverse();
    rotation_sum += first_from_second.linear();
    translation_sum += first_from_second.translation();
    ++common;
  }
  if (common == 0) return absl::FailedPreconditionError("stereo calibration: no view where both cameras see the board");
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(rotation_sum, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d mean_rotation = svd.matrixU() * svd.matrixV().transpose();
  if (mean_rotation.determinant() < 0) {
    Eigen::Matrix3d u = svd.matrixU();
    u.col(2) = -u.col(2);
    mean_rotation = u * svd.matrixV().transpose();
  }
  Rigid3d first_from_second = Rigid3d::Identity();
  first_from_second.linear() = mean_rotation;
  first_from_second.translation() = translation_sum / common;

  // Board poses in the second camera's frame for every view either camera saw.
  std::vector<Pose6> second_from_board(num_views);
  std::vector<bool> seen(num_views, false);
  for (int i = 0; i < num_views; ++i) {
    if (second_slot[i] >= 0) {
      second_from_board[i] = ToPose6(second.camera_from_board[second_slot[i]]);
    } else if (first_slot[i] >= 0) {
      second_from_board[i] = ToPose6(first_from_second.inverse() * first.camera_from_board[first_slot[i]]);
    }
    seen[i] = first_slot[i] >= 0 || second_slot[i] >= 0;
  }

  CameraBlocks first_blocks;
  first_blocks.intrinsics = {first.camera.fx, first.camera.fy, first.camera.cx, first.camera.cy};
  for (int i = 0; i < 5; ++i) first_blocks.distortion[i] = first.camera.distortion[i];
  CameraBlocks second_blocks;
  second_blocks.intrinsics = {second.camera.fx, second.camera.fy, second.camera.cx, second.camera.cy};
  for (int i = 0; i < 5; ++i) second_blocks.distortion[i] = second.camera.distortion[i];
  Pose6 relative = ToPose6(first_from_second);

  // Eq. 7 with both terms: the second camera sees the board directly, the first through the rig.
  const std::vector<Eigen::Vector3d> corners = board.CornersInBoard();
  const double sqrt_information = 1.0 / options.corner_sigma_px;
  ceres::Problem problem;
  int num_corners = 0;
  int num_pose_blocks = 0;
  for (int i = 0; i < num_views; ++i) {
    if (!seen[i]) continue;
    ++num_pose_blocks;
    for (size_t j = 0; j < second_views[i].size(); ++j) {
      problem.AddResidualBlock(BoardReprojectionError::Create(second_views[i][j], corners[j], sqrt_information),
                               nullptr, second_blocks.intrinsics.data(), second_blocks.distortion.data(),
                               second_from_board[i].data());
      ++num_corners;
    }
    for (size_t j = 0; j < first_views[i].size(); ++j) {
      problem.AddResidualBlock(RigReprojectionError::Create(first_views[i][j], corners[j], sqrt_information), nullptr,
                               first_blocks.intrinsics.data(), first_blocks.distortion.data(),
                               second_from_board[i].data(), relative.data());
      ++num_corners;
    }
  }
  const int free_first = ConfigureDistortion(&problem, first_blocks.distortion.data(), options);
  const int free_second = ConfigureDistortion(&problem, second_blocks.distortion.data(), options);
  ceres::Solver::Summary summary;
  ceres::Solve(SolverOptions(options), &problem, &summary);
  if (!summary.IsSolutionUsable()) {
    return absl::InternalError(absl::StrCat("stereo calibration solve failed: ", summary.BriefReport()));
  }

  StereoCalibrationResult result;
  result.first_from_second = FromPose6(relative);
  result.num_common_views = common;
  result.iterations = static_cast<int>(summary.iterations.size()) - 1;
  result.first = std::move(first);
  result.second = std::move(second);
  result.first.camera = CameraFromBlocks(first_blocks, first_width, first_height);
  result.second.camera = CameraFromBlocks(second_blocks, second_width, second_height);
  for (int i = 0; i < num_views; ++i) {
    if (second_slot[i] >= 0) result.second.camera_from_board[second_slot[i]] = FromPose6(second_from_board[i]);
    if (first_slot[i] >= 0) {
      result.first.camera_from_board[first_slot[i]] = result.first_from_second * FromPose6(second_from_board[i]);
    }
  }
  FillResiduals(board, first_views, first_blocks, &result.first);
  FillResiduals(board, second_views, second_blocks, &result.second);
  result.first.iterations = result.second.iterations = result.iterations;
  const double total_squared = result.first.rms_px * result.first.rms_px * result.first.num_corners +
                               result.second.rms_px * result.second.rms_px * result.second.num_corners;
  result.rms_px = Rms(total_squared, num_corners);
  const int num_residuals = 2 * num_corners;
  const int num_free = 8 + free_first + free_second + 6 * num_pose_blocks + 6;
  const double sigma_squared = num_residuals > num_free ? total_squared / (num_residuals - num_free) : 0.0;
  result.sigma_px = std::sqrt(sigma_squared);
  result.first.sigma_px = result.second.sigma_px = result.sigma_px;
  result.first.std_dev.fill(std::numeric_limits<double>::quiet_NaN());
  result.second.std_dev.fill(std::numeric_limits<double>::quiet_NaN());
  result.relative_pose_std_dev.fill(std::numeric_limits<double>::quiet_NaN());
  if (options.compute_covariance) {
    std::vector<std::vector<double>> std_devs;
    const double whitened_variance = sigma_squared * sqrt_information * sqrt_information;
    result.covariance_ok = CovarianceStdDevs(
        &problem,
        {first_blocks.intrinsics.data(), first_blocks.distortion.data(), second_blocks.intrinsics.data(),
         second_blocks.distortion.data(), relative.data()},
        {4, 5, 4, 5, 6}, whitened_variance, options.num_threads, &std_devs);
    if (result.covariance_ok) {
      FillCameraStdDev(std_devs[0], std_devs[1], &result.first.std_dev);
      FillCameraStdDev(std_devs[2], std_devs[3], &result.second.std_dev);
      for (int i = 0; i < 6; ++i) result.relative_pose_std_dev[i] = std_devs[4][i];
    }
    result.first.covariance_ok = result.second.covariance_ok = result.covariance_ok;
  }
  return result;
}

}  // namespace rgbd::calibration
