#include "worker/estimators/ransac.h"

#include <random>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/QR>
#include <gtest/gtest.h>

namespace rgbd {
namespace {

// y = slope * x + intercept, fitted by least squares: the simplest estimator of the concept.
struct LineEstimator {
  using X_t = double;
  using Y_t = double;
  using M_t = Eigen::Vector2d;  // (slope, intercept)
  static constexpr int kMinNumSamples = 2;
  static std::vector<M_t> Estimate(const std::vector<X_t>& x, const std::vector<Y_t>& y) {
    Eigen::MatrixXd design(x.size(), 2);
    Eigen::VectorXd rhs(x.size());
    for (size_t i = 0; i < x.size(); ++i) {
      design(i, 0) = x[i];
      design(i, 1) = 1.0;
      rhs(i) = y[i];
    }
    const Eigen::ColPivHouseholderQR<Eigen::MatrixXd> qr(design);
    if (qr.rank() < 2) return {};
    return {qr.solve(rhs)};
  }
  static void Residuals(const std::vector<X_t>& x, const std::vector<Y_t>& y, const M_t& line,
                        std::vector<double>* residuals) {
    residuals->resize(x.size());
    for (size_t i = 0; i < x.size(); ++i) (*residuals)[i] = std::abs(y[i] - (line(0) * x[i] + line(1)));
  }
};
static_assert(RansacEstimator<LineEstimator>);

struct LineData {
  std::vector<double> x, y;
  std::vector<bool> is_inlier;
};

LineData MakeLine(int num_points, double outlier_fraction, double noise, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> uniform(-10.0, 10.0);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::normal_distribution<double> gauss(0.0, noise > 0 ? noise : 1.0);
  LineData data;
  for (int i = 0; i < num_points; ++i) {
    const double x = uniform(rng);
    const bool inlier = unit(rng) >= outlier_fraction;
    double y = 0.5 * x - 2.0 + (noise > 0 ? gauss(rng) : 0.0);
    if (!inlier) y += (unit(rng) < 0.5 ? -1.0 : 1.0) * (1.0 + 20.0 * unit(rng));  // >= 1 off the line
    data.x.push_back(x);
    data.y.push_back(y);
    data.is_inlier.push_back(inlier);
  }
  return data;
}

TEST(RansacOptionsTest, CheckRejectsBadFields) {
  std::string why;
  RansacOptions options;
  EXPECT_FALSE(options.Check(&why));  // max_error defaults to 0: must be set
  EXPECT_NE(why.find("max_error"), std::string::npos);
  options.max_error = 0.1;
  EXPECT_TRUE(options.Check(&why));
  options.confidence = 1.0;
  EXPECT_FALSE(options.Check(&why));
  options.confidence = 0.99;
  options.min_num_trials = options.max_num_trials + 1;
  EXPECT_FALSE(options.Check(&why));
  options.min_num_trials = 0;
  options.sample_size = -1;
  EXPECT_FALSE(options.Check(nullptr));
}

TEST(RansacTest, RequiredTrialsFollowsTheFormula) {
  // w = 0.5, s = 2: log(0.01) / log(0.75) = 16.008 -> 17.
  EXPECT_EQ(RansacRequiredTrials(50, 100, 2, 0.99), 17);
  EXPECT_EQ(RansacRequiredTrials(100, 100, 5, 0.99), 1);
  EXPECT_GT(RansacRequiredTrials(1, 1000, 5, 0.99), 1000000);
}

TEST(RansacTest, LineFittingFindsExactlyTheInliers) {
  const LineData data = MakeLine(200, 0.4, 0.0, 7);
  RansacOptions options;
  options.max_error = 0.5;
  options.random_seed = 3;
  const RANSAC<LineEstimator> ransac(options);
  const auto report = ransac.Estimate(data.x, data.y);
  ASSERT_TRUE(report.success);
  EXPECT_GT(report.num_trials, 0);
  EXPECT_LE(report.num_trials, options.max_num_trials);
  EXPECT_EQ(report.inlier_mask, data.is_inlier);
  EXPECT_NEAR(report.model(0), 0.5, 1e-9);
  EXPECT_NEAR(report.model(1), -2.0, 1e-9);
}

TEST(RansacTest, NoisyLineRefitOnInliersIsAccurate) {
  const LineData data = MakeLine(400, 0.4, 0.05, 11);
  RansacOptions options;
  options.max_error = 0.25;  // 5 sigma
  options.random_seed = 5;
  const auto report = RANSAC<LineEstimator>(options).Estimate(data.x, data.y);
  ASSERT_TRUE(report.success);
  int wrong = 0;
  std::vector<double> inlier_x, inlier_y;
  for (size_t i = 0; i < data.x.size(); ++i) {
    wrong += report.inlier_mask[i] != data.is_inlier[i] ? 1 : 0;
    if (report.inlier_mask[i]) {
      inlier_x.push_back(data.x[i]);
      inlier_y.push_back(data.y[i]);
    }
  }
  EXPECT_LE(wrong, 2);
  const auto refit = LineEstimator::Estimate(inlier_x, inlier_y);
  ASSERT_EQ(refit.size(), 1u);
  EXPECT_NEAR(refit[0](0), 0.5, 0.01);
  EXPECT_NEAR(refit[0](1), -2.0, 0.02);
}

TEST(RansacTest, SameSeedRepeatsDifferentSeedStillCorrect) {
  const LineData data = MakeLine(100, 0.3, 0.01, 13);
  RansacOptions options;
  options.max_error = 0.1;
  options.random_seed = 42;
  const auto first = RANSAC<LineEstimator>(options).Estimate(data.x, data.y);
  const auto second = RANSAC<LineEstimator>(options).Estimate(data.x, data.y);
  EXPECT_EQ(first.num_trials, second.num_trials);
  EXPECT_EQ(first.model, second.model);
  options.random_seed = 43;
  const auto third = RANSAC<LineEstimator>(options).Estimate(data.x, data.y);
  EXPECT_EQ(third.inlier_mask, first.inlier_mask);
}

TEST(RansacTest, TooFewDataOrAllDegenerateSamplesFail) {
  RansacOptions options;
  options.max_error = 0.1;
  const auto too_few = RANSAC<LineEstimator>(options).Estimate({1.0}, {2.0});
  EXPECT_FALSE(too_few.success);
  EXPECT_EQ(too_few.num_trials, 0);
  // All x equal: every sample is rank-deficient, so no model at all.
  options.max_num_trials = 50;
  const auto degenerate = RANSAC<LineEstimator>(options).Estimate({1.0, 1.0, 1.0, 1.0}, {0.0, 1.0, 2.0, 3.0});
  EXPECT_FALSE(degenerate.success);
  EXPECT_EQ(degenerate.num_trials, 50);
}

TEST(RansacTest, LargerSampleSizeAndMinTrials) {
  const LineData data = MakeLine(100, 0.2, 0.0, 17);
  RansacOptions options;
  options.max_error = 0.5;
  options.sample_size = 5;
  options.min_num_trials = 100;
  const auto report = RANSAC<LineEstimator>(options).Estimate(data.x, data.y);
  ASSERT_TRUE(report.success);
  EXPECT_GE(report.num_trials, 100);
  EXPECT_EQ(report.inlier_mask, data.is_inlier);
}

}  // namespace
}  // namespace rgbd
