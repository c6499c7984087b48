#include "worker/pipeline/streaming_rgb.h"

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>
#include <mutex>
#include <thread>

#include "tests/testing/synthetic_scene.h"

namespace rgbd {
namespace {

// Frames of the synthetic room along a known path; frame `fail_at` does not load, and each load
// takes `delay_ms`.
class RenderedSource : public FrameSource {
 public:
  RenderedSource(const testing::SyntheticScene& scene, std::vector<Rigid3d> poses, int fail_at = -1, int delay_ms = 0)
      : scene_(scene),
        poses_(std::move(poses)),
        calibration_(scene.calibration()),
        fail_at_(fail_at),
        delay_ms_(delay_ms) {}
  const RgbdCalibration& calibration() const override { return calibration_; }
  size_t size() const override { return poses_.size(); }
  // Called from the streaming side's extraction thread and from the test's batch run; each frame
  // is rendered once (the rendering is most of this test's time under the sanitizers).
  absl::StatusOr<RgbdFrame> LoadFrame(size_t index) override {
    if (delay_ms_ > 0) std::this_thread::sleep_for(std::chrono::milliseconds(delay_ms_));
    if (static_cast<int>(index) == fail_at_) return absl::DataLossError("frame does not decode");
    std::lock_guard<std::mutex> lock(mutex_);
    ++loads_;
    auto [it, inserted] = rendered_.try_emplace(index);
    if (inserted) it->second = scene_.Render(poses_[index], static_cast<int>(index), index / 30.0);
    RgbdFrame frame = it->second;
    frame.color = it->second.color.clone();
    frame.depth = it->second.depth.clone();
    return frame;
  }
  int loads() {
    std::lock_guard<std::mutex> lock(mutex_);
    return loads_;
  }

 private:
  const testing::SyntheticScene& scene_;
  std::vector<Rigid3d> poses_;
  RgbdCalibration calibration_;
  int fail_at_;
  int delay_ms_;
  std::mutex mutex_;
  std::map<size_t, RgbdFrame> rendered_;
  int loads_ = 0;
};

// An odometry that drifts: 0.06 deg of yaw and 0.6 mm per frame on top of the true motion.
std::vector<StampedPose> Drifted(const std::vector<Rigid3d>& truth) {
  std::vector<StampedPose> out;
  Rigid3d pose = truth[0];
  for (size_t i = 0; i < truth.size(); ++i) {
    if (i > 0) {
      Rigid3d error = Rigid3d::Identity();
      error.linear() = Eigen::AngleAxisd(0.06 * M_PI / 180.0, Eigen::Vector3d::UnitY()).toRotationMatrix();
      error.translation() = Eigen::Vector3d(0.0006, 0.0, 0.0);
      pose = pose * truth[i - 1].inverse() * truth[i] * error;
    }
    out.push_back({i / 30.0, pose});
  }
  return out;
}

double Rms(const std::vector<Rigid3d>& truth, const std::vector<Rigid3d>& estimate) {
  double sum = 0.0;
  for (size_t i = 0; i < truth.size(); ++i) sum += (truth[i].translation() - estimate[i].translation()).squaredNorm();
  return std::sqrt(sum / static_cast<double>(truth.size()));
}

StreamingRgbOptions TestOptions() {
  StreamingRgbOptions options;
  options.window_key_frames = 3;
  options.window_every_key_frames = 2;
  options.icp_information_priors = false;
  options.niceness = 0;
  return options;
}

// Fed frame by frame behind a (simulated) tracker, the streaming side gives the batch front end's
// result, and its windows pull the drifting odometry towards the truth while frames arrive.
TEST(StreamingRgbSideTest, GivesTheBatchFrontEndAndRefinesWhileFramesArrive) {
  const testing::SyntheticScene scene{testing::SyntheticSceneOptions{}};
  const std::vector<Rigid3d> truth = testing::CircularTrajectory(20, 0.5, 0.24);
  const std::vector<StampedPose> odometry = Drifted(truth);
  RenderedSource source(scene, truth);
  const StreamingRgbOptions options = TestOptions();
  StreamingRgbSide side(source, scene.calibration(), options);
  std::vector<StampedPose> pushed;
  for (const StampedPose& pose : odometry) {
    side.Push(pose, pose.timestamp, Eigen::Matrix<double, 6, 6>::Zero(), Rigid3d::Identity());
    pushed.push_back(pose);
    const std::vector<StampedPose> corrected = side.Corrected(pushed);  // callable at any time
    ASSERT_EQ(corrected.size(), pushed.size());
  }
  int progress_calls = 0;
  absl::StatusOr<StreamingRgbResult> result = side.Finish([&](int done, int total) {
    ++progress_calls;
    EXPECT_LE(done, total);
    return absl::OkStatus();
  });
  ASSERT_TRUE(result.ok()) << result.status();
  SCOPED_TRACE(result->front_end.BriefReport());

  // The same front end as the batch run on the same frames and poses.
  std::vector<Rigid3d> world_from_color;
  for (const StampedPose& pose : odometry) world_from_color.push_back(pose.world_from_camera);  // colour = depth
  const FrameLoader loader = [&](int i) { return source.LoadFrame(static_cast<size_t>(i)); };
  absl::StatusOr<RgbFrontEndResult> batch = RunRgbFrontEnd(static_cast<int>(odometry.size()), loader,
                                                           scene.calibration(), world_from_color, options.front_end);
  ASSERT_TRUE(batch.ok()) << batch.status();
  EXPECT_EQ(result->front_end.key_frames, batch->key_frames);
  EXPECT_EQ(result->front_end.tracks.size(), batch->tracks.size());
  EXPECT_EQ(result->front_end.rejection.matches_in, batch->rejection.matches_in);
  EXPECT_EQ(result->front_end.rejection.rejected_depth_aided, batch->rejection.rejected_depth_aided);
  ASSERT_GE(batch->key_frames.size(), 5u);

  // Windows ran after every second key frame, and they fixed most of the drift.
  EXPECT_EQ(result->windows.size(), (batch->key_frames.size() - 1) / 2);
  int applied = 0;
  for (const WindowSolve& window : result->windows) applied += window.applied ? 1 : 0;
  EXPECT_GE(applied, 1);
  ASSERT_EQ(result->world_from_depth.size(), truth.size());
  std::vector<Rigid3d> odometry_poses;
  for (const StampedPose& pose : odometry) odometry_poses.push_back(pose.world_from_camera);
  const double before = Rms(truth, odometry_poses), after = Rms(truth, result->world_from_depth);
  std::printf("%zu key frames, %zu windows (%d applied): odometry %.4f m, windows %.4f m\n", batch->key_frames.size(),
              result->windows.size(), applied, before, after);
  EXPECT_LT(after, 0.6 * before) << before;
  // Corrected() hands out the same estimate.
  const std::vector<StampedPose> corrected = side.Corrected(odometry);
  for (size_t i = 0; i < truth.size(); ++i) {
    EXPECT_TRUE(corrected[i].world_from_camera.isApprox(result->world_from_depth[i], 1e-12)) << i;
  }
}

// Issue 24: with a frame selection (here every other frame, by time) the streaming side loads and
// describes only the selected frames, and still gives the batch front end's result.
TEST(StreamingRgbSideTest, DescribesOnlyTheSelectedFramesAsTheBatchFrontEndDoes) {
  const testing::SyntheticScene scene{testing::SyntheticSceneOptions{}};
  const int n = 12;
  const std::vector<Rigid3d> truth = testing::CircularTrajectory(n, 0.5, 0.12);  // ~2.7 cm, 4 deg steps
  const std::vector<StampedPose> odometry = Drifted(truth);
  RenderedSource source(scene, truth);
  StreamingRgbOptions options = TestOptions();
  options.front_end.frame_selection.max_interval_s = 2.0 / 30.0;
  StreamingRgbSide side(source, scene.calibration(), options);
  for (const StampedPose& pose : odometry) {
    side.Push(pose, pose.timestamp, Eigen::Matrix<double, 6, 6>::Zero(), Rigid3d::Identity());
  }
  absl::StatusOr<StreamingRgbResult> result = side.Finish(nullptr);
  ASSERT_TRUE(result.ok()) << result.status();
  SCOPED_TRACE(result->front_end.BriefReport());
  EXPECT_EQ(source.loads(), n / 2);  // the others were never read again
  EXPECT_EQ(result->front_end.described_frames, n / 2);
  ASSERT_EQ(result->front_end.frames.size(), static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) EXPECT_EQ(result->front_end.frames[i].described, i % 2 == 0) << i;
  ASSERT_EQ(result->world_from_depth.size(), static_cast<size_t>(n));

  std::vector<Rigid3d> world_from_color;
  for (const StampedPose& pose : odometry) world_from_color.push_back(pose.world_from_camera);
  const FrameLoader loader = [&](int i) { return source.LoadFrame(static_cast<size_t>(i)); };
  absl::StatusOr<RgbFrontEndResult> batch =
      RunRgbFrontEnd(n, loader, scene.calibration(), world_from_color, options.front_end);
  ASSERT_TRUE(batch.ok()) << batch.status();
  EXPECT_EQ(batch->described_frames, n / 2);
  EXPECT_EQ(result->front_end.key_frames, batch->key_frames);
  EXPECT_EQ(result->front_end.tracks.size(), batch->tracks.size());
  EXPECT_EQ(result->front_end.rejection.matches_in, batch->rejection.matches_in);
  EXPECT_GT(batch->tracks.size(), 100u);
}

// While the tracker reports frames waiting, the side starts no new frame; once it has caught up (or
// the scan is over) the work goes on.
TEST(StreamingRgbSideTest, YieldsWhileTheTrackerHasFramesWaiting) {
  const testing::SyntheticScene scene{testing::SyntheticSceneOptions{}};
  const std::vector<Rigid3d> truth = testing::CircularTrajectory(6, 0.5, 0.06);
  RenderedSource source(scene, truth);
  StreamingRgbSide side(source, scene.calibration(), TestOptions());
  const std::vector<StampedPose> odometry = Drifted(truth);
  side.SetTrackerBacklog(5);
  for (int i = 0; i < 3; ++i)
    side.Push(odometry[i], odometry[i].timestamp, Eigen::Matrix<double, 6, 6>::Zero(), Rigid3d::Identity());
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  EXPECT_EQ(side.frames_matched(), 0);
  side.SetTrackerBacklog(0);
  // No deadline here (a sanitizer build on a loaded machine takes many seconds a frame): the test's
  // own timeout catches a side that never resumes.
  while (side.frames_matched() < 3) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  EXPECT_EQ(side.frames_matched(), 3);
  side.SetTrackerBacklog(5);  // Finish ends the waiting: the scan is over
  for (int i = 3; i < 6; ++i)
    side.Push(odometry[i], odometry[i].timestamp, Eigen::Matrix<double, 6, 6>::Zero(), Rigid3d::Identity());
  absl::StatusOr<StreamingRgbResult> result = side.Finish(nullptr);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->front_end.frames.size(), 6u);
}

TEST(StreamingRgbSideTest, AFrameThatDoesNotLoadFailsTheFinish) {
  const testing::SyntheticScene scene{testing::SyntheticSceneOptions{}};
  const std::vector<Rigid3d> truth = testing::CircularTrajectory(8, 0.5, 0.06);
  RenderedSource source(scene, truth, /*fail_at=*/5);
  StreamingRgbSide side(source, scene.calibration(), TestOptions());
  for (const StampedPose& pose : Drifted(truth))
    side.Push(pose, pose.timestamp, Eigen::Matrix<double, 6, 6>::Zero(), Rigid3d::Identity());
  absl::StatusOr<StreamingRgbResult> result = side.Finish(nullptr);
  EXPECT_EQ(result.status().code(), absl::StatusCode::kDataLoss);
}

TEST(StreamingRgbSideTest, ProgressCanCancelAndBadOptionsAreRefused) {
  const testing::SyntheticScene scene{testing::SyntheticSceneOptions{}};
  const std::vector<Rigid3d> truth = testing::CircularTrajectory(20, 0.5, 0.06);
  RenderedSource source(scene, truth, -1, /*delay_ms=*/150);
  {
    StreamingRgbSide side(source, scene.calibration(), TestOptions());
    for (const StampedPose& pose : Drifted(truth))
      side.Push(pose, pose.timestamp, Eigen::Matrix<double, 6, 6>::Zero(), Rigid3d::Identity());
    absl::StatusOr<StreamingRgbResult> result = side.Finish([](int, int) { return absl::CancelledError("stop"); });
    EXPECT_EQ(result.status().code(), absl::StatusCode::kCancelled);
  }
  {
    StreamingRgbSide abandoned(source, scene.calibration(), TestOptions());  // destroyed without Finish
    abandoned.Push(Drifted(truth)[0], Drifted(truth)[0].timestamp, Eigen::Matrix<double, 6, 6>::Zero(),
                   Rigid3d::Identity());
  }
  StreamingRgbOptions bad = TestOptions();
  bad.window_key_frames = 1;
  StreamingRgbSide side(source, scene.calibration(), bad);
  EXPECT_EQ(side.Finish(nullptr).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace rgbd
