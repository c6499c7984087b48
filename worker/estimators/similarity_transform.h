// Closed-form absolute orientation: the rigid (Besl & McKay 1992 / Umeyama 1991, no scale) and the
// similarity (Umeyama 1991, with scale) transform that best maps source points onto target points
// in the least-squares sense,
//   min_{s, R, t}  sum_i || target_i - (s R source_i + t) ||^2       (paper eq. 17; s = 1 for rigid),
// and their RANSAC estimators (STYLE.md #2). Units: whatever the points use (metres in this
// project); the names say the direction: the result maps source coordinates to target coordinates.
#pragma once

#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "common/geometry/rigid3.h"

namespace rgbd {

// A 3D similarity p_to = scale * rotation * p_from + translation, named <to>_from_<from> like
// Rigid3d (e.g. depthworld_from_sfm, the paper's (S, R, t) of eq. 18).
struct Sim3d {
  double scale = 1.0;
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();

  Eigen::Vector3d operator*(const Eigen::Vector3d& point) const {
    return scale * (rotation * point) + translation;
  }
  // The 4x4 matrix [s R, t; 0 1].
  Eigen::Matrix4d ToMatrix() const;
  // from_to, with inverse * (*this) = identity.
  Sim3d Inverse() const;
  // The rigid part (rotation, translation), dropping the scale.
  Rigid3d RigidPart() const;
  static Sim3d FromRigid(const Rigid3d& rigid, double scale = 1.0);
};

// Tolerance of the degeneracy test below: a point set whose second singular value of the
// cross-covariance is below this fraction of the first is treated as collinear.
inline constexpr double kCollinearTolerance = 1e-9;

// True when `points` (at least 3) span at least a line's complement, i.e. are not (nearly) all on
// one line: the second largest eigenvalue of their scatter matrix exceeds kCollinearTolerance
// times the largest (and the largest is > 0).
bool PointsAreNonCollinear(const std::vector<Eigen::Vector3d>& points);

// Least-squares rigid transform target_from_source (Umeyama's SVD form of Besl's method, with the
// reflection fix). Needs source.size() == target.size() >= 3 and a cross-covariance of rank >= 2
// (non-collinear points); returns false otherwise and leaves *target_from_source untouched.
bool EstimateRigid3d(const std::vector<Eigen::Vector3d>& source, const std::vector<Eigen::Vector3d>& target,
                     Rigid3d* target_from_source);

// Least-squares similarity target_from_source (Umeyama 1991, eq. 40-42). Same preconditions.
bool EstimateSim3d(const std::vector<Eigen::Vector3d>& source, const std::vector<Eigen::Vector3d>& target,
                   Sim3d* target_from_source);

// RANSAC estimator of a rigid transform: X = source point, Y = target point, M = target_from_source;
// residual = || y - M x || (a distance, not squared, so max_error is in metres).
struct RigidTransformEstimator {
  using X_t = Eigen::Vector3d;
  using Y_t = Eigen::Vector3d;
  using M_t = Rigid3d;
  static constexpr int kMinNumSamples = 3;
  static std::vector<M_t> Estimate(const std::vector<X_t>& source, const std::vector<Y_t>& target);
  static void Residuals(const std::vector<X_t>& source, const std::vector<Y_t>& target, const M_t& model,
                        std::vector<double>* residuals);
};

// RANSAC estimator of a similarity transform; residual = || y - M x ||.
struct SimilarityTransformEstimator {
  using X_t = Eigen::Vector3d;
  using Y_t = Eigen::Vector3d;
  using M_t = Sim3d;
  static constexpr int kMinNumSamples = 3;
  static std::vector<M_t> Estimate(const std::vector<X_t>& source, const std::vector<Y_t>& target);
  static void Residuals(const std::vector<X_t>& source, const std::vector<Y_t>& target, const M_t& model,
                        std::vector<double>* residuals);
};

}  // namespace rgbd
