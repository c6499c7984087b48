#include "worker/sfm/two_view.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "worker/sfm/sfm_test_scene.h"

namespace rgbd {
namespace {

using testing_sfm::AngleBetweenDeg;
using testing_sfm::LookingAt;
using testing_sfm::RandomPoints;
using testing_sfm::RotationErrorDeg;

struct TwoViews {
  std::vector<Eigen::Vector2d> pixels_a, pixels_b;
  Rigid3d b_from_a;
};

TwoViews Project(const std::vector<Eigen::Vector3d>& points, const Rigid3d& world_from_a, const Rigid3d& world_from_b,
                 const PinholeCamera& camera, double noise, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> gauss(0.0, 1.0);
  TwoViews views;
  views.b_from_a = world_from_b.inverse() * world_from_a;
  for (const Eigen::Vector3d& p : points) {
    const Eigen::Vector3d pa = world_from_a.inverse() * p;
    const Eigen::Vector3d pb = world_from_b.inverse() * p;
    views.pixels_a.push_back(ProjectIdeal(camera, pa) + noise * Eigen::Vector2d(gauss(rng), gauss(rng)));
    views.pixels_b.push_back(ProjectIdeal(camera, pb) + noise * Eigen::Vector2d(gauss(rng), gauss(rng)));
  }
  return views;
}

TEST(RelativePoseTest, FivePointWithRefinementRecoversPoseAtOnePixelNoise) {
  const PinholeCamera camera;
  const std::vector<Eigen::Vector3d> points = RandomPoints(500, {0, 0, 3}, {2.0, 1.5, 1.5}, 3);
  const Rigid3d world_from_a = LookingAt({0, 0, 0}, {0, 0, 3});
  const Rigid3d world_from_b = LookingAt({0.5, 0.1, 0.05}, {0.2, -0.1, 3});
  const TwoViews views = Project(points, world_from_a, world_from_b, camera, 1.0, 11);
  RelativePoseOptions options;
  const RelativePoseResult result = EstimateRelativePose(views.pixels_a, views.pixels_b, camera, options);
  ASSERT_TRUE(result.success) << result.BriefReport();
  EXPECT_TRUE(result.refined);
  EXPECT_LT(RotationErrorDeg(result.b_from_a.rotation(), views.b_from_a.rotation()), 0.1) << result.BriefReport();
  EXPECT_LT(AngleBetweenDeg(result.b_from_a.translation(), views.b_from_a.translation()), 0.5);
  EXPECT_NEAR(result.b_from_a.translation().norm(), 1.0, 1e-9);
  EXPECT_GT(result.num_inliers, 480);
  EXPECT_GT(result.rmse_px, 0.5);
  EXPECT_LT(result.rmse_px, 1.2);
}

TEST(RelativePoseTest, OutliersAreRejected) {
  const PinholeCamera camera;
  const std::vector<Eigen::Vector3d> points = RandomPoints(500, {0, 0, 3}, {2.0, 1.5, 1.5}, 5);
  const Rigid3d world_from_a = LookingAt({0, 0, 0}, {0, 0, 3});
  const Rigid3d world_from_b = LookingAt({-0.4, 0.0, 0.1}, {0, 0, 3});
  TwoViews views = Project(points, world_from_a, world_from_b, camera, 0.5, 12);
  std::mt19937_64 rng(4);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::vector<bool> is_outlier(points.size(), false);
  for (size_t i = 0; i < points.size(); i += 4) {  // 25 % gross outliers
    views.pixels_b[i] = Eigen::Vector2d(u(rng) * 640, u(rng) * 480);
    is_outlier[i] = true;
  }
  const RelativePoseResult result = EstimateRelativePose(views.pixels_a, views.pixels_b, camera, {});
  ASSERT_TRUE(result.success) << result.BriefReport();
  int outliers_kept = 0;
  for (size_t i = 0; i < points.size(); ++i) outliers_kept += is_outlier[i] && result.inlier_mask[i];
  EXPECT_LE(outliers_kept, 3);
  EXPECT_LT(RotationErrorDeg(result.b_from_a.rotation(), views.b_from_a.rotation()), 0.1);
  EXPECT_LT(AngleBetweenDeg(result.b_from_a.translation(), views.b_from_a.translation()), 0.5);
}

TEST(RelativePoseTest, PureRotationIsReportedAsNoParallax) {
  const PinholeCamera camera;
  const std::vector<Eigen::Vector3d> points = RandomPoints(200, {0, 0, 3}, {1.5, 1.0, 0.8}, 6);
  const Rigid3d world_from_a = LookingAt({0, 0, 0}, {0, 0, 3});
  const Rigid3d world_from_b = LookingAt({0, 0, 0}, {0.5, 0.2, 3});
  const TwoViews views = Project(points, world_from_a, world_from_b, camera, 1.0, 13);
  const RelativePoseResult result = EstimateRelativePose(views.pixels_a, views.pixels_b, camera, {});
  EXPECT_FALSE(result.success);
  EXPECT_EQ(result.status, RelativePoseStatus::kNoParallax) << result.BriefReport();
}

TEST(RelativePoseTest, TooFewPointsAreReported) {
  const PinholeCamera camera;
  const std::vector<Eigen::Vector3d> points = RandomPoints(8, {0, 0, 3}, {1.5, 1.0, 0.8}, 7);
  const TwoViews views = Project(points, Rigid3d::Identity(), LookingAt({0.5, 0, 0}, {0, 0, 3}), camera, 0.0, 1);
  const RelativePoseResult result = EstimateRelativePose(views.pixels_a, views.pixels_b, camera, {});
  EXPECT_FALSE(result.success);
  EXPECT_EQ(result.status, RelativePoseStatus::kTooFewPoints);
  const RelativePoseResult empty = EstimateRelativePose({}, {}, camera, {});
  EXPECT_EQ(empty.status, RelativePoseStatus::kTooFewPoints);
}

TEST(RelativePoseTest, PointsOnALineAreReported) {
  const PinholeCamera camera;
  std::vector<Eigen::Vector3d> points;
  for (int i = 0; i < 100; ++i) points.push_back(Eigen::Vector3d(-1.0 + 0.02 * i, 0.3 - 0.004 * i, 3.0 + 0.01 * i));
  const TwoViews views = Project(points, Rigid3d::Identity(), LookingAt({0.5, 0.1, 0}, {0, 0, 3}), camera, 0.5, 2);
  const RelativePoseResult result = EstimateRelativePose(views.pixels_a, views.pixels_b, camera, {});
  EXPECT_FALSE(result.success);
  EXPECT_EQ(result.status, RelativePoseStatus::kCollinearPoints);
}

TEST(TriangulationTest, ExactWithoutNoise) {
  const PinholeCamera camera;
  const std::vector<Rigid3d> world_from_camera = {LookingAt({0, 0, 0}, {0, 0, 3}), LookingAt({0.4, 0, 0}, {0, 0, 3}),
                                                  LookingAt({0, 0.3, 0.2}, {0, 0, 3})};
  std::vector<Rigid3d> camera_from_world;
  for (const Rigid3d& p : world_from_camera) camera_from_world.push_back(p.inverse());
  for (const Eigen::Vector3d& point : RandomPoints(50, {0, 0, 3}, {1, 1, 0.5}, 8)) {
    std::vector<Eigen::Vector2d> pixels;
    for (const Rigid3d& c : camera_from_world) pixels.push_back(ProjectIdeal(camera, c * point));
    const TriangulationResult result = TriangulateMultiView(camera_from_world, pixels, camera, {});
    ASSERT_TRUE(result.ok()) << ToString(result.status);
    EXPECT_LT((result.point - point).norm(), 1e-9);
  }
}

// Two parallel cameras with baseline B: the depth error of a point at depth Z is, to first order,
// Z^2 / (f B) times the disparity error, whose standard deviation is sqrt(2) sigma_px. The measured
// errors, normalised by that prediction, must have an RMS near 1: the triangulation adds nothing
// beyond the noise and loses nothing to a poor solver.
TEST(TriangulationTest, AccuracyMatchesTheNoiseLevel) {
  const PinholeCamera camera;
  const double baseline = 0.3, sigma = 1.0;
  Rigid3d b_from_world = Rigid3d::Identity();
  b_from_world.translation() = Eigen::Vector3d(-baseline, 0, 0);
  const std::vector<Rigid3d> camera_from_world = {Rigid3d::Identity(), b_from_world};
  std::mt19937_64 rng(9);
  std::normal_distribution<double> gauss(0.0, sigma);
  double normalised_squared = 0.0, reprojection_squared = 0.0;
  int n = 0;
  TriangulationOptions gates;
  gates.min_triangulation_angle_deg = 0.0;
  gates.max_reprojection_error_px = 10.0;
  for (const Eigen::Vector3d& point : RandomPoints(2000, {0.15, 0, 3}, {0.8, 0.6, 0.5}, 10)) {
    std::vector<Eigen::Vector2d> pixels;
    for (const Rigid3d& c : camera_from_world)
      pixels.push_back(ProjectIdeal(camera, c * point) + Eigen::Vector2d(gauss(rng), gauss(rng)));
    const TriangulationResult result = TriangulateMultiView(camera_from_world, pixels, camera, gates);
    ASSERT_TRUE(result.ok()) << ToString(result.status);
    const double predicted = point.z() * point.z() / (camera.fx * baseline) * std::sqrt(2.0) * sigma;
    normalised_squared += std::pow((result.point - point).norm() / predicted, 2);
    for (size_t k = 0; k < 2; ++k) {
      reprojection_squared += (ProjectIdeal(camera, camera_from_world[k] * result.point) - pixels[k]).squaredNorm();
    }
    ++n;
  }
  const double normalised_rms = std::sqrt(normalised_squared / n);
  EXPECT_GT(normalised_rms, 0.85);
  EXPECT_LT(normalised_rms, 1.2);
  // Two views, 4 measurements, 3 unknowns: residual RMS per view = sigma sqrt(1 / 4) per axis pair.
  const double reprojection_rms = std::sqrt(reprojection_squared / (2.0 * n));
  EXPECT_NEAR(reprojection_rms, sigma * std::sqrt(0.5), 0.1 * sigma);
}

TEST(TriangulationTest, GatesReportBadPoints) {
  const PinholeCamera camera;
  const std::vector<Rigid3d> poses = {Rigid3d::Identity(), Rigid3d::Identity()};
  const TriangulationResult single = TriangulateMultiView({Rigid3d::Identity()}, {{320, 240}}, camera, {});
  EXPECT_EQ(single.status, TriangulationStatus::kTooFewViews);
  Rigid3d shifted = Rigid3d::Identity();
  shifted.translation() = Eigen::Vector3d(-0.5, 0, 0);
  // A point behind both cameras: rays that diverge in front.
  const TriangulationResult behind =
      TriangulateMultiView({Rigid3d::Identity(), shifted}, {{300, 240}, {340, 240}}, camera, {});
  EXPECT_EQ(behind.status, TriangulationStatus::kBehindCamera);
  // Far point from a short baseline: angle below 1 degree.
  Rigid3d short_baseline = Rigid3d::Identity();
  short_baseline.translation() = Eigen::Vector3d(-0.01, 0, 0);
  const Eigen::Vector3d far(0, 0, 10);
  const TriangulationResult small =
      TriangulateMultiView({Rigid3d::Identity(), short_baseline},
                           {ProjectIdeal(camera, far), ProjectIdeal(camera, short_baseline * far)}, camera, {});
  EXPECT_EQ(small.status, TriangulationStatus::kSmallAngle);
}

}  // namespace
}  // namespace rgbd
