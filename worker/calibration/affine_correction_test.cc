#include "worker/calibration/affine_correction.h"

#include <random>

#include <gtest/gtest.h>

namespace rgbd::calibration {
namespace {

TEST(DepthToColorAffine, RecoversExactAffine) {
  AffineCorrection truth;
  truth.affine = {1.02, 0.01, -12.5, -0.008, 0.995, 7.25};
  std::vector<Eigen::Vector2d> depth, color;
  for (int i = 0; i < 20; ++i) {
    const Eigen::Vector2d p(30.0 * (i % 5) + 100.0, 25.0 * (i / 5) + 80.0);
    depth.push_back(p);
    color.push_back(truth.Apply(p));
  }
  const auto fit = FitDepthToColorAffine(depth, color);
  ASSERT_TRUE(fit.ok()) << fit.status();
  for (int i = 0; i < 6; ++i) EXPECT_NEAR(fit->affine[i], truth.affine[i], 1e-9) << i;
  EXPECT_LT(fit->rms_px, 1e-9);
  EXPECT_EQ(fit->num_points, 20);
}

TEST(DepthToColorAffine, LeastSquaresWithNoise) {
  AffineCorrection truth;
  truth.affine = {0.98, -0.02, 20.0, 0.015, 1.01, -4.0};
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> where(0.0, 640.0);
  std::normal_distribution<double> noise(0.0, 0.5);
  std::vector<Eigen::Vector2d> depth, color;
  for (int i = 0; i < 400; ++i) {
    const Eigen::Vector2d p(where(rng), 0.75 * where(rng));
    depth.push_back(p);
    color.push_back(truth.Apply(p) + Eigen::Vector2d(noise(rng), noise(rng)));
  }
  const auto fit = FitDepthToColorAffine(depth, color);
  ASSERT_TRUE(fit.ok()) << fit.status();
  // The residual RMS of a 2-D fit with sigma 0.5 per axis is about 0.5 * sqrt(2).
  EXPECT_NEAR(fit->rms_px, 0.5 * std::sqrt(2.0), 0.06);
  for (const Eigen::Vector2d& p : {Eigen::Vector2d(0, 0), Eigen::Vector2d(640, 480), Eigen::Vector2d(320, 240)}) {
    EXPECT_LT((fit->Apply(p) - truth.Apply(p)).norm(), 0.3);
  }
}

TEST(DepthToColorAffine, RejectsDegenerateInput) {
  const std::vector<Eigen::Vector2d> line = {{0, 0}, {1, 1}, {2, 2}, {3, 3}};
  EXPECT_FALSE(FitDepthToColorAffine(line, line).ok());
  const std::vector<Eigen::Vector2d> two = {{0, 0}, {1, 0}};
  EXPECT_FALSE(FitDepthToColorAffine(two, two).ok());
  const std::vector<Eigen::Vector2d> three = {{0, 0}, {1, 0}, {0, 1}};
  EXPECT_FALSE(FitDepthToColorAffine(three, two).ok());
  EXPECT_TRUE(FitDepthToColorAffine(three, three).ok());
}

}  // namespace
}  // namespace rgbd::calibration
