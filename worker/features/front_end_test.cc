#include "worker/features/front_end.h"

#include <gtest/gtest.h>

#include <algorithm>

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

// Colour and depth images taken at different instants (as TUM's, up to 20 ms apart), with the
// initial poses at the depth instants (a depth odometry's): the front end must re-time the poses
// to the colour instants and read each key point's depth where its ray was at the depth instant.
TEST(RgbFrontEndTest, RetimesDepthInstantPosesToTheColourImages) {
  const testing::SyntheticScene scene{testing::SyntheticSceneOptions{}};
  // Even samples are the colour instants, odd ones the depth instants, 1/60 s apart.
  const int n = 8;
  const std::vector<Rigid3d> dense = testing::CircularTrajectory(2 * n + 1, 0.5, 0.08);
  std::vector<Rigid3d> depth_poses;
  for (int i = 0; i < n; ++i) depth_poses.push_back(dense[2 * i + 1]);
  const FrameLoader loader = [&](int i) -> absl::StatusOr<RgbdFrame> {
    RgbdFrame frame = scene.Render(dense[2 * i], i, (2 * i) / 60.0);
    frame.depth = scene.Render(dense[2 * i + 1], i).depth;
    frame.depth_timestamp = (2 * i + 1) / 60.0;
    return frame;
  };
  RgbFrontEndOptions options;
  options.pose_time = InitialPoseTime::kDepthTimestamp;
  absl::StatusOr<RgbFrontEndResult> result = RunRgbFrontEnd(n, loader, scene.calibration(), depth_poses, options);
  ASSERT_TRUE(result.ok()) << result.status();
  ASSERT_TRUE(result->poses_retimed);
  ASSERT_EQ(result->world_from_camera.size(), static_cast<size_t>(n));
  double worst_input_deg = 0.0;
  for (int i = 0; i < n; ++i) {
    // The interpolated pose at the colour instant against the pose the colour image was taken at.
    const Rigid3d error = dense[2 * i].inverse() * result->world_from_camera[i];
    EXPECT_LT(error.translation().norm(), 0.002) << i;
    EXPECT_LT(RotationAngleDeg(error), 0.1) << i;
    worst_input_deg = std::max(worst_input_deg, RotationAngleDeg(dense[2 * i].inverse() * depth_poses[i]));
  }
  EXPECT_GT(worst_input_deg, 0.3);  // the instants matter: the input poses are this far off
  int near_surface = 0;
  for (const Track& track : result->tracks) near_surface += scene.DistanceToSurface(track.point_in_world) < 0.02;
  EXPECT_GE(near_surface, 0.95 * result->tracks.size());
  // Without re-timing the input poses are taken as they are.
  options.retime_poses = false;
  absl::StatusOr<RgbFrontEndResult> plain = RunRgbFrontEnd(n, loader, scene.calibration(), depth_poses, options);
  ASSERT_TRUE(plain.ok());
  EXPECT_FALSE(plain->poses_retimed);
  EXPECT_TRUE(plain->world_from_camera[3].isApprox(depth_poses[3]));
}

// A camera that comes back: key frames are matched with earlier key frames looking the same way,
// which joins tracks across the return.
TEST(RgbFrontEndTest, MatchesKeyFramesWithEarlierOnesLookingTheSameWay) {
  const testing::SyntheticScene scene{testing::SyntheticSceneOptions{}};
  std::vector<Rigid3d> poses = testing::CircularTrajectory(6, 0.5, 0.15);
  for (int i = 4; i >= 0; i -= 2) poses.push_back(poses[i]);  // and back
  const FrameLoader loader = [&](int i) -> absl::StatusOr<RgbdFrame> { return scene.Render(poses[i], i); };
  RgbFrontEndOptions options;
  options.key_frames.min_correspondence_ratio = 0.5;  // many key frames
  absl::StatusOr<RgbFrontEndResult> result =
      RunRgbFrontEnd(static_cast<int>(poses.size()), loader, scene.calibration(), poses, options);
  ASSERT_TRUE(result.ok()) << result.status();
  SCOPED_TRACE(result->BriefReport());
  EXPECT_GT(result->key_frame_pairs, 0);
  EXPECT_GT(result->key_frame_pair_matches, 100);
  EXPECT_TRUE(result->key_frame_features.empty());  // not asked for
  options.key_frame_match_count = 0;
  options.keep_key_frame_features = true;  // kept even though no key-frame matching needs them
  absl::StatusOr<RgbFrontEndResult> sequential =
      RunRgbFrontEnd(static_cast<int>(poses.size()), loader, scene.calibration(), poses, options);
  ASSERT_TRUE(sequential.ok());
  EXPECT_EQ(sequential->key_frame_pairs, 0);
  ASSERT_EQ(sequential->key_frame_features.size(), sequential->key_frames.size());
  for (size_t k = 0; k < sequential->key_frames.size(); ++k) {
    const KeyFrameFeatures& kept = sequential->key_frame_features[k];
    EXPECT_EQ(kept.frame, sequential->key_frames[k]);
    EXPECT_GT(kept.features.size(), 50);
    EXPECT_EQ(kept.features.descriptors.rows, kept.features.size());  // descriptors not released
    EXPECT_EQ(kept.has_point.size(), static_cast<size_t>(kept.features.size()));
    EXPECT_EQ(kept.points_in_camera.size(), static_cast<size_t>(kept.features.size()));
    int with_depth = 0;
    for (size_t j = 0; j < kept.has_point.size(); ++j) {
      if (!kept.has_point[j]) continue;
      ++with_depth;
      EXPECT_GT(kept.points_in_camera[j].z(), 0.0);
    }
    EXPECT_GT(with_depth, kept.features.size() / 2);  // the synthetic scene has depth everywhere
  }
  // Longer key-frame tracks with the extra pairs.
  auto mean_views = [](const std::vector<Track>& tracks) {
    double views = 0.0;
    for (const Track& t : tracks) views += static_cast<double>(t.observations.size());
    return tracks.empty() ? 0.0 : views / static_cast<double>(tracks.size());
  };
  EXPECT_GT(mean_views(result->KeyFrameTracks(2)), mean_views(sequential->KeyFrameTracks(2)));
}

// Issue 24: FrameSelectionOptions describes a frame once the pose has turned or moved far enough, or
// enough time has passed, since the last described frame; all zero describes every frame.
TEST(FrameSelectorTest, DescribesOnMotionOrElapsedTime) {
  const auto step = [](double yaw_deg, double x) {
    Rigid3d pose = Rigid3d::Identity();
    pose.linear() = Eigen::AngleAxisd(yaw_deg * M_PI / 180.0, Eigen::Vector3d::UnitY()).toRotationMatrix();
    pose.translation() = Eigen::Vector3d(x, 0.0, 0.0);
    return pose;
  };
  FrameSelectionOptions options;
  FrameSelector every(options);
  for (int i = 0; i < 4; ++i) EXPECT_TRUE(every.Next(Rigid3d::Identity(), i / 30.0));

  options.min_rotation_deg = 5.0;
  options.min_translation_m = 0.05;
  options.max_interval_s = 0.5;
  FrameSelector selector(options);
  EXPECT_TRUE(selector.Next(step(0.0, 0.0), 0.0));    // the first frame always
  EXPECT_FALSE(selector.Next(step(3.0, 0.02), 0.1));  // not far enough yet
  EXPECT_TRUE(selector.Next(step(5.5, 0.02), 0.2));   // turned 5.5 deg since frame 0
  EXPECT_FALSE(selector.Next(step(8.0, 0.06), 0.3));  // 2.5 deg, 4 cm since the last described
  EXPECT_TRUE(selector.Next(step(8.0, 0.08), 0.4));   // 6 cm
  EXPECT_FALSE(selector.Next(step(8.0, 0.08), 0.8));  // still, 0.4 s
  EXPECT_TRUE(selector.Next(step(8.0, 0.08), 0.9));   // still, 0.5 s: time alone
  std::string why;
  EXPECT_TRUE(options.Check(&why));
  options.max_interval_s = -1.0;
  EXPECT_FALSE(options.Check(&why));
}

// With a frame selection only the selected frames carry features and observations; the others keep
// their poses and place, and nothing else changes shape (key frames, tracks on the scene).
TEST(RgbFrontEndTest, DescribesOnlyTheSelectedFrames) {
  const testing::SyntheticScene scene{testing::SyntheticSceneOptions{}};
  const int n = 12;
  const std::vector<Rigid3d> poses = testing::CircularTrajectory(n, 0.5, 0.06);  // ~1.7 cm steps
  int loads = 0;
  const FrameLoader loader = [&](int i) -> absl::StatusOr<RgbdFrame> {
    ++loads;
    return scene.Render(poses[i], i, i / 30.0);
  };
  RgbFrontEndOptions options;
  options.frame_selection.min_translation_m = 0.03;
  absl::StatusOr<RgbFrontEndResult> result = RunRgbFrontEnd(n, loader, scene.calibration(), poses, options);
  ASSERT_TRUE(result.ok()) << result.status();
  SCOPED_TRACE(result->BriefReport());
  EXPECT_EQ(loads, n);  // every frame is loaded (for its timestamps), not every one described
  ASSERT_EQ(result->frames.size(), static_cast<size_t>(n));
  ASSERT_EQ(result->world_from_camera.size(), static_cast<size_t>(n));
  // The selection by translation, restated: 1.7 cm steps make it every other frame.
  std::vector<bool> expected(n, false);
  expected[0] = true;
  for (int i = 1, last = 0; i < n; ++i) {
    if ((poses[i].translation() - poses[last].translation()).norm() >= 0.03) expected[i] = true, last = i;
  }
  int described = 0;
  for (int i = 0; i < n; ++i) {
    EXPECT_EQ(result->frames[i].described, expected[i]) << i;
    described += expected[i];
    if (!expected[i]) {
      EXPECT_EQ(result->frames[i].num_features, 0) << i;
    }
  }
  EXPECT_EQ(result->described_frames, described);
  EXPECT_GE(described, 5);
  EXPECT_LE(described, 7);
  for (int k : result->key_frames) EXPECT_TRUE(expected[k]) << k;
  ASSERT_GT(result->tracks.size(), 100u);
  int near_surface = 0;
  for (const Track& track : result->tracks) {
    near_surface += scene.DistanceToSurface(track.point_in_world) < 0.02;
    for (const TrackObservation& o : track.observations) EXPECT_TRUE(expected[o.frame]) << o.frame;
  }
  EXPECT_GE(near_surface, 0.95 * result->tracks.size());
  // Fewer pairs than describing every frame: (described - 1) * match_window at most, plus key frames.
  EXPECT_LE(result->matched_pairs, 2 * described + static_cast<int64_t>(result->key_frames.size()) * 10);
}

// The re-timing's interpolation (also PosesAtColorTimes'): linear centres, slerp rotations, the end
// segments extended by at most one segment.
TEST(RgbFrontEndTest, PoseAtTimeInterpolatesAndExtendsOneSegment) {
  const std::vector<double> times = {0.0, 1.0, 2.0};
  std::vector<Rigid3d> poses(3, Rigid3d::Identity());
  for (int k = 0; k < 3; ++k) {
    poses[k].linear() = Eigen::AngleAxisd(0.3 * k, Eigen::Vector3d::UnitY()).toRotationMatrix();
    poses[k].translation() = Eigen::Vector3d(0.1 * k, 0.0, 0.02 * k * k);
  }
  const Rigid3d middle = PoseAtTime(times, poses, 3, 1.25);
  EXPECT_NEAR(Eigen::AngleAxisd(middle.rotation()).angle(), 0.375, 1e-9);
  EXPECT_NEAR(middle.translation().x(), 0.125, 1e-12);
  EXPECT_NEAR(middle.translation().z(), 0.02 + 0.25 * 0.06, 1e-12);
  EXPECT_NEAR(PoseAtTime(times, poses, 3, -0.5).translation().x(), -0.05, 1e-12);  // extended
  EXPECT_NEAR(PoseAtTime(times, poses, 3, 9.0).translation().x(), 0.3, 1e-12);     // at most one segment
  EXPECT_NEAR(PoseAtTime(times, poses, 1, 0.7).translation().x(), 0.0, 1e-12);     // a single pose
}

// SIFT runs on extraction threads ahead of the matching loop: the result must not depend on how
// many, nor on how far ahead they run (the FLANN index, which draws from rand(), is built in order).
TEST(RgbFrontEndTest, ResultDoesNotDependOnTheExtractionThreads) {
  const testing::SyntheticScene scene{testing::SyntheticSceneOptions{}};
  // Few frames: this test also runs under the sanitizers (Debug), where SIFT is slow.
  const int n = 6;
  const std::vector<Rigid3d> poses = testing::CircularTrajectory(n, 0.5, 0.06);
  const FrameLoader loader = [&](int i) -> absl::StatusOr<RgbdFrame> { return scene.Render(poses[i], i); };
  std::vector<RgbFrontEndResult> results;
  for (const auto& [threads, lookahead] : {std::pair{1, 1}, std::pair{3, 2}}) {
    RgbFrontEndOptions options;
    options.extraction_threads = threads;
    options.extraction_lookahead = lookahead;
    absl::StatusOr<RgbFrontEndResult> result = RunRgbFrontEnd(n, loader, scene.calibration(), poses, options);
    ASSERT_TRUE(result.ok()) << result.status();
    results.push_back(*std::move(result));
  }
  ASSERT_GT(results[0].tracks.size(), 50u);
  for (size_t r = 1; r < results.size(); ++r) {
    EXPECT_EQ(results[r].key_frames, results[0].key_frames);
    EXPECT_EQ(results[r].rejection.matches_in, results[0].rejection.matches_in);
    ASSERT_EQ(results[r].tracks.size(), results[0].tracks.size());
    for (size_t t = 0; t < results[0].tracks.size(); ++t) {
      const std::vector<TrackObservation>& a = results[0].tracks[t].observations;
      const std::vector<TrackObservation>& b = results[r].tracks[t].observations;
      ASSERT_EQ(a.size(), b.size());
      for (size_t o = 0; o < a.size(); ++o) {
        EXPECT_EQ(a[o].frame, b[o].frame);
        EXPECT_EQ(a[o].keypoint, b[o].keypoint);
      }
    }
  }
  // A frame that fails to load fails the run (and the extraction threads stop).
  const FrameLoader failing = [&](int i) -> absl::StatusOr<RgbdFrame> {
    if (i == 2) return absl::DataLossError("frame 2 is damaged");
    return scene.Render(poses[i], i);
  };
  const absl::StatusOr<RgbFrontEndResult> failed = RunRgbFrontEnd(n, failing, scene.calibration(), poses);
  EXPECT_EQ(failed.status().code(), absl::StatusCode::kDataLoss);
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
