#include "worker/sfm/sfm_registration.h"

#include <cmath>

#include <gtest/gtest.h>

#include "worker/sfm/sfm_test_scene.h"

namespace rgbd {
namespace {

using testing_sfm::LookingAt;
using testing_sfm::MakeTracks;
using testing_sfm::RandomPoints;

RgbFrontEndResult SyntheticFrontEnd(const std::vector<Rigid3d>& world_from_camera, double depth_noise_m) {
  RgbFrontEndResult front_end;
  front_end.camera = PinholeCamera{};
  const std::vector<Eigen::Vector3d> points = RandomPoints(500, {0.4, 0, 2.5}, {1.8, 1.2, 0.6}, 31);
  front_end.tracks = MakeTracks(points, world_from_camera, front_end.camera, 0.5, depth_noise_m, 32);
  for (size_t i = 0; i < world_from_camera.size(); ++i) front_end.key_frames.push_back(static_cast<int>(i));
  return front_end;
}

std::vector<Rigid3d> Cameras() {
  std::vector<Rigid3d> cameras;
  for (int i = 0; i < 5; ++i) cameras.push_back(LookingAt({0.2 * i, 0.03 * i, 0.05 * (i % 2)}, {0.1 * i, 0, 2.5}));
  return cameras;
}

TEST(SfmRegistrationTest, RegistersKeyFramesIntoTheDepthWorld) {
  const std::vector<Rigid3d> world_from_camera = Cameras();
  const RgbFrontEndResult front_end = SyntheticFrontEnd(world_from_camera, 0.005);
  const absl::StatusOr<SfmRegistrationResult> result = RunSfmAndRegister(front_end, world_from_camera, {});
  ASSERT_TRUE(result.ok()) << result.status();
  ASSERT_TRUE(result->success) << result->BriefReport();
  EXPECT_EQ(result->key_frames.size(), 5u);
  EXPECT_GT(result->control_points.control_sfm.size(), 200u);
  EXPECT_GT(result->check_points.num_points, 50);
  // 0.5 px noise at 2-3 m over a 0.8 m span of cameras: about 1-2 cm of triangulation error in depth.
  for (int axis = 0; axis < 3; ++axis) EXPECT_LT(result->check_points.rmse[axis], 0.03) << axis;
  // The scale is metres per baseline unit: the initial pair's true baseline.
  const double true_baseline = (world_from_camera[result->sfm.initial_frame_a].translation() -
                                world_from_camera[result->sfm.initial_frame_b].translation()).norm();
  EXPECT_NEAR(result->registration.depthworld_from_sfm.scale, true_baseline, 0.01 * true_baseline);
  for (size_t k = 0; k < result->key_frames.size(); ++k) {
    const Rigid3d& truth = world_from_camera[result->key_frames[k]];
    EXPECT_LT((result->depthworld_from_camera[k].translation() - truth.translation()).norm(), 0.01) << k;
    EXPECT_LT(RotationAngleDeg(truth.inverse() * result->depthworld_from_camera[k]), 0.2) << k;
  }
}

TEST(SfmRegistrationTest, PaperControlPointsFromTheBestDepthFrame) {
  const std::vector<Rigid3d> world_from_camera = Cameras();
  const RgbFrontEndResult front_end = SyntheticFrontEnd(world_from_camera, 0.005);
  SfmRegistrationOptions options;
  options.control_points.source = DepthPointSource::kBestDepthFrame;
  const absl::StatusOr<SfmRegistrationResult> result = RunSfmAndRegister(front_end, world_from_camera, options);
  ASSERT_TRUE(result.ok()) << result.status();
  ASSERT_TRUE(result->success) << result->BriefReport();
  EXPECT_GE(result->control_points.depth_frame, 0);
  for (int axis = 0; axis < 3; ++axis) EXPECT_LT(result->check_points.rmse[axis], 0.02) << axis;
}

TEST(SfmRegistrationTest, PointsWithoutDepthAreDiscarded) {
  const std::vector<Rigid3d> world_from_camera = Cameras();
  RgbFrontEndResult front_end = SyntheticFrontEnd(world_from_camera, 0.0);
  for (size_t k = 0; k < front_end.tracks.size(); k += 2) front_end.tracks[k].point_from_depth = false;
  const std::vector<Track> tracks = front_end.KeyFrameTracks(2);
  const absl::StatusOr<SfmResult> sfm = RunIncrementalSfm(tracks, front_end.camera, front_end.key_frames, {});
  ASSERT_TRUE(sfm.ok() && sfm->success);
  const absl::StatusOr<ControlPoints> points = SelectControlPoints(*sfm, tracks, world_from_camera, {});
  ASSERT_TRUE(points.ok());
  EXPECT_GT(points->num_without_depth, sfm->num_points / 3);
  EXPECT_EQ(points->num_without_depth + points->control_sfm.size() + points->check_sfm.size() +
                points->num_check_beyond_depth,
            static_cast<size_t>(sfm->num_points));
  for (int track : points->control_tracks) EXPECT_TRUE(tracks[track].point_from_depth);
}

TEST(SfmRegistrationTest, FailuresAreReportedNotThrown) {
  std::vector<Rigid3d> world_from_camera;
  for (int i = 0; i < 3; ++i) world_from_camera.push_back(LookingAt({0, 0, 0}, {0.2 * i, 0, 2.5}));
  const RgbFrontEndResult front_end = SyntheticFrontEnd(world_from_camera, 0.0);
  const absl::StatusOr<SfmRegistrationResult> result = RunSfmAndRegister(front_end, world_from_camera, {});
  ASSERT_TRUE(result.ok());
  EXPECT_FALSE(result->success);
  EXPECT_FALSE(result->message.empty());
  // Too few poses for the key frames: an error.
  EXPECT_FALSE(RunSfmAndRegister(front_end, {Rigid3d::Identity()}, {}).ok());
}

}  // namespace
}  // namespace rgbd
