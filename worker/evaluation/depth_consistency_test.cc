#include "worker/evaluation/depth_consistency.h"

#include <gtest/gtest.h>

#include <cmath>

#include "tests/testing/synthetic_scene.h"

namespace rgbd {
namespace {

// A room with two boxes (so that no pair's surfaces are all parallel planes), 12 frames round a
// quarter turn, exact depth in metres.
struct Scene {
  std::vector<cv::Mat> depth;
  std::vector<double> timestamps;
  std::vector<Rigid3d> truth;
  PinholeCamera camera;
};

Scene RenderScene(double noise_at_1m) {
  testing::SyntheticSceneOptions options;
  options.boxes.push_back({{0.8, -0.6, 0.0}, {1.3, 0.2, 0.9}});
  options.boxes.push_back({{-1.2, 0.9, 0.0}, {-0.6, 1.4, 1.2}});
  options.depth_noise_sigma_at_1m = noise_at_1m;
  const testing::SyntheticScene scene(options);
  Scene out;
  out.camera = scene.calibration().depth;
  out.truth = testing::CircularTrajectory(12, 0.5, 0.15);
  for (size_t i = 0; i < out.truth.size(); ++i) {
    const RgbdFrame frame = scene.Render(out.truth[i], static_cast<int>(i));
    cv::Mat metres;
    frame.depth.convertTo(metres, CV_32F, 1.0 / options.depth_units_per_metre);
    out.depth.push_back(metres);
    out.timestamps.push_back(0.5 * static_cast<double>(i));  // 2 Hz: pairs a second apart exist
  }
  return out;
}

// Rendered once per noise level for all the tests (the ray casting dominates under the sanitizers).
const Scene& MakeScene(double noise_at_1m = 0.0) {
  static const Scene exact = RenderScene(0.0);
  static const Scene noisy = RenderScene(1.43e-3);
  return noise_at_1m > 0.0 ? noisy : exact;
}

// Every 8th pixel (the pipeline's 4th): enough samples for every assertion, a quarter of the work.
DepthConsistencyOptions TestOptions() {
  DepthConsistencyOptions options;
  options.stride = 8;
  return options;
}

// Drift growing along the sequence: a yaw of `deg_per_frame` and `m_per_frame` sideways per frame.
std::vector<Rigid3d> Drifted(const std::vector<Rigid3d>& truth, double deg_per_frame, double m_per_frame) {
  std::vector<Rigid3d> out;
  for (size_t i = 0; i < truth.size(); ++i) {
    Rigid3d drift = Rigid3d::Identity();
    drift.linear() = Eigen::AngleAxisd(deg_per_frame * i * M_PI / 180.0, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    drift.translation() = Eigen::Vector3d(m_per_frame * i, 0.0, 0.0);
    out.push_back(drift * truth[i]);
  }
  return out;
}

TEST(DepthConsistencyTest, PairsAreFarApartInTimeAndOverlap) {
  const Scene& scene = MakeScene();
  DepthConsistencyOptions options = TestOptions();
  const auto pairs = SelectConsistencyPairs(scene.depth, scene.timestamps, scene.camera, scene.truth, options);
  ASSERT_FALSE(pairs.empty());
  for (const auto& [a, b] : pairs) {
    EXPECT_LT(a, b);
    EXPECT_GE(scene.timestamps[b] - scene.timestamps[a], options.min_time_gap_s);
  }
  options.min_overlap = 1.01;  // nothing overlaps that much
  EXPECT_TRUE(SelectConsistencyPairs(scene.depth, scene.timestamps, scene.camera, scene.truth, options).empty());
}

TEST(DepthConsistencyTest, TheTruePosesScoreBestAndDriftScoresWorseTheMoreThereIs) {
  const Scene& scene = MakeScene();
  const DepthConsistencyOptions options = TestOptions();
  const auto pairs = SelectConsistencyPairs(scene.depth, scene.timestamps, scene.camera, scene.truth, options);
  ASSERT_GE(pairs.size(), 10u);
  const DepthConsistencyScore truth = ScoreDepthConsistency(scene.depth, scene.camera, scene.truth, pairs, options);
  const DepthConsistencyScore small =
      ScoreDepthConsistency(scene.depth, scene.camera, Drifted(scene.truth, 0.1, 0.002), pairs, options);
  const DepthConsistencyScore large =
      ScoreDepthConsistency(scene.depth, scene.camera, Drifted(scene.truth, 0.4, 0.008), pairs, options);
  EXPECT_EQ(truth.pairs, static_cast<int>(pairs.size()));
  EXPECT_GT(truth.samples, 10000);
  // Exact depth at the true poses: only the pixel rounding of the association (a few mm at an
  // oblique wall) is left.
  EXPECT_LT(truth.median_abs_m, 0.003);
  EXPECT_LT(truth.truncated_mean_m, small.truncated_mean_m);
  EXPECT_LT(small.truncated_mean_m, large.truncated_mean_m);
  EXPECT_GT(large.median_abs_m, 0.01);  // 8 cm and 4 degrees of drift at the end
  EXPECT_GT(truth.within_truncation, large.within_truncation);
}

TEST(DepthConsistencyTest, SensorNoiseRaisesTheFloorButKeepsTheOrder) {
  const Scene& scene = MakeScene(1.43e-3);  // Kinect v1
  const DepthConsistencyOptions options = TestOptions();
  const auto pairs = SelectConsistencyPairs(scene.depth, scene.timestamps, scene.camera, scene.truth, options);
  const DepthConsistencyScore truth = ScoreDepthConsistency(scene.depth, scene.camera, scene.truth, pairs, options);
  const DepthConsistencyScore drifted =
      ScoreDepthConsistency(scene.depth, scene.camera, Drifted(scene.truth, 0.1, 0.002), pairs, options);
  EXPECT_GT(truth.median_abs_m, 0.001);
  EXPECT_LT(truth.truncated_mean_m, drifted.truncated_mean_m);
}

TEST(DepthConsistencyTest, AGrossErrorCountsOnlyAsTheTruncation) {
  const Scene& scene = MakeScene();
  DepthConsistencyOptions options = TestOptions();
  const auto pairs = SelectConsistencyPairs(scene.depth, scene.timestamps, scene.camera, scene.truth, options);
  std::vector<Rigid3d> poses = scene.truth;
  // One frame 1 m off: its pairs' samples are all beyond the truncation, or do not associate.
  poses[5].translation() += Eigen::Vector3d(0.0, 0.0, 1.0);
  const DepthConsistencyScore score = ScoreDepthConsistency(scene.depth, scene.camera, poses, pairs, options);
  EXPECT_LE(score.truncated_mean_m, options.truncation_m);
  EXPECT_GT(score.truncated_mean_m, 0.0);
  EXPECT_LT(score.within_truncation, 1.0);
}

TEST(DepthConsistencyTest, NoPairsScoreNothing) {
  const Scene& scene = MakeScene();
  const DepthConsistencyScore score = ScoreDepthConsistency(scene.depth, scene.camera, scene.truth, {}, TestOptions());
  EXPECT_EQ(score.pairs, 0);
  EXPECT_EQ(score.samples, 0);
  EXPECT_EQ(score.truncated_mean_m, 0.0);
  EXPECT_EQ(score.ToJson()["pairs"], 0);
}

}  // namespace
}  // namespace rgbd
