#include "worker/features/tracks.h"

#include <gtest/gtest.h>

namespace rgbd {
namespace {

TEST(TrackBuilderTest, JoinsChainsOfPairwiseMatchesIntoTracks) {
  TrackBuilder builder;
  builder.AddMatches(0, 1, {{0, 10}, {1, 11}});
  builder.AddMatches(1, 2, {{10, 20}, {11, 21}});
  builder.AddMatches(0, 2, {{0, 20}});  // closes a loop consistently
  builder.AddMatches(2, 3, {{21, 30}});
  TrackBuildStats stats;
  const std::vector<std::vector<TrackElement>> tracks = builder.Build(&stats);
  ASSERT_EQ(tracks.size(), 2u);
  EXPECT_EQ(stats.num_tracks, 2);
  EXPECT_EQ(stats.num_conflicting_tracks, 0);
  EXPECT_EQ(stats.num_observations, 7);
  ASSERT_EQ(tracks[0].size(), 3u);
  EXPECT_EQ(tracks[0][0].frame, 0);
  EXPECT_EQ(tracks[0][0].keypoint, 0);
  EXPECT_EQ(tracks[0][2].frame, 2);
  EXPECT_EQ(tracks[0][2].keypoint, 20);
  ASSERT_EQ(tracks[1].size(), 4u);
  EXPECT_EQ(tracks[1][3].frame, 3);
}

TEST(TrackBuilderTest, DropsTracksWithTwoKeyPointsInOneFrame) {
  TrackBuilder builder;
  builder.AddMatches(0, 1, {{0, 10}, {5, 15}});
  builder.AddMatches(1, 2, {{10, 20}});
  builder.AddMatches(0, 2, {{1, 20}});  // key points 0 and 1 of frame 0 now meet: a false match
  TrackBuildStats stats;
  const std::vector<std::vector<TrackElement>> tracks = builder.Build(&stats);
  EXPECT_EQ(stats.num_conflicting_tracks, 1);
  ASSERT_EQ(tracks.size(), 1u);
  EXPECT_EQ(tracks[0][0].keypoint, 5);
}

TEST(TrackBuilderTest, EmptyAndSelfMatchesGiveNoTracks) {
  TrackBuilder builder;
  EXPECT_TRUE(builder.Build().empty());
  builder.AddMatches(3, 3, {{0, 1}});
  EXPECT_TRUE(builder.Build().empty());
}

}  // namespace
}  // namespace rgbd
