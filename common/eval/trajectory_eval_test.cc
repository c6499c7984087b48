#include "common/eval/trajectory_eval.h"

#include <random>

#include <gtest/gtest.h>

#include "common/dataset/trajectory_io.h"

namespace rgbd {
namespace {

std::vector<StampedPose> WavyTrajectory(int n, double rate_hz) {
  std::vector<StampedPose> poses;
  for (int i = 0; i < n; ++i) {
    const double t = 100.0 + i / rate_hz;
    const Eigen::Quaterniond q(Eigen::AngleAxisd(0.3 * std::sin(t), Eigen::Vector3d(0.2, 1, 0.1).normalized()));
    poses.push_back({t, MakeRigid3d(q, {std::sin(0.7 * t), 0.5 * std::cos(0.3 * t), 0.2 * t - 20})});
  }
  return poses;
}

Rigid3d SomeRigid() {
  return MakeRigid3d(Eigen::Quaterniond(Eigen::AngleAxisd(1.1, Eigen::Vector3d(1, -2, 0.5).normalized())),
                     {3.0, -1.0, 0.25});
}

TEST(StatisticsTest, HandComputed) {
  const ErrorStatistics s = ComputeStatistics({3.0, 4.0, 1.0, 2.0});
  EXPECT_DOUBLE_EQ(s.mean, 2.5);
  EXPECT_DOUBLE_EQ(s.median, 2.5);
  EXPECT_DOUBLE_EQ(s.rmse, std::sqrt(30.0 / 4));
  EXPECT_DOUBLE_EQ(s.max, 4.0);
  EXPECT_DOUBLE_EQ(s.min, 1.0);
  EXPECT_EQ(s.count, 4u);
}

TEST(EvaluateTrajectoryTest, RigidlyMovedCopyHasZeroError) {
  const auto gt = WavyTrajectory(300, 100.0);
  std::vector<StampedPose> est;
  for (size_t i = 0; i < gt.size(); i += 3) est.push_back({gt[i].timestamp + 0.004, SomeRigid() * gt[i].world_from_camera});
  const auto result = EvaluateTrajectory(gt, est);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->pairs, est.size());
  EXPECT_LT(result->ate.rmse, 1e-9);
  EXPECT_LT(result->rpe_translation.rmse, 1e-9);
  EXPECT_LT(result->rpe_rotation_deg.rmse, 1e-6);
  EXPECT_TRUE(result->gt_from_est.isApprox(SomeRigid().inverse(), 1e-9));
}

// An independent ATE: Kabsch by SVD written out here, on the same associated pairs.
double IndependentAteRmse(const std::vector<Eigen::Vector3d>& est, const std::vector<Eigen::Vector3d>& gt) {
  Eigen::Vector3d mean_est = Eigen::Vector3d::Zero(), mean_gt = Eigen::Vector3d::Zero();
  for (size_t i = 0; i < est.size(); ++i) {
    mean_est += est[i];
    mean_gt += gt[i];
  }
  mean_est /= est.size();
  mean_gt /= gt.size();
  Eigen::Matrix3d cross = Eigen::Matrix3d::Zero();
  for (size_t i = 0; i < est.size(); ++i) cross += (gt[i] - mean_gt) * (est[i] - mean_est).transpose();
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(cross, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d d = Eigen::Matrix3d::Identity();
  if ((svd.matrixU() * svd.matrixV().transpose()).determinant() < 0) d(2, 2) = -1;
  const Eigen::Matrix3d rotation = svd.matrixU() * d * svd.matrixV().transpose();
  double sum = 0;
  for (size_t i = 0; i < est.size(); ++i) sum += (rotation * (est[i] - mean_est) + mean_gt - gt[i]).squaredNorm();
  return std::sqrt(sum / est.size());
}

TEST(EvaluateTrajectoryTest, NoisyCopyMatchesIndependentComputation) {
  const auto gt = WavyTrajectory(500, 30.0);
  std::mt19937 rng(7);
  std::normal_distribution<double> noise(0.0, 0.03);
  std::vector<StampedPose> est;
  std::vector<Eigen::Vector3d> est_positions, gt_positions;
  for (const StampedPose& pose : gt) {
    Rigid3d noisy = pose.world_from_camera;
    noisy.translation() += Eigen::Vector3d(noise(rng), noise(rng), noise(rng));
    est.push_back({pose.timestamp, SomeRigid() * noisy});
    est_positions.push_back(est.back().world_from_camera.translation());
    gt_positions.push_back(pose.world_from_camera.translation());
  }
  const auto result = EvaluateTrajectory(gt, est);
  ASSERT_TRUE(result.ok());
  EXPECT_NEAR(result->ate.rmse, IndependentAteRmse(est_positions, gt_positions), 1e-9);
  // Isotropic noise of 3 cm per axis: RMSE close to sqrt(3) * 3 cm.
  EXPECT_NEAR(result->ate.rmse, std::sqrt(3.0) * 0.03, 0.005);
}

TEST(EvaluateTrajectoryTest, RpeOfTenPercentFasterMotionIsTenCentimetresPerSecond) {
  std::vector<StampedPose> gt, est;
  for (int i = 0; i < 90; ++i) {
    const double t = i / 30.0;
    gt.push_back({t, MakeRigid3d(Eigen::Quaterniond::Identity(), {t, 0, 0})});
    est.push_back({t, MakeRigid3d(Eigen::Quaterniond::Identity(), {1.1 * t, 0, 0})});
  }
  const auto result = EvaluateTrajectory(gt, est);
  ASSERT_TRUE(result.ok());
  EXPECT_NEAR(result->rpe_translation.rmse, 0.1, 1e-9);
  EXPECT_NEAR(result->rpe_translation.max, 0.1, 1e-9);
  EXPECT_EQ(result->rpe_translation.count, 90u - 30u);
}

TEST(EvaluateTrajectoryTest, ScaleAlignmentRecoversScale) {
  const auto gt = WavyTrajectory(200, 30.0);
  std::vector<StampedPose> est;
  for (const StampedPose& pose : gt) {
    Rigid3d scaled = pose.world_from_camera;
    scaled.translation() *= 0.25;
    est.push_back({pose.timestamp, scaled});
  }
  EvalOptions options;
  options.align_scale = true;
  const auto result = EvaluateTrajectory(gt, est, options);
  ASSERT_TRUE(result.ok());
  EXPECT_NEAR(result->scale, 4.0, 1e-9);
  EXPECT_LT(result->ate.rmse, 1e-9);
}

TEST(EvaluateTrajectoryTest, TooFewPairsIsAnError) {
  const auto gt = WavyTrajectory(100, 100.0);
  std::vector<StampedPose> est = {{0.0, Rigid3d::Identity()}, {1.0, Rigid3d::Identity()}};
  EXPECT_FALSE(EvaluateTrajectory(gt, est).ok());
}

TEST(EvaluateTrajectoryTest, SampleGroundTruthShiftedHasZeroAte) {
  const auto gt = ReadTumTrajectory("../shared/data/tum/rgbd_dataset_freiburg1_rpy/groundtruth.txt");
  ASSERT_TRUE(gt.ok()) << gt.status();
  ASSERT_GT(gt->size(), 2000u);
  std::vector<StampedPose> est;
  for (size_t i = 0; i < gt->size(); i += 10) est.push_back({(*gt)[i].timestamp, SomeRigid() * (*gt)[i].world_from_camera});
  const auto result = EvaluateTrajectory(*gt, est);
  ASSERT_TRUE(result.ok());
  EXPECT_LT(result->ate.rmse, 1e-6);
}

}  // namespace
}  // namespace rgbd
