#include "worker/registration/registration.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

#include "worker/registration/internal/synthetic_control_points.h"

namespace rgbd {
namespace {

using internal::MakeControlPoints;
using internal::TrueDepthworldFromSfm;
using ControlPoints = internal::SyntheticControlPoints;

double RotationErrorDeg(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  return Eigen::AngleAxisd(a.transpose() * b).angle() * 180.0 / M_PI;
}

RigidOptions RigidFor(double noise) {
  RigidOptions options;
  options.inlier_threshold = std::max(0.01, 6.0 * noise);  // ~3.5 sigma of the 3D distance
  return options;
}

TEST(ScaleTest, ExactWithFortyPercentOutlierPairs) {
  const ControlPoints points = MakeControlPoints(150, 0.4, 0.0, 1);
  const auto report = EstimateScaleRobust(points.sfm, points.depth, ScaleOptions());
  ASSERT_TRUE(report.ok()) << report.status();
  std::printf("%s\n", report->BriefReport().c_str());
  EXPECT_TRUE(report->success);
  EXPECT_LT(std::abs(report->scale / 2.7 - 1.0), 0.002);
  EXPECT_GT(report->num_inliers, 0);
  EXPECT_LE(report->num_inliers, report->num_ratios);
}

TEST(ScaleTest, NoisyWithFortyPercentOutlierPairs) {
  const ControlPoints points = MakeControlPoints(150, 0.4, 0.005, 2);
  const auto report = EstimateScaleRobust(points.sfm, points.depth, ScaleOptions());
  ASSERT_TRUE(report.ok()) << report.status();
  std::printf("%s\n", report->BriefReport().c_str());
  EXPECT_LT(std::abs(report->scale / 2.7 - 1.0), 0.002);
}

TEST(ScaleTest, SampledPairsForManyPointsAndRepeatable) {
  const ControlPoints points = MakeControlPoints(600, 0.4, 0.002, 3);  // 179700 pairs > 20000
  ScaleOptions options;
  const auto first = EstimateScaleRobust(points.sfm, points.depth, options);
  ASSERT_TRUE(first.ok()) << first.status();
  EXPECT_LE(first->num_ratios, options.max_num_pairs);
  EXPECT_LT(std::abs(first->scale / 2.7 - 1.0), 0.002);
  const auto second = EstimateScaleRobust(points.sfm, points.depth, options);
  ASSERT_TRUE(second.ok());
  EXPECT_EQ(first->scale, second->scale);
}

TEST(RigidTest, ExactWithFortyPercentOutlierPairs) {
  const ControlPoints points = MakeControlPoints(100, 0.4, 0.0, 4);
  std::vector<Eigen::Vector3d> scaled = points.sfm;
  for (auto& p : scaled) p *= 2.7;  // P_s with the true scale, to test Algorithm 3 alone
  const auto report = EstimateRigidRobust(scaled, points.depth, RigidFor(0.0));
  ASSERT_TRUE(report.ok()) << report.status();
  std::printf("%s\n", report->BriefReport().c_str());
  const Sim3d truth = TrueDepthworldFromSfm();
  EXPECT_LT(RotationErrorDeg(report->depthworld_from_scaled_sfm.linear(), truth.rotation), 0.1);
  EXPECT_LT((report->depthworld_from_scaled_sfm.translation() - truth.translation).norm(), 0.001);
  EXPECT_EQ(report->inlier_mask, points.is_inlier);
}

TEST(RigidTest, NoisyWithFortyPercentOutlierPairs) {
  const double noise = 0.005;
  const ControlPoints points = MakeControlPoints(100, 0.4, noise, 5);
  std::vector<Eigen::Vector3d> scaled = points.sfm;
  for (auto& p : scaled) p *= 2.7;
  const auto report = EstimateRigidRobust(scaled, points.depth, RigidFor(noise));
  ASSERT_TRUE(report.ok()) << report.status();
  std::printf("%s\n", report->BriefReport().c_str());
  const Sim3d truth = TrueDepthworldFromSfm();
  // Over ~60 inliers spread over ~2 m the fit averages the noise well below its level.
  EXPECT_LT((report->depthworld_from_scaled_sfm.translation() - truth.translation).norm(), noise);
  EXPECT_LT(RotationErrorDeg(report->depthworld_from_scaled_sfm.linear(), truth.rotation),
            noise / 1.0 * 180.0 / M_PI);  // noise over a 1 m lever arm
  EXPECT_NEAR(report->inlier_rmse, noise * std::sqrt(3.0), noise);
}

void ExpectRegistration(double noise, uint64_t seed, double max_scale_error, double max_rotation_deg,
                        double max_translation) {
  const ControlPoints points = MakeControlPoints(150, 0.4, noise, seed);
  RegistrationOptions options;
  options.rigid = RigidFor(noise);
  const auto report = RegisterSfmToDepth(points.sfm, points.depth, options);
  ASSERT_TRUE(report.ok()) << report.status();
  std::printf("%s\n", report->BriefReport().c_str());
  EXPECT_TRUE(report->refined);
  const Sim3d truth = TrueDepthworldFromSfm();
  for (const Sim3d* sim : {&report->depthworld_from_sfm_paper, &report->depthworld_from_sfm_refined}) {
    EXPECT_LT(std::abs(sim->scale / truth.scale - 1.0), max_scale_error);
    EXPECT_LT(RotationErrorDeg(sim->rotation, truth.rotation), max_rotation_deg);
    EXPECT_LT((sim->translation - truth.translation).norm(), max_translation);
  }
  EXPECT_LE(report->inlier_rmse_refined, report->inlier_rmse_paper + 1e-9);

  // Held-out check points (exact ground truth, no noise): the per-axis RMSE.
  const ControlPoints check = MakeControlPoints(50, 0.0, 0.0, seed + 100);
  for (const Sim3d* sim : {&report->depthworld_from_sfm_paper, &report->depthworld_from_sfm_refined}) {
    const auto evaluation = EvaluateCheckPoints(*sim, check.sfm, check.depth);
    ASSERT_TRUE(evaluation.ok());
    std::printf("  %s\n", evaluation->BriefReport().c_str());
    EXPECT_EQ(evaluation->num_points, 50);
    EXPECT_LT(evaluation->rmse.maxCoeff(), std::max(noise, 1e-6));
  }
}

TEST(RegistrationTest, ExactWithOutliers) { ExpectRegistration(0.0, 6, 0.002, 0.1, 0.001); }
TEST(RegistrationTest, NoisyWithOutliers) { ExpectRegistration(0.005, 7, 0.002, 0.1, 0.005); }

TEST(RegistrationTest, TrajectoryAndPointsFollowEq18And19) {
  const Sim3d depthworld_from_sfm = TrueDepthworldFromSfm();
  const Rigid3d sfm_from_camera = MakeRigid3d(Eigen::Quaterniond(Eigen::AngleAxisd(0.4, Eigen::Vector3d::UnitY())),
                                              Eigen::Vector3d(0.1, 0.2, -0.3));
  const Rigid3d depthworld_from_camera = DepthworldFromCamera(depthworld_from_sfm, sfm_from_camera);
  EXPECT_LT(std::abs(depthworld_from_camera.linear().determinant() - 1.0), 1e-12);
  // A point at p (RGB-model units) in the camera's frame lies at S p metres in the metric camera.
  const Eigen::Vector3d point_in_camera_sfm_units(0.3, -0.1, 1.2);
  const Eigen::Vector3d expected = depthworld_from_sfm * (sfm_from_camera * point_in_camera_sfm_units);
  const Eigen::Vector3d actual = depthworld_from_camera * (depthworld_from_sfm.scale * point_in_camera_sfm_units);
  EXPECT_LT((expected - actual).norm(), 1e-12);
  EXPECT_LT((depthworld_from_camera.translation() - depthworld_from_sfm * sfm_from_camera.translation()).norm(), 1e-12);
  const auto poses = DepthworldFromCameras(depthworld_from_sfm, {sfm_from_camera, Rigid3d::Identity()});
  ASSERT_EQ(poses.size(), 2u);
  EXPECT_LT((poses[1].translation() - depthworld_from_sfm.translation).norm(), 1e-12);
  const auto moved = TransformPoints(depthworld_from_sfm, {point_in_camera_sfm_units});
  EXPECT_LT((moved[0] - depthworld_from_sfm * point_in_camera_sfm_units).norm(), 1e-15);
}

TEST(RegistrationTest, DegenerateInputsAreRefused) {
  const ScaleOptions scale_options;
  const RigidOptions rigid_options;
  const RegistrationOptions options;
  const std::vector<Eigen::Vector3d> two = {{0, 0, 0}, {1, 0, 0}};
  EXPECT_EQ(EstimateScaleRobust(two, two, scale_options).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(EstimateRigidRobust(two, two, rigid_options).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(RegisterSfmToDepth(two, two, options).status().code(), absl::StatusCode::kInvalidArgument);

  std::vector<Eigen::Vector3d> collinear;
  for (int i = 0; i < 20; ++i) collinear.emplace_back(0.1 * i, 0.2 * i, -0.05 * i);
  const auto rigid = EstimateRigidRobust(collinear, collinear, rigid_options);
  EXPECT_EQ(rigid.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(rigid.status().message().find("collinear"), std::string::npos);
  EXPECT_FALSE(RegisterSfmToDepth(collinear, collinear, options).ok());

  const ControlPoints points = MakeControlPoints(30, 0.0, 0.0, 8);
  const std::vector<Eigen::Vector3d> same(points.sfm.size(), Eigen::Vector3d(1, 2, 3));
  const auto zero = EstimateScaleRobust(points.sfm, same, scale_options);
  EXPECT_EQ(zero.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(zero.status().message().find("zero"), std::string::npos);
  EXPECT_FALSE(RegisterSfmToDepth(points.sfm, same, options).ok());
  EXPECT_FALSE(EstimateScaleRobust(same, points.depth, scale_options).ok());  // RGB points coincide

  std::vector<Eigen::Vector3d> shorter = points.depth;
  shorter.pop_back();
  EXPECT_FALSE(EstimateScaleRobust(points.sfm, shorter, scale_options).ok());
  EXPECT_FALSE(EvaluateCheckPoints(Sim3d(), points.sfm, shorter).ok());
  EXPECT_FALSE(EvaluateCheckPoints(Sim3d(), {}, {}).ok());
  std::vector<Eigen::Vector3d> with_nan = points.depth;
  with_nan[3].x() = std::nan("");
  EXPECT_FALSE(RegisterSfmToDepth(points.sfm, with_nan, options).ok());

  RigidOptions bad_rigid;
  bad_rigid.inlier_threshold = 0.0;
  EXPECT_FALSE(EstimateRigidRobust(points.sfm, points.depth, bad_rigid).ok());
  ScaleOptions bad_scale;
  bad_scale.sample_size = 0;
  std::string why;
  EXPECT_FALSE(bad_scale.Check(&why));
  EXPECT_FALSE(why.empty());
}

// All pairs unrelated (100 % outliers): there is no similarity to find, and Algorithms 2-3 must say
// so (an error status) rather than return a transform; with only a few chance inliers a returned
// rigid fit may not claim more than a handful of the pairs.
TEST(RegistrationTest, UnrelatedPointSetsGiveNoTransform) {
  const ControlPoints points = MakeControlPoints(100, 0.0, 0.0, 10);
  std::vector<Eigen::Vector3d> shuffled = points.depth;
  std::mt19937_64 rng(11);
  std::shuffle(shuffled.begin(), shuffled.end(), rng);
  const auto registration = RegisterSfmToDepth(points.sfm, shuffled, RegistrationOptions());
  if (registration.ok()) {
    EXPECT_LE(registration->rigid.num_inliers, 5) << registration->BriefReport();
  } else {
    EXPECT_EQ(registration.status().code(), absl::StatusCode::kFailedPrecondition) << registration.status();
  }
  std::vector<Eigen::Vector3d> scaled;
  for (const Eigen::Vector3d& p : points.sfm) scaled.push_back(2.7 * p);
  const auto rigid = EstimateRigidRobust(scaled, shuffled, RigidOptions());
  if (rigid.ok()) {
    EXPECT_LE(rigid->num_inliers, 5) << rigid->BriefReport();
  } else {
    EXPECT_EQ(rigid.status().code(), absl::StatusCode::kFailedPrecondition) << rigid.status();
  }
}

TEST(RegistrationTest, ExactlyThreeInlierPairsSuffice) {
  const ControlPoints points = MakeControlPoints(3, 0.0, 0.0, 9);
  RegistrationOptions options;
  options.scale.min_pair_distance_fraction = 0.0;
  const auto report = RegisterSfmToDepth(points.sfm, points.depth, options);
  ASSERT_TRUE(report.ok()) << report.status();
  EXPECT_NEAR(report->depthworld_from_sfm.scale, 2.7, 1e-6);
}

}  // namespace
}  // namespace rgbd
