#include "worker/estimators/similarity_transform.h"

#include <random>
#include <vector>

#include <gtest/gtest.h>

#include "worker/estimators/ransac.h"

namespace rgbd {
namespace {

std::vector<Eigen::Vector3d> RandomPoints(int n, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> uniform(-2.0, 2.0);
  std::vector<Eigen::Vector3d> points;
  for (int i = 0; i < n; ++i) points.emplace_back(uniform(rng), uniform(rng), uniform(rng));
  return points;
}

Sim3d KnownSim(double scale) {
  Sim3d sim;
  sim.scale = scale;
  sim.rotation = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, -2, 0.5).normalized()).toRotationMatrix();
  sim.translation = Eigen::Vector3d(0.3, -1.2, 2.5);
  return sim;
}

double RotationErrorDeg(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  return Eigen::AngleAxisd(a.transpose() * b).angle() * 180.0 / M_PI;
}

TEST(Sim3dTest, InverseAndMatrix) {
  const Sim3d sim = KnownSim(2.5);
  const Eigen::Vector3d p(0.1, 0.2, -0.3);
  EXPECT_LT((sim.Inverse() * (sim * p) - p).norm(), 1e-12);
  const Eigen::Vector4d h = sim.ToMatrix() * p.homogeneous();
  EXPECT_LT((h.head<3>() - sim * p).norm(), 1e-12);
  EXPECT_LT((Sim3d::FromRigid(sim.RigidPart(), 2.5) * p - sim * p).norm(), 1e-12);
}

TEST(SimilarityTransformTest, MinimalAndOverdeterminedExact) {
  for (int n : {3, 5, 50}) {
    const auto source = RandomPoints(n, 1 + n);
    const Sim3d truth = KnownSim(0.37);
    std::vector<Eigen::Vector3d> target;
    for (const auto& p : source) target.push_back(truth * p);
    Sim3d sim;
    ASSERT_TRUE(EstimateSim3d(source, target, &sim)) << n;
    EXPECT_NEAR(sim.scale, 0.37, 1e-10);
    EXPECT_LT(RotationErrorDeg(sim.rotation, truth.rotation), 1e-8);
    EXPECT_LT((sim.translation - truth.translation).norm(), 1e-10);

    std::vector<Eigen::Vector3d> rigid_target;
    for (const auto& p : source) rigid_target.push_back(truth.RigidPart() * p);
    Rigid3d rigid;
    ASSERT_TRUE(EstimateRigid3d(source, rigid_target, &rigid));
    EXPECT_LT(RotationErrorDeg(rigid.rotation(), truth.rotation), 1e-8);
    EXPECT_LT((rigid.translation() - truth.translation).norm(), 1e-10);
    EXPECT_LT(std::abs(rigid.rotation().determinant() - 1.0), 1e-12);
  }
}

TEST(SimilarityTransformTest, PlanarPointsAreFineAndNotReflected) {
  std::vector<Eigen::Vector3d> source = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {1, 1, 0}, {0.3, 0.7, 0}};
  const Sim3d truth = KnownSim(1.0);
  std::vector<Eigen::Vector3d> target;
  for (const auto& p : source) target.push_back(truth * p);
  Rigid3d rigid;
  ASSERT_TRUE(EstimateRigid3d(source, target, &rigid));
  EXPECT_GT(rigid.rotation().determinant(), 0.0);
  EXPECT_LT(RotationErrorDeg(rigid.rotation(), truth.rotation), 1e-8);
}

TEST(SimilarityTransformTest, DegenerateInputsAreRefused) {
  Rigid3d rigid = Rigid3d::Identity();
  Sim3d sim;
  const std::vector<Eigen::Vector3d> two = {{0, 0, 0}, {1, 0, 0}};
  EXPECT_FALSE(EstimateRigid3d(two, two, &rigid));
  const std::vector<Eigen::Vector3d> collinear = {{0, 0, 0}, {1, 1, 1}, {2, 2, 2}, {-3, -3, -3}};
  EXPECT_FALSE(EstimateRigid3d(collinear, collinear, &rigid));
  EXPECT_FALSE(EstimateSim3d(collinear, collinear, &sim));
  EXPECT_FALSE(PointsAreNonCollinear(collinear));
  const std::vector<Eigen::Vector3d> same(4, Eigen::Vector3d(1, 2, 3));
  EXPECT_FALSE(EstimateSim3d(same, same, &sim));
  EXPECT_FALSE(PointsAreNonCollinear(same));
  EXPECT_TRUE(PointsAreNonCollinear(RandomPoints(4, 3)));
  const std::vector<Eigen::Vector3d> three = RandomPoints(3, 9);
  EXPECT_FALSE(EstimateRigid3d(three, two, &rigid));  // size mismatch
}

TEST(SimilarityTransformTest, RansacRigidWithOutliers) {
  const auto source = RandomPoints(100, 21);
  const Sim3d truth = KnownSim(1.0);
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::vector<Eigen::Vector3d> target;
  std::vector<bool> is_inlier;
  for (const auto& p : source) {
    const bool inlier = unit(rng) >= 0.4;
    Eigen::Vector3d q = truth * p;
    if (!inlier) q += Eigen::Vector3d(unit(rng) - 0.5, unit(rng) - 0.5, unit(rng) - 0.5).normalized() * (0.2 + unit(rng));
    target.push_back(q);
    is_inlier.push_back(inlier);
  }
  RansacOptions options;
  options.max_error = 0.05;
  options.sample_size = 5;
  const auto report = RANSAC<RigidTransformEstimator>(options).Estimate(source, target);
  ASSERT_TRUE(report.success);
  EXPECT_EQ(report.inlier_mask, is_inlier);
  EXPECT_LT(RotationErrorDeg(report.model.rotation(), truth.rotation), 1e-8);

  const auto sim_report = RANSAC<SimilarityTransformEstimator>(options).Estimate(source, target);
  ASSERT_TRUE(sim_report.success);
  EXPECT_EQ(sim_report.inlier_mask, is_inlier);
  EXPECT_NEAR(sim_report.model.scale, 1.0, 1e-9);
}

}  // namespace
}  // namespace rgbd
