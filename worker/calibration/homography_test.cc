#include "worker/calibration/homography.h"

#include <random>

#include <gtest/gtest.h>

namespace rgbd::calibration {
namespace {

Eigen::Matrix3d TrueHomography() {
  Eigen::Matrix3d h;
  h << 520.0, 35.0, 300.0, -20.0, 510.0, 220.0, 0.2, -0.15, 1.0;
  return h;
}

std::vector<Eigen::Vector2d> Grid(int cols, int rows, double step) {
  std::vector<Eigen::Vector2d> points;
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c) points.emplace_back(c * step, r * step);
  return points;
}

TEST(HomographyDlt, ExactFromFourPoints) {
  const Eigen::Matrix3d truth = TrueHomography();
  const std::vector<Eigen::Vector2d> plane = {{0, 0}, {0.2, 0}, {0.2, 0.15}, {0.0, 0.12}};
  std::vector<Eigen::Vector2d> image;
  for (const auto& p : plane) image.push_back(ApplyHomography(truth, p));
  const auto estimate = EstimateHomographyDlt(plane, image);
  ASSERT_TRUE(estimate.ok()) << estimate.status();
  EXPECT_LT((*estimate - truth).norm() / truth.norm(), 1e-9);
}

TEST(HomographyDlt, OverdeterminedWithNoiseIsAccurate) {
  const Eigen::Matrix3d truth = TrueHomography();
  const std::vector<Eigen::Vector2d> plane = Grid(9, 6, 0.025);
  std::mt19937 rng(7);
  std::normal_distribution<double> noise(0.0, 0.2);
  std::vector<Eigen::Vector2d> image;
  for (const auto& p : plane) image.push_back(ApplyHomography(truth, p) + Eigen::Vector2d(noise(rng), noise(rng)));
  const auto estimate = EstimateHomographyDlt(plane, image);
  ASSERT_TRUE(estimate.ok()) << estimate.status();
  double worst = 0.0;
  for (const auto& p : plane) worst = std::max(worst, (ApplyHomography(*estimate, p) - ApplyHomography(truth, p)).norm());
  EXPECT_LT(worst, 0.3);  // the fit averages the 0.2 px noise of 54 points
}

TEST(HomographyDlt, RejectsTooFewAndCollinearPoints) {
  const Eigen::Matrix3d truth = TrueHomography();
  std::vector<Eigen::Vector2d> plane = {{0, 0}, {1, 0}, {2, 0}};
  std::vector<Eigen::Vector2d> image;
  for (const auto& p : plane) image.push_back(ApplyHomography(truth, p));
  EXPECT_FALSE(EstimateHomographyDlt(plane, image).ok());
  plane.push_back({3, 0});
  plane.push_back({4, 0});
  image.push_back(ApplyHomography(truth, plane[3]));
  image.push_back(ApplyHomography(truth, plane[4]));
  EXPECT_FALSE(EstimateHomographyDlt(plane, image).ok());
  image.pop_back();
  EXPECT_FALSE(EstimateHomographyDlt(plane, image).ok());  // count mismatch
}

}  // namespace
}  // namespace rgbd::calibration
