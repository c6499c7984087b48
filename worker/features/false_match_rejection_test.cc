#include "worker/features/false_match_rejection.h"

#include <random>

#include <gtest/gtest.h>

namespace rgbd {
namespace {

// A synthetic multi-view scene: random points in front of a camera translating along x, with the
// exact projections (plus pixel noise) and depth points (plus depth noise).
struct Scene {
  PinholeCamera camera;  // ideal 640x480, f = 525
  std::vector<Rigid3d> world_from_camera;
  std::vector<Eigen::Vector3d> points;
};

Scene MakeScene(int frames, int points, uint64_t seed) {
  Scene scene;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> ux(-1.5, 1.5), uy(-1.0, 1.0), uz(2.0, 4.0);
  for (int j = 0; j < frames; ++j) {
    Rigid3d pose = Rigid3d::Identity();
    pose.linear() = Eigen::AngleAxisd(0.01 * j, Eigen::Vector3d::UnitY()).toRotationMatrix();
    pose.translation() = Eigen::Vector3d(0.05 * j, 0.01 * j, 0.0);
    scene.world_from_camera.push_back(pose);
  }
  for (int i = 0; i < points; ++i) scene.points.emplace_back(ux(rng), uy(rng), uz(rng));
  return scene;
}

TrackObservation Observe(const Scene& scene, int point, int frame, double pixel_sigma, double depth_sigma,
                         std::mt19937_64* rng) {
  std::normal_distribution<double> pixel_noise(0.0, pixel_sigma), depth_noise(0.0, depth_sigma);
  TrackObservation o;
  o.frame = frame;
  o.keypoint = point;
  const Eigen::Vector3d in_camera = scene.world_from_camera[frame].inverse() * scene.points[point];
  o.pixel = scene.camera.Project(in_camera) + Eigen::Vector2d(pixel_noise(*rng), pixel_noise(*rng));
  o.has_point = true;
  o.point_in_world = scene.points[point] + Eigen::Vector3d(depth_noise(*rng), depth_noise(*rng), depth_noise(*rng));
  return o;
}

struct Injected {
  std::vector<Track> tracks;
  std::vector<std::vector<char>> is_false;  // per track, per observation
  int num_true = 0;
  int num_false = 0;
};

// Every observation is, with probability outlier_rate, replaced by the observation of another
// random point in the same frame (a false match) with that point's depth.
Injected MakeTracks(const Scene& scene, double outlier_rate, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::bernoulli_distribution is_outlier(outlier_rate);
  std::uniform_int_distribution<int> other(0, static_cast<int>(scene.points.size()) - 1);
  Injected out;
  for (int i = 0; i < static_cast<int>(scene.points.size()); ++i) {
    Track track;
    std::vector<char> flags;
    for (int j = 0; j < static_cast<int>(scene.world_from_camera.size()); ++j) {
      const bool outlier = is_outlier(rng);
      int source = i;
      if (outlier) {
        do source = other(rng);
        while (source == i);
      }
      TrackObservation o = Observe(scene, source, j, 0.5, 0.01, &rng);
      o.keypoint = i;
      track.observations.push_back(o);
      flags.push_back(outlier);
      (outlier ? out.num_false : out.num_true) += 1;
    }
    out.tracks.push_back(track);
    out.is_false.push_back(flags);
  }
  return out;
}

struct Score {
  double true_kept = 0;
  double false_removed = 0;
};

Score Evaluate(const Injected& injected, const FalseMatchResult& result) {
  int true_kept = 0, false_kept = 0;
  for (size_t k = 0; k < result.tracks.size(); ++k) {
    const int source = result.source[k];
    const Track& original = injected.tracks[source];
    for (const TrackObservation& o : result.tracks[k].observations) {
      for (size_t m = 0; m < original.observations.size(); ++m) {
        if (original.observations[m].frame == o.frame) {
          (injected.is_false[source][m] ? false_kept : true_kept) += 1;
        }
      }
    }
  }
  return {static_cast<double>(true_kept) / injected.num_true,
          1.0 - static_cast<double>(false_kept) / injected.num_false};
}

TEST(FalseMatchRejectionTest, RemovesTwentyPercentGrossOutliersAndKeepsTrueMatches) {
  const Scene scene = MakeScene(10, 400, 1);
  const Injected injected = MakeTracks(scene, 0.2, 2);
  ASSERT_GT(injected.num_false, 500);
  for (const FalseMatchOptions& options :
       {FalseMatchOptions{}, FalseMatchOptions{.uv_threshold_px = 3.0, .xyz_threshold_m = 0.05}}) {
    absl::StatusOr<FalseMatchResult> result = RejectFalseMatches(injected.tracks, scene.camera,
                                                                 scene.world_from_camera, options);
    ASSERT_TRUE(result.ok()) << result.status();
    const Score score = Evaluate(injected, *result);
    EXPECT_GE(score.true_kept, 0.95) << "uv " << options.uv_threshold_px;
    EXPECT_GE(score.false_removed, 0.95) << "uv " << options.uv_threshold_px;
    EXPECT_EQ(result->stats.tracks_in, 400);
    EXPECT_EQ(result->stats.observations_in, injected.num_true + injected.num_false);
    // The robust point is the true one within the depth noise.
    double max_error = 0;
    for (size_t k = 0; k < result->tracks.size(); ++k) {
      max_error = std::max(max_error, (result->tracks[k].point_in_world - scene.points[result->source[k]]).norm());
    }
    EXPECT_LT(max_error, options.xyz_threshold_m);
  }
}

TEST(FalseMatchRejectionTest, ToleratesInitialPoseErrorsWithinTheThresholds) {
  const Scene scene = MakeScene(10, 300, 3);
  const Injected injected = MakeTracks(scene, 0.2, 4);
  // Initial poses off by up to ~2 cm and 0.3 degrees (ICP-class drift); the depth points move with
  // the poses, the pixels do not.
  std::vector<Rigid3d> noisy = scene.world_from_camera;
  std::vector<Track> tracks = injected.tracks;
  std::mt19937_64 rng(5);
  std::normal_distribution<double> translation(0.0, 0.01), rotation(0.0, 0.003);
  for (size_t j = 1; j < noisy.size(); ++j) {
    Rigid3d error = Rigid3d::Identity();
    error.linear() = Eigen::AngleAxisd(rotation(rng), Eigen::Vector3d::UnitX()).toRotationMatrix() *
                     Eigen::AngleAxisd(rotation(rng), Eigen::Vector3d::UnitY()).toRotationMatrix();
    error.translation() = Eigen::Vector3d(translation(rng), translation(rng), translation(rng));
    noisy[j] = error * noisy[j];
    for (Track& track : tracks) {
      for (TrackObservation& o : track.observations) {
        if (o.frame == static_cast<int>(j)) o.point_in_world = error * o.point_in_world;
      }
    }
  }
  Injected moved = injected;
  moved.tracks = tracks;
  absl::StatusOr<FalseMatchResult> result = RejectFalseMatches(tracks, scene.camera, noisy, {});
  ASSERT_TRUE(result.ok()) << result.status();
  const Score score = Evaluate(moved, *result);
  EXPECT_GE(score.true_kept, 0.95);
  EXPECT_GE(score.false_removed, 0.95);
}

TEST(FalseMatchRejectionTest, TracksWithoutDepthAreTriangulatedAndTestedInTheImage) {
  const Scene scene = MakeScene(6, 50, 6);
  Injected injected = MakeTracks(scene, 0.0, 7);
  for (Track& track : injected.tracks) {
    for (TrackObservation& o : track.observations) o.has_point = false;  // beyond the depth range
  }
  // One track gets a gross false match in frame 3.
  injected.tracks[0].observations[3].pixel += Eigen::Vector2d(60, -40);
  absl::StatusOr<FalseMatchResult> result =
      RejectFalseMatches(injected.tracks, scene.camera, scene.world_from_camera, {});
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->stats.tracks_without_depth, 50);
  EXPECT_EQ(result->stats.tracks_kept, 50);
  ASSERT_EQ(result->source[0], 0);
  EXPECT_EQ(result->tracks[0].observations.size(), 5u);  // the false observation removed
  EXPECT_FALSE(result->tracks[0].point_from_depth);
  EXPECT_EQ(result->stats.observations_kept, 50 * 6 - 1);
}

TEST(FalseMatchRejectionTest, TwoViewTracksFollowTheOption) {
  const Scene scene = MakeScene(2, 20, 8);
  const Injected injected = MakeTracks(scene, 0.0, 9);
  FalseMatchOptions paper;
  paper.accept_two_view_tracks = false;
  absl::StatusOr<FalseMatchResult> strict =
      RejectFalseMatches(injected.tracks, scene.camera, scene.world_from_camera, paper);
  ASSERT_TRUE(strict.ok());
  EXPECT_EQ(strict->stats.tracks_kept, 0);  // the paper's rule: >= 3 image inliers
  EXPECT_EQ(strict->stats.tracks_rejected, 20);
  Injected with_false = injected;
  with_false.tracks[0].observations[1].pixel += Eigen::Vector2d(30, 0);  // a false two-view match
  absl::StatusOr<FalseMatchResult> lenient =
      RejectFalseMatches(with_false.tracks, scene.camera, scene.world_from_camera, {});
  ASSERT_TRUE(lenient.ok());
  EXPECT_EQ(lenient->stats.tracks_kept, 19);
  EXPECT_EQ(lenient->source[0], 1);
}

TEST(FalseMatchRejectionTest, DegenerateInputsAreReportedNotCrashedOn) {
  const Scene scene = MakeScene(4, 5, 10);
  // Empty input.
  absl::StatusOr<FalseMatchResult> empty = RejectFalseMatches({}, scene.camera, scene.world_from_camera, {});
  ASSERT_TRUE(empty.ok());
  EXPECT_EQ(empty->stats.tracks_in, 0);
  EXPECT_TRUE(empty->tracks.empty());
  // An empty track, a one-view track, and a track with no depth seen twice from the same place.
  std::mt19937_64 rng(11);
  std::vector<Track> tracks(3);
  tracks[1].observations.push_back(Observe(scene, 0, 0, 0.0, 0.0, &rng));
  TrackObservation a = Observe(scene, 1, 0, 0.0, 0.0, &rng);
  a.has_point = false;
  tracks[2].observations = {a, a};
  tracks[2].observations[1].frame = 0;
  absl::StatusOr<FalseMatchResult> result = RejectFalseMatches(tracks, scene.camera, scene.world_from_camera, {});
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->stats.tracks_kept, 0);
  EXPECT_EQ(result->stats.tracks_rejected, 3);
  // A frame without a pose is a caller error.
  std::vector<Track> bad(1);
  bad[0].observations.push_back(Observe(scene, 0, 0, 0.0, 0.0, &rng));
  bad[0].observations[0].frame = 99;
  EXPECT_FALSE(RejectFalseMatches(bad, scene.camera, scene.world_from_camera, {}).ok());
  // Bad options.
  FalseMatchOptions options;
  options.uv_threshold_px = 0;
  EXPECT_FALSE(RejectFalseMatches(tracks, scene.camera, scene.world_from_camera, options).ok());
}

TEST(FalseMatchRejectionTest, TriangulateTrackRecoversThePoint) {
  const Scene scene = MakeScene(5, 10, 12);
  std::mt19937_64 rng(13);
  for (int i = 0; i < 10; ++i) {
    std::vector<TrackObservation> observations;
    for (int j = 0; j < 5; ++j) observations.push_back(Observe(scene, i, j, 0.0, 0.0, &rng));
    Eigen::Vector3d point;
    ASSERT_TRUE(TriangulateTrack(observations, scene.camera, scene.world_from_camera, &point));
    EXPECT_LT((point - scene.points[i]).norm(), 1e-6);
  }
  std::vector<TrackObservation> one = {Observe(scene, 0, 0, 0.0, 0.0, &rng)};
  Eigen::Vector3d point;
  EXPECT_FALSE(TriangulateTrack(one, scene.camera, scene.world_from_camera, &point));
}

}  // namespace
}  // namespace rgbd
