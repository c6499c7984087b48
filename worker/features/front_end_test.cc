#include "worker/features/front_end.h"

#include <gtest/gtest.h>

#include "tests/testing/synthetic_scene.h"

namespace rgbd {
namespace {

TEST(RgbFrontEndTest, RunsOnASyntheticSequenceWithExactPoses) {
  const testing::SyntheticScene scene{testing::SyntheticSceneOptions{}};
  const std::vector<Rigid3d> poses = testing::CircularTrajectory(12, 0.5, 0.06);  // ~1.8 cm steps
  const FrameLoader loader = [&](int i) -> absl::StatusOr<RgbdFrame> { return scene.Render(poses[i], i); };
  absl::StatusOr<RgbFrontEndResult> result = RunRgbFrontEnd(12, loader, scene.calibration(), poses);
  ASSERT_TRUE(result.ok()) << result.status();
  SCOPED_TRACE(result->BriefReport());
  ASSERT_FALSE(result->key_frames.empty());
  EXPECT_EQ(result->key_frames[0], 0);
  // Eq. 8: every later key frame is > 10 cm from the previous one, and no frame between two key
  // frames was.
  for (size_t k = 1; k < result->key_frames.size(); ++k) {
    const int key = result->key_frames[k], previous = result->key_frames[k - 1];
    EXPECT_GT((poses[key].translation() - poses[previous].translation()).norm(), 0.10);
    for (int i = previous + 1; i < key; ++i) {
      EXPECT_FALSE(result->frames[i].is_key_frame);
      EXPECT_LE((poses[i].translation() - poses[previous].translation()).norm(), 0.10);
    }
  }
  EXPECT_GE(result->key_frames.size(), 2u);
  // Counts are consistent and Algorithm 1 keeps most of the (correct) matches on exact data.
  const RejectionCounts& counts = result->rejection;
  EXPECT_GT(counts.matches_in, 1000);
  EXPECT_LE(counts.rejected_ransac + counts.rejected_depth_aided, counts.matches_in);
  EXPECT_LT(counts.rejected_depth_aided, 0.2 * (counts.matches_in - counts.rejected_ransac));
  ASSERT_GT(result->tracks.size(), 200u);
  // Kept tracks' points lie on the scene's surfaces, and their pixels are image inliers.
  int near_surface = 0;
  for (const Track& track : result->tracks) {
    ASSERT_TRUE(track.has_point);
    near_surface += scene.DistanceToSurface(track.point_in_world) < 0.02;
    EXPECT_GE(track.observations.size(), 2u);
  }
  EXPECT_GE(near_surface, 0.95 * result->tracks.size());
  EXPECT_FALSE(result->KeyFrameTracks(2).empty());
}

TEST(RgbFrontEndTest, BadInputsAreErrors) {
  const testing::SyntheticScene scene{testing::SyntheticSceneOptions{}};
  const std::vector<Rigid3d> poses = testing::CircularTrajectory(3);
  const FrameLoader loader = [&](int i) -> absl::StatusOr<RgbdFrame> { return scene.Render(poses[i], i); };
  EXPECT_FALSE(RunRgbFrontEnd(4, loader, scene.calibration(), poses).ok());  // 4 frames, 3 poses
  const FrameLoader failing = [](int) -> absl::StatusOr<RgbdFrame> { return absl::NotFoundError("gone"); };
  EXPECT_FALSE(RunRgbFrontEnd(3, failing, scene.calibration(), poses).ok());
  RgbFrontEndOptions options;
  options.match_window = 0;
  EXPECT_FALSE(RunRgbFrontEnd(3, loader, scene.calibration(), poses, options).ok());
  // No frames: an empty result, not a crash.
  absl::StatusOr<RgbFrontEndResult> empty = RunRgbFrontEnd(0, loader, scene.calibration(), {});
  ASSERT_TRUE(empty.ok());
  EXPECT_TRUE(empty->key_frames.empty());
}

}  // namespace
}  // namespace rgbd
