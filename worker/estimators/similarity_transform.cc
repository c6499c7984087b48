#include "worker/estimators/similarity_transform.h"

#include <cmath>

#include <Eigen/Eigenvalues>
#include <Eigen/SVD>

namespace rgbd {
namespace {

// The shared core of Umeyama's method: centroids, cross-covariance SVD, rotation with the
// reflection fix, and (optionally) the scale. Returns false for degenerate input.
bool Umeyama(const std::vector<Eigen::Vector3d>& source, const std::vector<Eigen::Vector3d>& target,
             bool with_scale, Sim3d* target_from_source) {
  const size_t n = source.size();
  if (n < 3 || target.size() != n) return false;
  Eigen::Vector3d source_mean = Eigen::Vector3d::Zero();
  Eigen::Vector3d target_mean = Eigen::Vector3d::Zero();
  for (size_t i = 0; i < n; ++i) {
    source_mean += source[i];
    target_mean += target[i];
  }
  source_mean /= static_cast<double>(n);
  target_mean /= static_cast<double>(n);
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();  // (1/n) sum (y - my)(x - mx)^T
  double source_variance = 0.0;                           // (1/n) sum ||x - mx||^2
  for (size_t i = 0; i < n; ++i) {
    const Eigen::Vector3d x = source[i] - source_mean;
    covariance += (target[i] - target_mean) * x.transpose();
    source_variance += x.squaredNorm();
  }
  covariance /= static_cast<double>(n);
  source_variance /= static_cast<double>(n);
  if (!covariance.allFinite() || !(source_variance > 0.0)) return false;

  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(covariance, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Eigen::Vector3d singular = svd.singularValues();
  if (!(singular(0) > 0.0) || singular(1) <= kCollinearTolerance * singular(0)) return false;
  Eigen::Vector3d reflection_fix = Eigen::Vector3d::Ones();
  if (svd.matrixU().determinant() * svd.matrixV().determinant() < 0.0) reflection_fix(2) = -1.0;
  const Eigen::Matrix3d rotation = svd.matrixU() * reflection_fix.asDiagonal() * svd.matrixV().transpose();
  const double scale = with_scale ? singular.dot(reflection_fix) / source_variance : 1.0;
  if (!(scale > 0.0) || !std::isfinite(scale)) return false;
  target_from_source->scale = scale;
  target_from_source->rotation = rotation;
  target_from_source->translation = target_mean - scale * rotation * source_mean;
  return true;
}

template <typename Model>
void PointResiduals(const std::vector<Eigen::Vector3d>& source, const std::vector<Eigen::Vector3d>& target,
                    const Model& model, std::vector<double>* residuals) {
  residuals->resize(source.size());
  for (size_t i = 0; i < source.size(); ++i) (*residuals)[i] = (target[i] - model * source[i]).norm();
}

}  // namespace

Eigen::Matrix4d Sim3d::ToMatrix() const {
  Eigen::Matrix4d matrix = Eigen::Matrix4d::Identity();
  matrix.topLeftCorner<3, 3>() = scale * rotation;
  matrix.topRightCorner<3, 1>() = translation;
  return matrix;
}

Sim3d Sim3d::Inverse() const {
  Sim3d inverse;
  inverse.scale = 1.0 / scale;
  inverse.rotation = rotation.transpose();
  inverse.translation = -inverse.scale * (inverse.rotation * translation);
  return inverse;
}

Rigid3d Sim3d::RigidPart() const {
  Rigid3d rigid = Rigid3d::Identity();
  rigid.linear() = rotation;
  rigid.translation() = translation;
  return rigid;
}

Sim3d Sim3d::FromRigid(const Rigid3d& rigid, double scale) {
  Sim3d sim;
  sim.scale = scale;
  sim.rotation = rigid.rotation();
  sim.translation = rigid.translation();
  return sim;
}

bool PointsAreNonCollinear(const std::vector<Eigen::Vector3d>& points) {
  if (points.size() < 3) return false;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const Eigen::Vector3d& p : points) mean += p;
  mean /= static_cast<double>(points.size());
  Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
  for (const Eigen::Vector3d& p : points) scatter += (p - mean) * (p - mean).transpose();
  if (!scatter.allFinite()) return false;
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eigen(scatter, Eigen::EigenvaluesOnly);
  const Eigen::Vector3d values = eigen.eigenvalues();  // ascending
  return values(2) > 0.0 && values(1) > kCollinearTolerance * values(2);
}

bool EstimateRigid3d(const std::vector<Eigen::Vector3d>& source, const std::vector<Eigen::Vector3d>& target,
                     Rigid3d* target_from_source) {
  Sim3d sim;
  if (!Umeyama(source, target, /*with_scale=*/false, &sim)) return false;
  *target_from_source = sim.RigidPart();
  return true;
}

bool EstimateSim3d(const std::vector<Eigen::Vector3d>& source, const std::vector<Eigen::Vector3d>& target,
                   Sim3d* target_from_source) {
  return Umeyama(source, target, /*with_scale=*/true, target_from_source);
}

std::vector<Rigid3d> RigidTransformEstimator::Estimate(const std::vector<X_t>& source,
                                                       const std::vector<Y_t>& target) {
  Rigid3d model;
  if (!EstimateRigid3d(source, target, &model)) return {};
  return {model};
}

void RigidTransformEstimator::Residuals(const std::vector<X_t>& source, const std::vector<Y_t>& target,
                                        const M_t& model, std::vector<double>* residuals) {
  PointResiduals(source, target, model, residuals);
}

std::vector<Sim3d> SimilarityTransformEstimator::Estimate(const std::vector<X_t>& source,
                                                          const std::vector<Y_t>& target) {
  Sim3d model;
  if (!EstimateSim3d(source, target, &model)) return {};
  return {model};
}

void SimilarityTransformEstimator::Residuals(const std::vector<X_t>& source, const std::vector<Y_t>& target,
                                             const M_t& model, std::vector<double>* residuals) {
  PointResiduals(source, target, model, residuals);
}

}  // namespace rgbd
