#include "worker/optimization/loop_closure.h"

#include <random>
#include <vector>

#include <gtest/gtest.h>

namespace rgbd {
namespace {

// Landmarks with a fixed random descriptor each; a key frame sees a range of them (descriptor
// noise added), with depth points in its camera frame from `world_from_camera`.
struct DescriptorWorld {
  std::vector<Eigen::Vector3d> landmarks;
  cv::Mat descriptors;  // one row per landmark
};

DescriptorWorld MakeWorld(int count, uint64_t seed) {
  DescriptorWorld world;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  std::uniform_real_distribution<float> positive(0.0f, 1.0f);
  world.descriptors.create(count, 128, CV_32F);
  for (int i = 0; i < count; ++i) {
    world.landmarks.emplace_back(1.5 * uniform(rng), 1.0 * uniform(rng), 3.0 + uniform(rng));
    for (int d = 0; d < 128; ++d) world.descriptors.at<float>(i, d) = positive(rng);
  }
  return world;
}

LoopKeyFrame View(const DescriptorWorld& world, int frame, const Rigid3d& world_from_camera, int first, int last,
                  uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<float> noise(0.0f, 0.02f);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  LoopKeyFrame key_frame;
  key_frame.frame = frame;
  const int n = last - first;
  key_frame.features.descriptors.create(n, 128, CV_32F);
  for (int k = 0; k < n; ++k) {
    const int landmark = first + k;
    for (int d = 0; d < 128; ++d) {
      key_frame.features.descriptors.at<float>(k, d) = world.descriptors.at<float>(landmark, d) + noise(rng);
    }
    const Eigen::Vector3d point = world_from_camera.inverse() * world.landmarks[landmark];
    key_frame.features.raw_pixels.emplace_back(525 * point.x() / point.z() + 320, 525 * point.y() / point.z() + 240);
    key_frame.features.undistorted_pixels.push_back(key_frame.features.raw_pixels.back());
    key_frame.points_in_camera.push_back(point);
    key_frame.has_point.push_back(uniform(rng) > 0.1);  // 10 % holes in the depth
  }
  return key_frame;
}

Rigid3d Pose(double yaw, const Eigen::Vector3d& translation) {
  return MakeRigid3d(Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitY())), translation);
}

TEST(LoopClosureTest, FindsTheRevisitAndIgnoresUnrelatedFrames) {
  const DescriptorWorld world = MakeWorld(600, 1);
  std::vector<Rigid3d> world_from_camera(100, Rigid3d::Identity());
  world_from_camera[0] = Pose(0.0, {0, 0, 0});
  world_from_camera[40] = Pose(0.15, {0.2, 0.0, 0.1});   // revisits frame 0's view
  world_from_camera[80] = Pose(0.1, {0.1, 0.0, 0.0});    // near in pose, but sees other landmarks
  std::vector<LoopKeyFrame> key_frames;
  key_frames.push_back(View(world, 0, world_from_camera[0], 0, 250, 10));
  key_frames.push_back(View(world, 40, world_from_camera[40], 50, 300, 11));
  key_frames.push_back(View(world, 80, world_from_camera[80], 350, 600, 12));
  LoopClosureOptions options;
  // The estimates carry drift: perturb frame 40's estimate by 10 cm.
  std::vector<Rigid3d> estimates = world_from_camera;
  estimates[40].translation() += Eigen::Vector3d(0.1, 0.0, 0.0);
  LoopClosureStats stats;
  absl::StatusOr<std::vector<LoopEdge>> loops = DetectLoopClosures(key_frames, estimates, options, &stats);
  ASSERT_TRUE(loops.ok()) << loops.status();
  ASSERT_EQ(loops->size(), 1u);
  const LoopEdge& loop = loops->front();
  EXPECT_EQ(loop.frame_a, 0);
  EXPECT_EQ(loop.frame_b, 40);
  const Rigid3d truth = world_from_camera[0].inverse() * world_from_camera[40];
  EXPECT_LT((loop.a_from_b.translation() - truth.translation()).norm(), 1e-3);
  EXPECT_LT(RotationAngleDeg(loop.a_from_b.inverse() * truth), 0.1);
  EXPECT_GT(loop.points_in_a.size(), 100u);
  EXPECT_EQ(stats.verified, 1);
  EXPECT_EQ(stats.pairs_considered, 3);
}

TEST(LoopClosureTest, PoseProximityGatesCandidates) {
  const DescriptorWorld world = MakeWorld(300, 2);
  std::vector<Rigid3d> world_from_camera(50, Rigid3d::Identity());
  world_from_camera[30] = Pose(0.1, {0.1, 0, 0});
  std::vector<LoopKeyFrame> key_frames;
  key_frames.push_back(View(world, 0, world_from_camera[0], 0, 250, 20));
  key_frames.push_back(View(world, 30, world_from_camera[30], 20, 280, 21));
  std::vector<Rigid3d> far_estimates = world_from_camera;
  far_estimates[30].translation() = Eigen::Vector3d(5, 0, 0);  // the estimates put it far away
  LoopClosureStats stats;
  absl::StatusOr<std::vector<LoopEdge>> loops = DetectLoopClosures(key_frames, far_estimates, {}, &stats);
  ASSERT_TRUE(loops.ok());
  EXPECT_TRUE(loops->empty());
  EXPECT_EQ(stats.pose_candidates, 0);
  // Too close in time: not a loop candidate either.
  LoopClosureOptions options;
  options.min_frame_gap = 31;
  loops = DetectLoopClosures(key_frames, world_from_camera, options, &stats);
  ASSERT_TRUE(loops.ok());
  EXPECT_TRUE(loops->empty());
  EXPECT_EQ(stats.pairs_considered, 0);
}

TEST(LoopClosureTest, VerificationRejectsInconsistentMatches) {
  const DescriptorWorld world = MakeWorld(300, 3);
  const LoopKeyFrame a = View(world, 0, Rigid3d::Identity(), 0, 200, 30);
  const LoopKeyFrame b = View(world, 40, Pose(0.1, {0.1, 0, 0}), 0, 200, 31);
  std::vector<FeatureMatch> matches;
  std::mt19937_64 rng(5);
  std::vector<int> permutation(200);
  for (int k = 0; k < 200; ++k) permutation[k] = k;
  std::shuffle(permutation.begin(), permutation.end(), rng);
  for (int k = 0; k < 200; ++k) matches.push_back({k, permutation[k], 0.0f});  // random pairs
  LoopEdge edge;
  EXPECT_FALSE(VerifyLoop(a, b, matches, LoopClosureOptions(), &edge));
  matches.clear();
  for (int k = 0; k < 200; ++k) matches.push_back({k, k < 120 ? k : permutation[k], 0.0f});  // 60 % right
  EXPECT_TRUE(VerifyLoop(a, b, matches, LoopClosureOptions(), &edge));
  EXPECT_GT(edge.points_in_a.size(), 90u);
}

TEST(LoopClosureTest, RejectsBadOptions) {
  LoopClosureOptions options;
  options.min_inliers = 1;
  std::string why;
  EXPECT_FALSE(options.Check(&why));
  std::vector<LoopKeyFrame> key_frames(1);
  key_frames[0].frame = 3;
  EXPECT_FALSE(DetectLoopClosures(key_frames, {}, LoopClosureOptions()).ok());
}

}  // namespace
}  // namespace rgbd
