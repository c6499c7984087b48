#include "worker/sfm/bundle_adjustment.h"

#include <ceres/ceres.h>
#include <ceres/manifold.h>

#include <cmath>
#include <limits>
#include <memory>

#include "worker/sfm/two_view.h"

namespace rgbd {
namespace {

struct PoseParameters {
  double rotation[3];
  double translation[3];
};

PoseParameters ToParameters(const Rigid3d& camera_from_sfm) {
  PoseParameters p;
  const Eigen::Matrix3d rotation = camera_from_sfm.rotation();
  ceres::RotationMatrixToAngleAxis(ceres::ColumnMajorAdapter3x3(rotation.data()), p.rotation);
  for (int k = 0; k < 3; ++k) p.translation[k] = camera_from_sfm.translation()[k];
  return p;
}

Rigid3d FromParameters(const PoseParameters& p) {
  Eigen::Matrix3d rotation;
  ceres::AngleAxisToRotationMatrix(p.rotation, ceres::ColumnMajorAdapter3x3(rotation.data()));
  Rigid3d pose = Rigid3d::Identity();
  pose.linear() = rotation;
  pose.translation() = Eigen::Vector3d(p.translation[0], p.translation[1], p.translation[2]);
  return pose;
}

double Rmse(const std::vector<BundleObservation>& observations, const PinholeCamera& camera,
            const std::vector<Rigid3d>& poses, const std::vector<Eigen::Vector3d>& points) {
  if (observations.empty()) return 0.0;
  double sum = 0.0;
  for (const BundleObservation& o : observations) {
    const double e = ReprojectionErrorPx(camera, poses[o.camera], points[o.point], o.pixel);
    sum += std::isfinite(e) ? e * e : 1e12;
  }
  return std::sqrt(sum / static_cast<double>(observations.size()));
}

ceres::Solver::Options SolverOptions(const BundleAdjustmentOptions& options, bool schur) {
  ceres::Solver::Options solver;
  solver.minimizer_type = ceres::TRUST_REGION;
  solver.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  solver.linear_solver_type = schur ? ceres::SPARSE_SCHUR : ceres::DENSE_QR;
  solver.max_num_iterations = options.max_num_iterations;
  solver.function_tolerance = options.function_tolerance;
  solver.num_threads = options.num_threads;
  solver.logging_type = ceres::SILENT;
  return solver;
}

}  // namespace

bool BundleAdjustmentOptions::Check(std::string* why) const {
  auto fail = [why](const char* message) {
    if (why) *why = message;
    return false;
  };
  if (!(huber_loss_px > 0.0)) return fail("bundle_adjustment.huber_loss_px must be > 0");
  if (max_num_iterations < 0) return fail("bundle_adjustment.max_num_iterations must be >= 0");
  if (!(function_tolerance > 0.0)) return fail("bundle_adjustment.function_tolerance must be > 0");
  if (num_threads < 1) return fail("bundle_adjustment.num_threads must be >= 1");
  if (!(centre_prior_sigma >= 0.0)) return fail("bundle_adjustment.centre_prior_sigma must be >= 0");
  return true;
}

double ReprojectionErrorPx(const PinholeCamera& camera, const Rigid3d& camera_from_sfm,
                           const Eigen::Vector3d& point_in_sfm, const Eigen::Vector2d& pixel) {
  const Eigen::Vector3d p = camera_from_sfm * point_in_sfm;
  if (!(p.z() > 0.0)) return std::numeric_limits<double>::infinity();
  return (ProjectIdeal(camera, p) - pixel).norm();
}

BundleAdjustmentReport BundleAdjust(const std::vector<BundleObservation>& observations, const PinholeCamera& camera,
                                    const BundleAdjustmentGauge& gauge, const BundleAdjustmentOptions& options,
                                    std::vector<Rigid3d>* camera_from_sfm, std::vector<Eigen::Vector3d>* points,
                                    const std::vector<Eigen::Vector3d>* prior_centres) {
  BundleAdjustmentReport report;
  report.num_residuals = 2 * static_cast<int>(observations.size());
  report.initial_rmse_px = Rmse(observations, camera, *camera_from_sfm, *points);
  if (observations.empty()) {
    report.success = true;
    return report;
  }
  std::vector<PoseParameters> poses(camera_from_sfm->size());
  for (size_t k = 0; k < poses.size(); ++k) poses[k] = ToParameters((*camera_from_sfm)[k]);
  std::vector<Eigen::Vector3d> adjusted = *points;

  ceres::Problem problem;
  for (const BundleObservation& o : observations) {
    problem.AddResidualBlock(ReprojectionError::Create(o.pixel, camera), new ceres::HuberLoss(options.huber_loss_px),
                             poses[o.camera].rotation, poses[o.camera].translation, adjusted[o.point].data());
  }
  const int num_cameras = static_cast<int>(poses.size());
  if (!options.refine_poses) {  // structure only: every camera constant
    for (PoseParameters& pose : poses) {
      if (!problem.HasParameterBlock(pose.rotation)) continue;
      problem.SetParameterBlockConstant(pose.rotation);
      problem.SetParameterBlockConstant(pose.translation);
    }
  } else if (gauge.fixed_camera >= 0 && gauge.fixed_camera < num_cameras &&
             problem.HasParameterBlock(poses[gauge.fixed_camera].rotation)) {
    problem.SetParameterBlockConstant(poses[gauge.fixed_camera].rotation);
    problem.SetParameterBlockConstant(poses[gauge.fixed_camera].translation);
  }
  if (options.refine_poses && gauge.scale_camera >= 0 && gauge.scale_camera < num_cameras &&
      gauge.scale_camera != gauge.fixed_camera && problem.HasParameterBlock(poses[gauge.scale_camera].translation)) {
    const Eigen::Map<const Eigen::Vector3d> t(poses[gauge.scale_camera].translation);
    if (t.norm() > 0.0) problem.SetManifold(poses[gauge.scale_camera].translation, new ceres::SphereManifold<3>());
  }
  if (options.refine_poses && options.centre_prior_sigma > 0.0) {
    for (int k = 0; k < num_cameras; ++k) {
      if (!problem.HasParameterBlock(poses[k].rotation) || problem.IsParameterBlockConstant(poses[k].rotation))
        continue;
      const Rigid3d& seed = (*camera_from_sfm)[k];
      const Eigen::Vector3d centre = prior_centres != nullptr && k < static_cast<int>(prior_centres->size())
                                         ? (*prior_centres)[k]
                                         : Eigen::Vector3d(-(seed.rotation().transpose() * seed.translation()));
      problem.AddResidualBlock(CameraCentrePrior::Create(centre, options.centre_prior_sigma), nullptr,
                               poses[k].rotation, poses[k].translation);
    }
  }
  ceres::Solver::Options solver = SolverOptions(options, true);
  ceres::Solver::Summary summary;
  ceres::Solve(solver, &problem, &summary);
  report.num_iterations = static_cast<int>(summary.iterations.size());
  report.ceres_report = summary.BriefReport();
  report.success = summary.IsSolutionUsable();
  if (!report.success) {
    report.final_rmse_px = report.initial_rmse_px;
    return report;
  }
  for (size_t k = 0; k < poses.size(); ++k) (*camera_from_sfm)[k] = FromParameters(poses[k]);
  *points = adjusted;
  report.final_rmse_px = Rmse(observations, camera, *camera_from_sfm, *points);
  return report;
}

BundleAdjustmentReport RefinePose(const std::vector<Eigen::Vector3d>& points_in_sfm,
                                  const std::vector<Eigen::Vector2d>& pixels, const PinholeCamera& camera,
                                  const BundleAdjustmentOptions& options, Rigid3d* camera_from_sfm) {
  BundleAdjustmentReport report;
  const size_t n = std::min(points_in_sfm.size(), pixels.size());
  std::vector<BundleObservation> observations;
  for (size_t i = 0; i < n; ++i) observations.push_back({0, static_cast<int>(i), pixels[i]});
  std::vector<Rigid3d> poses = {*camera_from_sfm};
  std::vector<Eigen::Vector3d> points(points_in_sfm.begin(), points_in_sfm.begin() + n);
  report.num_residuals = 2 * static_cast<int>(n);
  report.initial_rmse_px = Rmse(observations, camera, poses, points);
  if (n < 3) return report;
  PoseParameters pose = ToParameters(*camera_from_sfm);
  ceres::Problem problem;
  for (size_t i = 0; i < n; ++i) {
    problem.AddResidualBlock(ReprojectionError::Create(pixels[i], camera), new ceres::HuberLoss(options.huber_loss_px),
                             pose.rotation, pose.translation, points[i].data());
    problem.SetParameterBlockConstant(points[i].data());
  }
  ceres::Solver::Summary summary;
  ceres::Solve(SolverOptions(options, false), &problem, &summary);
  report.num_iterations = static_cast<int>(summary.iterations.size());
  report.ceres_report = summary.BriefReport();
  report.success = summary.IsSolutionUsable();
  if (!report.success) {
    report.final_rmse_px = report.initial_rmse_px;
    return report;
  }
  *camera_from_sfm = FromParameters(pose);
  poses[0] = *camera_from_sfm;
  report.final_rmse_px = Rmse(observations, camera, poses, points);
  return report;
}

}  // namespace rgbd
