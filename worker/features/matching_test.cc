#include "worker/features/matching.h"

#include <random>

#include <gtest/gtest.h>

#include "tests/testing/synthetic_scene.h"

namespace rgbd {
namespace {

class MatchingTest : public ::testing::Test {
 protected:
  void SetUp() override {
    poses_ = testing::CircularTrajectory(20, 0.5, 0.1);
    frame_a_ = scene_.Render(poses_[0]);
    frame_b_ = scene_.Render(poses_[3]);
    camera_ = scene_.calibration().color;
    a_ = *ExtractSiftFeatures(frame_a_.color, camera_);
    b_ = *ExtractSiftFeatures(frame_b_.color, camera_);
  }
  // Whether match m is geometrically right: a's pixel lifted with a's exact depth lands within
  // `tolerance_px` of b's pixel.
  bool IsCorrect(const FeatureMatch& m, double tolerance_px) const {
    const Eigen::Vector2d& pa = a_.raw_pixels[m.index_a];
    const int u = static_cast<int>(std::lround(pa.x())), v = static_cast<int>(std::lround(pa.y()));
    const double z = frame_a_.depth.at<uint16_t>(v, u) / 5000.0;
    if (!(z > 0)) return false;
    const Eigen::Vector3d in_b = poses_[3].inverse() * poses_[0] * camera_.Unproject(pa, z);
    return (camera_.Project(in_b) - b_.raw_pixels[m.index_b]).norm() < tolerance_px;
  }

  testing::SyntheticScene scene_{testing::SyntheticSceneOptions{}};
  std::vector<Rigid3d> poses_;
  RgbdFrame frame_a_, frame_b_;
  PinholeCamera camera_;
  FrameFeatures a_, b_;
};

TEST_F(MatchingTest, RatioAndSymmetricMatchingThenRansacGivesCorrectMatches) {
  const std::vector<FeatureMatch> matches = MatchFeatures(a_, b_);
  ASSERT_GT(matches.size(), 100u);
  const VerificationResult verified = VerifyMatches(a_, b_, matches);
  ASSERT_NE(verified.model, TwoViewModel::kNone);
  ASSERT_GT(verified.inliers.size(), 100u);
  int correct = 0;
  for (const FeatureMatch& m : verified.inliers) correct += IsCorrect(m, 3.0);
  EXPECT_GE(correct, 0.95 * verified.inliers.size());
  // Symmetric: no key point of b is used twice.
  std::vector<int> used(b_.size(), 0);
  for (const FeatureMatch& m : matches) EXPECT_EQ(used[m.index_b]++, 0);
  // A prebuilt index gives the same matches up to FLANN's randomised trees.
  BuildMatchIndex(&a_);
  BuildMatchIndex(&b_);
  EXPECT_NEAR(static_cast<double>(MatchFeatures(a_, b_).size()), static_cast<double>(matches.size()),
              0.03 * matches.size());
}

// Search by projection: with the true relative pose, a's key points with a depth (half of them
// here; the rest are searched along their epipolar segments) find as many correct matches as FLANN
// over the whole frames, as cleanly; with the pose wrong by far more than the search radius
// (10 degrees: ~90 px) almost nothing is matched, so the prediction, not luck, did the work.
TEST_F(MatchingTest, GuidedMatchingWithTheRelativePoseFindsWhatFlannFinds) {
  auto points_of = [&](const FrameFeatures& f, const RgbdFrame& frame, bool every_other, std::vector<char>* has,
                       std::vector<Eigen::Vector3d>* points) {
    has->assign(f.size(), 0);
    points->assign(f.size(), Eigen::Vector3d::Zero());
    for (int k = 0; k < f.size(); ++k) {
      const Eigen::Vector2d& p = f.raw_pixels[k];
      const int u = static_cast<int>(std::lround(p.x())), v = static_cast<int>(std::lround(p.y()));
      const double z = frame.depth.at<uint16_t>(v, u) / 5000.0;
      if (!(z > 0) || (every_other && k % 2 == 1)) continue;
      (*has)[k] = 1;
      (*points)[k] = camera_.Unproject(p, z);
    }
  };
  std::vector<char> has_a, has_b;
  std::vector<Eigen::Vector3d> points_a, points_b;
  points_of(a_, frame_a_, true, &has_a, &points_a);
  points_of(b_, frame_b_, false, &has_b, &points_b);
  const Rigid3d b_from_a = poses_[3].inverse() * poses_[0];
  const PinholeCamera ideal = camera_.WithoutDistortion();
  const std::vector<FeatureMatch> guided =
      MatchFeaturesGuided(a_, b_, {&has_a, &points_a}, {&has_b, &points_b}, b_from_a, ideal, {}, {});
  const std::vector<FeatureMatch> flann = MatchFeatures(a_, b_);
  auto correct = [&](const std::vector<FeatureMatch>& matches) {
    int n = 0;
    for (const FeatureMatch& m : matches) n += IsCorrect(m, 3.0);
    return n;
  };
  int guided_without_depth = 0;
  for (const FeatureMatch& m : guided) guided_without_depth += has_a[m.index_a] ? 0 : IsCorrect(m, 3.0);
  ASSERT_GT(flann.size(), 100u);
  EXPECT_GE(correct(guided), 0.95 * correct(flann));
  EXPECT_GE(correct(guided), 0.95 * guided.size());
  EXPECT_GT(guided_without_depth, 0.3 * correct(guided));  // the epipolar segments find theirs too
  std::vector<int> used(b_.size(), 0);
  for (const FeatureMatch& m : guided) EXPECT_EQ(used[m.index_b]++, 0);

  Rigid3d wrong = b_from_a;
  wrong.linear() =
      Eigen::AngleAxisd(10.0 * M_PI / 180.0, Eigen::Vector3d::UnitY()).toRotationMatrix() * b_from_a.rotation();
  const std::vector<FeatureMatch> misled =
      MatchFeaturesGuided(a_, b_, {&has_a, &points_a}, {&has_b, &points_b}, wrong, ideal, {}, {});
  EXPECT_LT(correct(misled), 0.05 * correct(guided));
  EXPECT_TRUE(
      MatchFeaturesGuided(a_, FrameFeatures(), {&has_a, &points_a}, {&has_b, &points_b}, b_from_a, ideal, {}, {})
          .empty());
}

TEST_F(MatchingTest, RansacRejectsInjectedFalseMatches) {
  std::vector<FeatureMatch> matches = VerifyMatches(a_, b_, MatchFeatures(a_, b_)).inliers;
  const size_t num_true = matches.size();
  std::mt19937 rng(3);
  std::uniform_int_distribution<int> any_b(0, b_.size() - 1);
  std::vector<FeatureMatch> false_matches;
  for (size_t k = 0; k < num_true / 4; ++k) {
    FeatureMatch m{matches[k].index_a, any_b(rng), 0.0f};
    if (!IsCorrect(m, 10.0)) false_matches.push_back(m);
  }
  matches.insert(matches.end(), false_matches.begin(), false_matches.end());
  const VerificationResult verified = VerifyMatches(a_, b_, matches);
  int false_kept = 0;
  for (const FeatureMatch& m : verified.inliers) false_kept += !IsCorrect(m, 10.0);
  EXPECT_LT(false_kept, 0.1 * false_matches.size());
  EXPECT_GE(verified.inliers.size(), 0.9 * num_true);
}

TEST_F(MatchingTest, DegenerateInputsAreRejectedAsAWhole) {
  EXPECT_TRUE(MatchFeatures(a_, FrameFeatures()).empty());
  EXPECT_TRUE(MatchFeatures(FrameFeatures(), b_).empty());
  std::vector<FeatureMatch> few = MatchFeatures(a_, b_);
  few.resize(10);
  const VerificationResult verified = VerifyMatches(a_, b_, few);
  EXPECT_EQ(verified.model, TwoViewModel::kNone);
  EXPECT_EQ(verified.num_rejected(), 10);
  std::string why;
  VerificationOptions bad;
  bad.min_matches = 3;
  EXPECT_FALSE(bad.Check(&why));
}

}  // namespace
}  // namespace rgbd
