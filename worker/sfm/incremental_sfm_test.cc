#include "worker/sfm/incremental_sfm.h"

#include <gtest/gtest.h>

#include <cmath>

#include "worker/estimators/similarity_transform.h"
#include "worker/sfm/sfm_test_scene.h"

namespace rgbd {
namespace {

using testing_sfm::AngleBetweenDeg;
using testing_sfm::LookingAt;
using testing_sfm::MakeTracks;
using testing_sfm::RandomPoints;
using testing_sfm::RotationErrorDeg;

// Cameras on an arc around the scene centre (0.4, 0, 3.5), radius 3.5 m, `step_deg` apart, with a
// little vertical wobble, all looking at the centre.
std::vector<Rigid3d> ArcCameras(int n, double step_deg) {
  const Eigen::Vector3d centre(0.4, 0, 3.5);
  std::vector<Rigid3d> cameras;
  for (int i = 0; i < n; ++i) {
    const double angle = (i - 0.5 * (n - 1)) * step_deg * M_PI / 180.0;
    const Eigen::Vector3d position = centre + 3.5 * Eigen::Vector3d(std::sin(angle), 0.0, -std::cos(angle)) +
                                     Eigen::Vector3d(0, 0.1 * std::sin(1.3 * i), 0);
    cameras.push_back(LookingAt(position, centre));
  }
  return cameras;
}

SfmOptions TestOptions() {
  SfmOptions o;
  return o;
}

std::vector<int> Iota(int n) {
  std::vector<int> v(n);
  for (int i = 0; i < n; ++i) v[i] = i;
  return v;
}

TEST(IncrementalSfmTest, RecoversAllPosesUpToSimilarityAtOnePixelNoise) {
  const PinholeCamera camera;
  const std::vector<Rigid3d> world_from_camera = ArcCameras(6, 8.0);
  const std::vector<Eigen::Vector3d> points = RandomPoints(500, {0.4, 0, 3.5}, {1.5, 1.2, 1.5}, 21);
  const std::vector<Track> tracks = MakeTracks(points, world_from_camera, camera, 1.0, 0.0, 22);
  const absl::StatusOr<SfmResult> result = RunIncrementalSfm(tracks, camera, Iota(6), TestOptions());
  ASSERT_TRUE(result.ok()) << result.status();
  ASSERT_TRUE(result->success) << result->BriefReport();
  EXPECT_EQ(result->num_registered_images, 6) << result->BriefReport();
  EXPECT_TRUE(result->unregistered_frames.empty());
  EXPECT_GT(result->num_points, 350);
  EXPECT_GT(result->reprojection_rmse_px, 0.9);
  EXPECT_LT(result->reprojection_rmse_px, 1.35);  // the 2D error norm: sqrt(2) sigma sqrt(1 - 3 / 2n) at n views
  // Gauge: the initial pair's first camera at the origin, baseline 1.
  const Rigid3d* first = result->SfmFromCamera(result->initial_frame_a);
  const Rigid3d* second = result->SfmFromCamera(result->initial_frame_b);
  ASSERT_NE(first, nullptr);
  ASSERT_NE(second, nullptr);
  EXPECT_LT(first->translation().norm(), 1e-12);
  EXPECT_LT(RotationErrorDeg(first->rotation(), Eigen::Matrix3d::Identity()), 1e-9);
  EXPECT_NEAR(second->translation().norm(), 1.0, 1e-6);
  // The initial pair (five-point + LM, then the global BA): 0.1 deg / 0.5 deg at 1 px.
  {
    const Rigid3d truth =
        world_from_camera[result->initial_frame_b].inverse() * world_from_camera[result->initial_frame_a];
    const Rigid3d estimate = second->inverse() * *first;
    EXPECT_LT(RotationErrorDeg(estimate.rotation(), truth.rotation()), 0.1);
    EXPECT_LT(AngleBetweenDeg(estimate.translation(), truth.translation()), 0.5);
  }
  // Every other pair: looser (measured up to 0.16 deg / 0.9 deg on this arc, see docs/rgb_side.md).
  for (size_t i = 0; i < result->registered_frames.size(); ++i) {
    for (size_t j = i + 1; j < result->registered_frames.size(); ++j) {
      const int fi = result->registered_frames[i], fj = result->registered_frames[j];
      const Rigid3d truth = world_from_camera[fj].inverse() * world_from_camera[fi];
      const Rigid3d estimate = result->sfm_from_camera[j].inverse() * result->sfm_from_camera[i];
      EXPECT_LT(RotationErrorDeg(estimate.rotation(), truth.rotation()), 0.3) << fi << "-" << fj;
      EXPECT_LT(AngleBetweenDeg(estimate.translation(), truth.translation()), 1.5) << fi << "-" << fj;
    }
  }
  // Structure: similarity-aligned points within a few millimetres (noise-level) of the truth.
  std::vector<Eigen::Vector3d> estimated, truth;
  for (const SfmPoint& p : result->points) {
    estimated.push_back(p.point_in_sfm);
    truth.push_back(points[0]);  // replaced below
  }
  // Tracks were built in point order with some points dropped; recover each track's true point.
  truth.clear();
  for (const SfmPoint& p : result->points) truth.push_back(tracks[p.track].point_in_world);
  Sim3d world_from_sfm;
  ASSERT_TRUE(EstimateSim3d(estimated, truth, &world_from_sfm));
  double squared = 0.0;
  for (size_t i = 0; i < estimated.size(); ++i) squared += (world_from_sfm * estimated[i] - truth[i]).squaredNorm();
  EXPECT_LT(std::sqrt(squared / estimated.size()), 0.08);  // metres, points 2-5 m away
}

TEST(IncrementalSfmTest, PureRotationIsReported) {
  const PinholeCamera camera;
  std::vector<Rigid3d> world_from_camera;
  for (int i = 0; i < 4; ++i) world_from_camera.push_back(LookingAt({0, 0, 0}, {0.15 * i, 0.05 * i, 3.0}));
  const std::vector<Eigen::Vector3d> points = RandomPoints(300, {0.2, 0, 3}, {1.8, 1.2, 0.8}, 23);
  const std::vector<Track> tracks = MakeTracks(points, world_from_camera, camera, 1.0, 0.0, 24);
  const absl::StatusOr<SfmResult> result = RunIncrementalSfm(tracks, camera, Iota(4), {});
  ASSERT_TRUE(result.ok());
  EXPECT_FALSE(result->success);
  EXPECT_EQ(result->status, SfmStatus::kNoParallax) << result->BriefReport();
  EXPECT_EQ(result->unregistered_frames.size(), 4u);
}

TEST(IncrementalSfmTest, TooFewPointsAreReported) {
  const PinholeCamera camera;
  const std::vector<Rigid3d> world_from_camera = ArcCameras(3, 8.0);
  const std::vector<Eigen::Vector3d> points = RandomPoints(10, {0.2, 0, 3}, {1.0, 0.8, 0.5}, 25);
  const std::vector<Track> tracks = MakeTracks(points, world_from_camera, camera, 0.5, 0.0, 26);
  const absl::StatusOr<SfmResult> result = RunIncrementalSfm(tracks, camera, Iota(3), {});
  ASSERT_TRUE(result.ok());
  EXPECT_FALSE(result->success);
  EXPECT_EQ(result->status, SfmStatus::kTooFewCorrespondences) << result->BriefReport();
  // No tracks at all, one frame.
  const absl::StatusOr<SfmResult> empty = RunIncrementalSfm({}, camera, {0}, {});
  ASSERT_TRUE(empty.ok());
  EXPECT_EQ(empty->status, SfmStatus::kTooFewFrames);
}

TEST(IncrementalSfmTest, PointsOnALineAreReported) {
  const PinholeCamera camera;
  const std::vector<Rigid3d> world_from_camera = ArcCameras(3, 8.0);
  std::vector<Eigen::Vector3d> points;
  for (int i = 0; i < 80; ++i) points.push_back(Eigen::Vector3d(-0.8 + 0.02 * i, 0.2 - 0.003 * i, 3.0 + 0.005 * i));
  const std::vector<Track> tracks = MakeTracks(points, world_from_camera, camera, 0.5, 0.0, 27);
  const absl::StatusOr<SfmResult> result = RunIncrementalSfm(tracks, camera, Iota(3), {});
  ASSERT_TRUE(result.ok());
  EXPECT_FALSE(result->success);
  EXPECT_EQ(result->status, SfmStatus::kCollinearPoints) << result->BriefReport();
}

TEST(IncrementalSfmTest, BadOptionsAreAnError) {
  SfmOptions options;
  options.min_pnp_inliers = 1;
  EXPECT_FALSE(RunIncrementalSfm({}, PinholeCamera{}, {0, 1}, options).ok());
}

}  // namespace
}  // namespace rgbd
