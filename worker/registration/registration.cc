#include "worker/registration/registration.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>
#include <utility>

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "common/util/status_macros.h"
#include "worker/estimators/ransac.h"

namespace rgbd {
namespace {

bool Fail(std::string* why, const std::string& reason) {
  if (why != nullptr) *why = reason;
  return false;
}

absl::Status CheckOptions(bool ok, const std::string& why) {
  return ok ? absl::OkStatus() : absl::InvalidArgumentError(why);
}

absl::Status CheckPairs(const std::vector<Eigen::Vector3d>& sfm_points,
                        const std::vector<Eigen::Vector3d>& depth_points, size_t min_pairs) {
  if (sfm_points.size() != depth_points.size()) {
    return absl::InvalidArgumentError(absl::StrCat("control points: ", sfm_points.size(), " RGB points but ",
                                                   depth_points.size(), " depth points"));
  }
  if (sfm_points.size() < min_pairs) {
    return absl::InvalidArgumentError(
        absl::StrCat("control points: ", sfm_points.size(), " pairs, at least ", min_pairs, " needed"));
  }
  for (size_t i = 0; i < sfm_points.size(); ++i) {
    if (!sfm_points[i].allFinite() || !depth_points[i].allFinite()) {
      return absl::InvalidArgumentError(absl::StrCat("control points: pair ", i, " is not finite"));
    }
  }
  return absl::OkStatus();
}

double Median(std::vector<double> values) {
  const size_t mid = values.size() / 2;
  std::nth_element(values.begin(), values.begin() + mid, values.end());
  double median = values[mid];
  if (values.size() % 2 == 0) median = 0.5 * (median + *std::max_element(values.begin(), values.begin() + mid));
  return median;
}

double RmsAbout(const std::vector<double>& values, double centre) {
  double sum = 0.0;
  for (double v : values) sum += (v - centre) * (v - centre);
  return values.empty() ? 0.0 : std::sqrt(sum / values.size());
}

double Mean(const std::vector<double>& values) {
  return values.empty() ? 0.0 : std::accumulate(values.begin(), values.end(), 0.0) / values.size();
}

// RANSAC estimator of one scale value from distance pairs: X = RGB-model distance, Y = depth
// distance; the model is the mean of the ratios Y / X (the paper's S_c for a 5-value sample), the
// residual |Y / X - S_c| / S_c (relative, so the threshold is a fraction).
struct ScaleRatioEstimator {
  using X_t = double;
  using Y_t = double;
  using M_t = double;
  static constexpr int kMinNumSamples = 1;
  static std::vector<double> Estimate(const std::vector<double>& sfm_distances,
                                      const std::vector<double>& depth_distances) {
    double sum = 0.0;
    for (size_t i = 0; i < sfm_distances.size(); ++i) sum += depth_distances[i] / sfm_distances[i];
    const double mean = sum / static_cast<double>(sfm_distances.size());
    if (!(mean > 0.0)) return {};
    return {mean};
  }
  static void Residuals(const std::vector<double>& sfm_distances, const std::vector<double>& depth_distances,
                        double scale, std::vector<double>* residuals) {
    residuals->resize(sfm_distances.size());
    for (size_t i = 0; i < sfm_distances.size(); ++i) {
      (*residuals)[i] = std::abs(depth_distances[i] / sfm_distances[i] - scale) / scale;
    }
  }
};

double InlierRmse(const Sim3d& depthworld_from_sfm, const std::vector<Eigen::Vector3d>& sfm_points,
                  const std::vector<Eigen::Vector3d>& depth_points, const std::vector<bool>& mask) {
  double sum = 0.0;
  int count = 0;
  for (size_t i = 0; i < sfm_points.size(); ++i) {
    if (!mask[i]) continue;
    sum += (depth_points[i] - depthworld_from_sfm * sfm_points[i]).squaredNorm();
    ++count;
  }
  return count > 0 ? std::sqrt(sum / count) : 0.0;
}

// One control pair of the robust similarity refinement:
//   residual = exp(log_scale) * R(angle_axis) * point_in_sfm + translation - point_in_depthworld
// (3 residuals, metres), parameters angle_axis[3], translation[3], log_scale[1].
class SimilarityPointError {
 public:
  SimilarityPointError(const Eigen::Vector3d& point_in_sfm, const Eigen::Vector3d& point_in_depthworld)
      : point_in_sfm_(point_in_sfm), point_in_depthworld_(point_in_depthworld) {}

  template <typename T>
  bool operator()(const T* angle_axis, const T* translation, const T* log_scale, T* residual) const {
    const T point[3] = {T(point_in_sfm_.x()), T(point_in_sfm_.y()), T(point_in_sfm_.z())};
    T rotated[3];
    ceres::AngleAxisRotatePoint(angle_axis, point, rotated);
    const T scale = exp(log_scale[0]);
    for (int k = 0; k < 3; ++k) residual[k] = scale * rotated[k] + translation[k] - T(point_in_depthworld_(k));
    return true;
  }

  static ceres::CostFunction* Create(const Eigen::Vector3d& point_in_sfm, const Eigen::Vector3d& point_in_depthworld) {
    return new ceres::AutoDiffCostFunction<SimilarityPointError, 3, 3, 3, 1>(
        new SimilarityPointError(point_in_sfm, point_in_depthworld));
  }

 private:
  const Eigen::Vector3d point_in_sfm_;
  const Eigen::Vector3d point_in_depthworld_;
};

std::string SimString(const Sim3d& sim) {
  const Eigen::AngleAxisd angle_axis(sim.rotation);
  return absl::StrFormat("S=%.8f rot=%.5f deg axis=(%.4f %.4f %.4f) t=(%.5f %.5f %.5f)", sim.scale,
                         angle_axis.angle() * 180.0 / M_PI, angle_axis.axis().x(), angle_axis.axis().y(),
                         angle_axis.axis().z(), sim.translation.x(), sim.translation.y(), sim.translation.z());
}

}  // namespace

// ---------------------------------------------------------------------------------------------

bool ScaleOptions::Check(std::string* why) const {
  if (max_num_pairs < 1) return Fail(why, "ScaleOptions.max_num_pairs must be >= 1");
  if (!(min_pair_distance_fraction >= 0.0 && min_pair_distance_fraction < 1.0))
    return Fail(why, "ScaleOptions.min_pair_distance_fraction must lie in [0, 1)");
  if (!(pauta_factor > 0.0)) return Fail(why, "ScaleOptions.pauta_factor must be > 0");
  if (max_pauta_rounds < 0) return Fail(why, "ScaleOptions.max_pauta_rounds must be >= 0");
  if (sample_size < 1) return Fail(why, "ScaleOptions.sample_size must be >= 1");
  if (!(max_relative_error > 0.0)) return Fail(why, "ScaleOptions.max_relative_error must be > 0");
  if (!(confidence > 0.0 && confidence < 1.0)) return Fail(why, "ScaleOptions.confidence must lie in (0, 1)");
  if (max_num_trials < 1 || min_num_trials < 0 || min_num_trials > max_num_trials)
    return Fail(why, "ScaleOptions: need 0 <= min_num_trials <= max_num_trials, max_num_trials >= 1");
  return true;
}

std::string ScaleReport::BriefReport() const {
  return absl::StrFormat(
      "scale %s: S=%.8f from %d points, %d ratios (median %.6f, sigma %.6f, %d after Pauta), RANSAC %d trials "
      "threshold %.4f%% -> %d inliers, %d averaged (sigma %.6f)",
      success ? "ok" : "FAILED", scale, num_points, num_ratios, median, sigma, num_after_pauta, num_trials,
      100.0 * inlier_threshold_relative, num_ransac_inliers, num_inliers, inlier_sigma);
}

absl::StatusOr<ScaleReport> EstimateScaleRobust(const std::vector<Eigen::Vector3d>& sfm_points,
                                                const std::vector<Eigen::Vector3d>& depth_points,
                                                const ScaleOptions& options) {
  std::string why;
  RETURN_IF_ERROR(CheckOptions(options.Check(&why), why));
  RETURN_IF_ERROR(CheckPairs(sfm_points, depth_points, 3));
  ScaleReport report;
  const int n = static_cast<int>(sfm_points.size());
  report.num_points = n;

  // Steps 1-5: the ratio set F_s (eq. 14) over all pairs or a bounded random subset.
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  for (const auto& p : sfm_points) centroid += p;
  centroid /= n;
  double spread = 0.0;
  for (const auto& p : sfm_points) spread += (p - centroid).squaredNorm();
  spread = std::sqrt(spread / n);
  if (!(spread > 0.0)) return absl::InvalidArgumentError("scale: all RGB control points coincide");
  const double min_distance = options.min_pair_distance_fraction * spread;

  std::vector<double> sfm_distances, depth_distances;
  auto add_pair = [&](int i, int j) {
    const double d_sfm = (sfm_points[i] - sfm_points[j]).norm();
    if (!(d_sfm > min_distance) || d_sfm <= 0.0) return;
    sfm_distances.push_back(d_sfm);
    depth_distances.push_back((depth_points[i] - depth_points[j]).norm());
  };
  const int64_t all_pairs = static_cast<int64_t>(n) * (n - 1) / 2;
  std::mt19937_64 rng(options.random_seed);
  if (all_pairs <= options.max_num_pairs) {
    for (int i = 0; i < n; ++i)
      for (int j = i + 1; j < n; ++j) add_pair(i, j);
  } else {
    std::uniform_int_distribution<int> pick(0, n - 1);
    for (int k = 0; k < options.max_num_pairs; ++k) {
      const int i = pick(rng);
      int j = pick(rng);
      while (j == i) j = pick(rng);
      add_pair(i, j);
    }
  }
  report.num_ratios = static_cast<int>(sfm_distances.size());
  if (report.num_ratios < 1) {
    return absl::InvalidArgumentError("scale: no pair of RGB control points is far enough apart");
  }
  // Few control points (3 give 3 ratios): samples of all of them.
  const int sample_size = std::min(options.sample_size, report.num_ratios);
  std::vector<double> ratios(sfm_distances.size());
  for (size_t k = 0; k < ratios.size(); ++k) ratios[k] = depth_distances[k] / sfm_distances[k];
  if (*std::max_element(ratios.begin(), ratios.end()) <= 0.0) {
    return absl::InvalidArgumentError("scale: every distance ratio is zero (the depth control points coincide)");
  }

  // Step 6 and eq. 15: median and RMS about it; Pauta rounds drop |S_i - median| >= 3 sigma.
  std::vector<int> kept(ratios.size());
  std::iota(kept.begin(), kept.end(), 0);
  auto kept_values = [&](const std::vector<int>& index) {
    std::vector<double> values;
    values.reserve(index.size());
    for (int k : index) values.push_back(ratios[k]);
    return values;
  };
  double median = Median(ratios);
  double sigma = RmsAbout(ratios, median);
  for (int round = 0; round < options.max_pauta_rounds && sigma > 0.0; ++round) {
    std::vector<int> survivors;
    for (int k : kept) {
      if (std::abs(ratios[k] - median) < options.pauta_factor * sigma) survivors.push_back(k);
    }
    if (survivors.size() == kept.size() || static_cast<int>(survivors.size()) < sample_size) break;
    kept = std::move(survivors);
    const std::vector<double> values = kept_values(kept);
    median = Median(values);
    sigma = RmsAbout(values, median);
  }
  report.median = median;
  report.sigma = sigma;
  report.num_after_pauta = static_cast<int>(kept.size());
  if (!(median > 0.0)) {
    return absl::InvalidArgumentError("scale: the median distance ratio is zero (depth control points coincide)");
  }

  // Steps 7-21: RANSAC over sample_size-value subsets; inlier |S_i - S_c| < min(3 sigma, cap * S_c).
  std::vector<double> kept_sfm, kept_depth;
  for (int k : kept) {
    kept_sfm.push_back(sfm_distances[k]);
    kept_depth.push_back(depth_distances[k]);
  }
  std::vector<int> inliers;
  if (sigma > 0.0) {
    RansacOptions ransac_options;
    ransac_options.max_error = std::min(options.pauta_factor * sigma / median, options.max_relative_error);
    ransac_options.confidence = options.confidence;
    ransac_options.min_num_trials = options.min_num_trials;
    ransac_options.max_num_trials = options.max_num_trials;
    ransac_options.sample_size = sample_size;
    ransac_options.random_seed = options.random_seed + 1;
    report.inlier_threshold_relative = ransac_options.max_error;
    const auto ransac = RANSAC<ScaleRatioEstimator>(ransac_options).Estimate(kept_sfm, kept_depth);
    report.num_trials = ransac.num_trials;
    report.num_ransac_inliers = ransac.num_inliers;
    if (!ransac.success) return absl::FailedPreconditionError("scale: RANSAC found no consistent scale");
    for (size_t k = 0; k < kept.size(); ++k) {
      if (ransac.inlier_mask[k]) inliers.push_back(kept[k]);
    }
  } else {
    inliers = kept;  // every ratio equal: nothing to reject
    report.num_ransac_inliers = static_cast<int>(kept.size());
  }

  // Step 19 (eq. 16's S): the mean of the largest inlier set, after Pauta rounds on that set
  // around its own mean (they only remove values).
  std::vector<double> values = kept_values(inliers);
  double scale = Mean(values);
  double inlier_sigma = RmsAbout(values, scale);
  for (int round = 0; round < options.max_pauta_rounds && inlier_sigma > 0.0; ++round) {
    std::vector<double> survivors;
    for (double v : values) {
      if (std::abs(v - scale) < options.pauta_factor * inlier_sigma) survivors.push_back(v);
    }
    if (survivors.size() == values.size() || static_cast<int>(survivors.size()) < sample_size) break;
    values = std::move(survivors);
    scale = Mean(values);
    inlier_sigma = RmsAbout(values, scale);
  }
  report.scale = scale;
  report.num_inliers = static_cast<int>(values.size());
  report.inlier_sigma = inlier_sigma;
  report.success = scale > 0.0 && std::isfinite(scale);
  if (!report.success) return absl::FailedPreconditionError("scale: the recovered scale is not positive");
  return report;
}

// ---------------------------------------------------------------------------------------------

bool RigidOptions::Check(std::string* why) const {
  if (!(inlier_threshold > 0.0) || !std::isfinite(inlier_threshold))
    return Fail(why, "RigidOptions.inlier_threshold must be > 0 (metres)");
  if (sample_size < RigidTransformEstimator::kMinNumSamples) return Fail(why, "RigidOptions.sample_size must be >= 3");
  if (!(confidence > 0.0 && confidence < 1.0)) return Fail(why, "RigidOptions.confidence must lie in (0, 1)");
  if (max_num_trials < 1 || min_num_trials < 0 || min_num_trials > max_num_trials)
    return Fail(why, "RigidOptions: need 0 <= min_num_trials <= max_num_trials, max_num_trials >= 1");
  return true;
}

std::string RigidReport::BriefReport() const {
  return absl::StrFormat("rigid %s: %s, %d/%d inliers after %d trials, inlier RMSE %.4f m", success ? "ok" : "FAILED",
                         SimString(Sim3d::FromRigid(depthworld_from_scaled_sfm)), num_inliers, num_points, num_trials,
                         inlier_rmse);
}

absl::StatusOr<RigidReport> EstimateRigidRobust(const std::vector<Eigen::Vector3d>& scaled_sfm_points,
                                                const std::vector<Eigen::Vector3d>& depth_points,
                                                const RigidOptions& options) {
  std::string why;
  RETURN_IF_ERROR(CheckOptions(options.Check(&why), why));
  RETURN_IF_ERROR(CheckPairs(scaled_sfm_points, depth_points, 3));
  if (!PointsAreNonCollinear(scaled_sfm_points) || !PointsAreNonCollinear(depth_points)) {
    return absl::InvalidArgumentError("rigid: the control points are collinear; the rotation is undetermined");
  }
  RigidReport report;
  report.num_points = static_cast<int>(scaled_sfm_points.size());
  const int sample_size = std::min(options.sample_size, report.num_points);

  RansacOptions ransac_options;
  ransac_options.max_error = options.inlier_threshold;
  ransac_options.confidence = options.confidence;
  ransac_options.min_num_trials = options.min_num_trials;
  ransac_options.max_num_trials = options.max_num_trials;
  ransac_options.sample_size = sample_size;
  ransac_options.random_seed = options.random_seed;
  const auto ransac = RANSAC<RigidTransformEstimator>(ransac_options).Estimate(scaled_sfm_points, depth_points);
  report.num_trials = ransac.num_trials;
  if (!ransac.success) return absl::FailedPreconditionError("rigid: RANSAC found no consistent transform");

  // Eq. 17 on the largest inlier set; then the inliers under that fit, and a final fit on them.
  std::vector<bool> mask = ransac.inlier_mask;
  Rigid3d depthworld_from_scaled_sfm = ransac.model;
  for (int round = 0; round < 2; ++round) {
    std::vector<Eigen::Vector3d> source, target;
    for (size_t i = 0; i < mask.size(); ++i) {
      if (!mask[i]) continue;
      source.push_back(scaled_sfm_points[i]);
      target.push_back(depth_points[i]);
    }
    Rigid3d fit;
    if (!EstimateRigid3d(source, target, &fit)) break;  // keep the previous model
    depthworld_from_scaled_sfm = fit;
    std::vector<bool> next(mask.size());
    int count = 0;
    for (size_t i = 0; i < mask.size(); ++i) {
      next[i] = (depth_points[i] - fit * scaled_sfm_points[i]).norm() < options.inlier_threshold;
      count += next[i] ? 1 : 0;
    }
    if (count < sample_size || next == mask) break;
    mask = std::move(next);
  }
  report.depthworld_from_scaled_sfm = depthworld_from_scaled_sfm;
  report.inlier_mask.assign(mask.size(), false);
  for (size_t i = 0; i < mask.size(); ++i) {
    report.inlier_mask[i] =
        (depth_points[i] - depthworld_from_scaled_sfm * scaled_sfm_points[i]).norm() < options.inlier_threshold;
    report.num_inliers += report.inlier_mask[i] ? 1 : 0;
  }
  report.inlier_rmse = InlierRmse(Sim3d::FromRigid(depthworld_from_scaled_sfm), scaled_sfm_points, depth_points,
                                  report.inlier_mask);
  report.success = report.num_inliers >= 3;
  if (!report.success) return absl::FailedPreconditionError("rigid: fewer than 3 inliers under the final fit");
  return report;
}

// ---------------------------------------------------------------------------------------------

bool RegistrationOptions::Check(std::string* why) const {
  if (!scale.Check(why) || !rigid.Check(why)) return false;
  if (!(robust_loss_scale > 0.0)) return Fail(why, "RegistrationOptions.robust_loss_scale must be > 0 (metres)");
  if (max_refinement_iterations < 1) return Fail(why, "RegistrationOptions.max_refinement_iterations must be >= 1");
  return true;
}

std::string RegistrationReport::BriefReport() const {
  return absl::StrCat(scale.BriefReport(), "\n", rigid.BriefReport(), "\npaper   depthworld_from_sfm: ",
                      SimString(depthworld_from_sfm_paper), absl::StrFormat(" inlier RMSE %.4f m", inlier_rmse_paper),
                      "\nrefined depthworld_from_sfm: ", SimString(depthworld_from_sfm_refined),
                      absl::StrFormat(" inlier RMSE %.4f m%s", inlier_rmse_refined, refined ? "" : " (not refined)"));
}

absl::StatusOr<RegistrationReport> RegisterSfmToDepth(const std::vector<Eigen::Vector3d>& sfm_points,
                                                      const std::vector<Eigen::Vector3d>& depth_points,
                                                      const RegistrationOptions& options) {
  std::string why;
  RETURN_IF_ERROR(CheckOptions(options.Check(&why), why));
  RETURN_IF_ERROR(CheckPairs(sfm_points, depth_points, 3));
  if (!PointsAreNonCollinear(sfm_points) || !PointsAreNonCollinear(depth_points)) {
    return absl::InvalidArgumentError("registration: the control points are collinear");
  }
  RegistrationReport report;
  ASSIGN_OR_RETURN(report.scale, EstimateScaleRobust(sfm_points, depth_points, options.scale));
  std::vector<Eigen::Vector3d> scaled = sfm_points;  // eq. 16: P_s = S P_C
  for (auto& p : scaled) p *= report.scale.scale;
  ASSIGN_OR_RETURN(report.rigid, EstimateRigidRobust(scaled, depth_points, options.rigid));

  report.depthworld_from_sfm_paper = Sim3d::FromRigid(report.rigid.depthworld_from_scaled_sfm, report.scale.scale);
  const std::vector<bool>& mask = report.rigid.inlier_mask;
  report.inlier_rmse_paper = InlierRmse(report.depthworld_from_sfm_paper, sfm_points, depth_points, mask);
  report.depthworld_from_sfm_refined = report.depthworld_from_sfm_paper;
  report.inlier_rmse_refined = report.inlier_rmse_paper;

  if (options.refine_similarity) {
    std::vector<Eigen::Vector3d> source, target;
    for (size_t i = 0; i < mask.size(); ++i) {
      if (!mask[i]) continue;
      source.push_back(sfm_points[i]);
      target.push_back(depth_points[i]);
    }
    Sim3d refined;
    if (EstimateSim3d(source, target, &refined)) {
      report.refined = true;
      if (options.robust_refinement) {
        Eigen::Vector3d angle_axis_vector = Eigen::Vector3d::Zero();
        const Eigen::AngleAxisd angle_axis(refined.rotation);
        angle_axis_vector = angle_axis.angle() * angle_axis.axis();
        Eigen::Vector3d translation = refined.translation;
        double log_scale = std::log(refined.scale);
        ceres::Problem problem;
        for (size_t i = 0; i < source.size(); ++i) {
          problem.AddResidualBlock(SimilarityPointError::Create(source[i], target[i]),
                                   new ceres::HuberLoss(options.robust_loss_scale), angle_axis_vector.data(),
                                   translation.data(), &log_scale);
        }
        ceres::Solver::Options solver_options;
        solver_options.linear_solver_type = ceres::DENSE_QR;
        solver_options.max_num_iterations = options.max_refinement_iterations;
        solver_options.num_threads = 1;
        ceres::Solver::Summary summary;
        ceres::Solve(solver_options, &problem, &summary);
        report.robust_refinement_converged = summary.termination_type == ceres::CONVERGENCE;
        if (summary.IsSolutionUsable() && std::isfinite(log_scale)) {
          const double angle = angle_axis_vector.norm();
          refined.rotation = angle > 0.0 ? Eigen::AngleAxisd(angle, angle_axis_vector / angle).toRotationMatrix()
                                         : Eigen::Matrix3d::Identity();
          refined.translation = translation;
          refined.scale = std::exp(log_scale);
        }
      }
      report.depthworld_from_sfm_refined = refined;
      report.inlier_rmse_refined = InlierRmse(refined, sfm_points, depth_points, mask);
    }
  }
  report.depthworld_from_sfm = report.refined ? report.depthworld_from_sfm_refined : report.depthworld_from_sfm_paper;
  report.success = true;
  return report;
}

// ---------------------------------------------------------------------------------------------

std::vector<Eigen::Vector3d> TransformPoints(const Sim3d& depthworld_from_sfm,
                                             const std::vector<Eigen::Vector3d>& points_in_sfm) {
  std::vector<Eigen::Vector3d> points_in_depthworld;
  points_in_depthworld.reserve(points_in_sfm.size());
  for (const auto& p : points_in_sfm) points_in_depthworld.push_back(depthworld_from_sfm * p);
  return points_in_depthworld;
}

Rigid3d DepthworldFromCamera(const Sim3d& depthworld_from_sfm, const Rigid3d& sfm_from_camera) {
  Rigid3d depthworld_from_camera = Rigid3d::Identity();
  depthworld_from_camera.linear() = depthworld_from_sfm.rotation * sfm_from_camera.linear();
  depthworld_from_camera.translation() =
      depthworld_from_sfm.scale * (depthworld_from_sfm.rotation * sfm_from_camera.translation()) +
      depthworld_from_sfm.translation;
  return depthworld_from_camera;
}

std::vector<Rigid3d> DepthworldFromCameras(const Sim3d& depthworld_from_sfm,
                                           const std::vector<Rigid3d>& sfm_from_cameras) {
  std::vector<Rigid3d> result;
  result.reserve(sfm_from_cameras.size());
  for (const auto& pose : sfm_from_cameras) result.push_back(DepthworldFromCamera(depthworld_from_sfm, pose));
  return result;
}

std::string CheckPointReport::BriefReport() const {
  return absl::StrFormat("%d check points: RMSE x %.4f y %.4f z %.4f m (3D %.4f, max %.4f), bias (%.4f %.4f %.4f)",
                         num_points, rmse.x(), rmse.y(), rmse.z(), rmse_3d, max_error, mean.x(), mean.y(), mean.z());
}

absl::StatusOr<CheckPointReport> EvaluateCheckPoints(const Sim3d& depthworld_from_sfm,
                                                     const std::vector<Eigen::Vector3d>& sfm_points,
                                                     const std::vector<Eigen::Vector3d>& depth_points) {
  RETURN_IF_ERROR(CheckPairs(sfm_points, depth_points, 1));
  CheckPointReport report;
  report.num_points = static_cast<int>(sfm_points.size());
  Eigen::Vector3d sum_squares = Eigen::Vector3d::Zero();
  double sum_squared_norm = 0.0;
  for (size_t i = 0; i < sfm_points.size(); ++i) {
    const Eigen::Vector3d discrepancy = depth_points[i] - depthworld_from_sfm * sfm_points[i];
    report.mean += discrepancy;
    sum_squares += discrepancy.cwiseAbs2();
    sum_squared_norm += discrepancy.squaredNorm();
    report.max_error = std::max(report.max_error, discrepancy.norm());
  }
  report.mean /= report.num_points;
  report.rmse = (sum_squares / report.num_points).cwiseSqrt();
  report.rmse_3d = std::sqrt(sum_squared_norm / report.num_points);
  return report;
}

}  // namespace rgbd
