#include "worker/features/keyframes.h"

#include <gtest/gtest.h>

namespace rgbd {
namespace {

Rigid3d At(double x) {
  Rigid3d pose = Rigid3d::Identity();
  pose.translation().x() = x;
  return pose;
}

TEST(KeyFramesTest, NeedsBothBaselineAndNewContent) {
  // Eq. 8: R_c < 90 % and B_l > 10 cm.
  EXPECT_TRUE(DecideKeyFrame(At(0), At(0.15), 1000, 500).is_key_frame);
  EXPECT_FALSE(DecideKeyFrame(At(0), At(0.05), 1000, 500).is_key_frame);   // short baseline
  EXPECT_FALSE(DecideKeyFrame(At(0), At(0.15), 1000, 950).is_key_frame);   // too similar
  const KeyFrameDecision d = DecideKeyFrame(At(0), At(0.15), 1000, 500);
  EXPECT_NEAR(d.baseline_m, 0.15, 1e-12);
  EXPECT_NEAR(d.correspondence_ratio, 0.5, 1e-12);
  // No features: the overlap cannot be measured, not a key frame.
  EXPECT_FALSE(DecideKeyFrame(At(0), At(1.0), 0, 0).is_key_frame);
  KeyFrameOptions options;
  options.min_baseline_m = 0.2;
  EXPECT_FALSE(DecideKeyFrame(At(0), At(0.15), 1000, 500, options).is_key_frame);
  // The overlap floor (extension): little overlap forces a key frame even at a short baseline.
  KeyFrameOptions floor;
  floor.min_correspondence_ratio = 0.05;
  EXPECT_TRUE(DecideKeyFrame(At(0), At(0.01), 1000, 40, floor).is_key_frame);
  EXPECT_FALSE(DecideKeyFrame(At(0), At(0.01), 1000, 60, floor).is_key_frame);
  std::string why;
  options.max_correspondence_ratio = 1.5;
  EXPECT_FALSE(options.Check(&why));
}

}  // namespace
}  // namespace rgbd
