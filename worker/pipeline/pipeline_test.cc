#include "worker/pipeline/pipeline.h"

#include <gtest/gtest.h>

#include <chrono>
#include <condition_variable>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <mutex>
#include <optional>
#include <thread>
#include <tuple>

#include "common/dataset/trajectory_io.h"
#include "common/eval/trajectory_eval.h"
#include "tests/testing/synthetic_scene.h"
#include "worker/export/draco_codec.h"
#include "worker/export/gltf_io.h"

namespace rgbd {
namespace {
namespace fs = std::filesystem;

// Frames rendered from the synthetic room along a known path.
class SyntheticFrameSource : public FrameSource {
 public:
  SyntheticFrameSource(testing::SyntheticScene scene, std::vector<Rigid3d> poses)
      : scene_(std::move(scene)), poses_(std::move(poses)), calibration_(scene_.calibration()) {}
  const RgbdCalibration& calibration() const override { return calibration_; }
  size_t size() const override { return poses_.size(); }
  absl::StatusOr<RgbdFrame> LoadFrame(size_t index) override {
    return scene_.Render(poses_[index], static_cast<int>(index), Timestamp(index));
  }
  static double Timestamp(size_t index) { return 10.0 + index / 30.0; }
  const std::vector<Rigid3d>& poses() const { return poses_; }

 private:
  testing::SyntheticScene scene_;
  std::vector<Rigid3d> poses_;
  RgbdCalibration calibration_;
};

testing::SyntheticSceneOptions SceneOptions() {
  testing::SyntheticSceneOptions options;
  // Boxes standing in front of the walls the path looks at, so every view
  // constrains all six degrees of freedom (a view of one bare wall would leave
  // ICP free to slide along it).
  options.boxes.push_back({{0.8, -0.6, 0.0}, {1.3, 0.1, 0.9}});
  options.boxes.push_back({{1.5, 0.3, 0.0}, {1.9, 0.7, 1.7}});
  options.boxes.push_back({{1.4, 1.1, 0.0}, {1.8, 1.5, 0.8}});
  options.boxes.push_back({{1.2, -1.5, 1.2}, {1.9, -0.9, 1.6}});
  options.boxes.push_back({{-1.2, 0.9, 0.0}, {-0.7, 1.4, 1.6}});
  return options;
}

fs::path TempOutput(const std::string& name) {
  const fs::path path = fs::temp_directory_path() / ("rgbd_pipeline_test_" + std::to_string(::getpid()) + "_" + name);
  fs::remove_all(path);
  return path;
}

TEST(PipelineTest, SyntheticSequenceGivesAccurateTrajectoryAndAllArtifacts) {
  SyntheticFrameSource source(testing::SyntheticScene(SceneOptions()), testing::CircularTrajectory(24, 0.5, 0.08));
  const fs::path out = TempOutput("full");
  PipelineOptions options;
  options.voxel_size = 0.02;
  options.truncation = 0.08;
  double last_overall = 0.0;
  bool monotonic = true;
  auto result = RunPipeline(source, options, out.string(), [&](const std::string&, double, double overall) {
    monotonic = monotonic && overall >= last_overall;
    last_overall = overall;
    return true;
  });
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_TRUE(monotonic);
  EXPECT_DOUBLE_EQ(last_overall, 1.0);
  for (const char* name : {"mesh.drc", "mesh.glb", "mesh.ply", "mesh_depth_only.drc", "trajectory.txt",
                           "trajectory_rgb.txt", "report.json"}) {
    EXPECT_GT(fs::file_size(out / name), 0u) << name;
  }
  {  // mesh.glb holds the same mesh as mesh.drc
    auto read = [](const fs::path& path) {
      std::ifstream file(path, std::ios::binary);
      return std::string((std::istreambuf_iterator<char>(file)), std::istreambuf_iterator<char>());
    };
    const absl::StatusOr<TriangleMesh> from_glb = DecodeGlb(read(out / "mesh.glb"));
    const absl::StatusOr<TriangleMesh> from_drc = DecodeDraco(read(out / "mesh.drc"));
    ASSERT_TRUE(from_glb.ok()) << from_glb.status();
    ASSERT_TRUE(from_drc.ok()) << from_drc.status();
    EXPECT_EQ(from_glb->num_vertices(), from_drc->num_vertices());
    EXPECT_EQ(from_glb->num_triangles(), from_drc->num_triangles());
    EXPECT_GT(from_glb->num_vertices(), 1000u);
  }
  const nlohmann::json& report = result->report;
  EXPECT_EQ(report["frames"], 24);
  EXPECT_EQ(report["calibration"]["source"], "dataset");  // the synthetic scene says where its camera is from
  EXPECT_DOUBLE_EQ(report["calibration"]["depth"]["fx"].get<double>(), source.calibration().depth.fx);
  EXPECT_GT(report["mesh"]["vertices"].get<int>(), 1000);
  EXPECT_GT(report["mesh"]["max_range_m"].get<double>(), 1.0);
  EXPECT_LT(report["mesh"]["max_range_m"].get<double>(), 4.0);

  std::vector<StampedPose> truth;
  for (size_t i = 0; i < source.size(); ++i) truth.push_back({SyntheticFrameSource::Timestamp(i), source.poses()[i]});
  const auto estimate = ReadTumTrajectory((out / "trajectory.txt").string());
  ASSERT_TRUE(estimate.ok());
  ASSERT_EQ(estimate->size(), 24u);
  const auto evaluation = EvaluateTrajectory(truth, *estimate);
  ASSERT_TRUE(evaluation.ok());
  // Exact depth: sub-millimetre frame-to-model tracking (measured 0.5 mm at 2
  // cm voxels).
  EXPECT_LT(evaluation->ate.rmse, 0.003);
  fs::remove_all(out);
}

// The corridor's frames with the depth beyond `cut` replaced by a wrong surface at `poison`
// metres: a job cut at `cut` must give what it gives on the true frames.
class PoisonedFrameSource : public SyntheticFrameSource {
 public:
  PoisonedFrameSource(testing::SyntheticScene scene, std::vector<Rigid3d> poses, double cut, double poison)
      : SyntheticFrameSource(std::move(scene), std::move(poses)), cut_(cut), poison_(poison) {}
  absl::StatusOr<RgbdFrame> LoadFrame(size_t index) override {
    absl::StatusOr<RgbdFrame> frame = SyntheticFrameSource::LoadFrame(index);
    if (!frame.ok()) return frame;
    const double units = calibration().depth_units_per_metre;
    frame->depth.setTo(static_cast<uint16_t>(poison_ * units), frame->depth > cut_ * units);
    return frame;
  }

 private:
  double cut_, poison_;
};

// The enhanced model end to end (§3.4.4): a corridor whose end wall (6 m) lies beyond the job's
// depth cut at 3 m. The depth-only mesh stops near 3 m; the dense RGB stage adds the far wall to
// mesh.drc; report.json "range_eval" holds it against the depth the job withheld. The same job on
// frames whose depth beyond the cut is wrong gives the same result: no stage reads past the cut.
TEST(PipelineTest, EnhancedModelReachesBeyondTheDepthCutWhichNoStageReads) {
  testing::SyntheticSceneOptions scene;
  scene.room_min = Eigen::Vector3d(-1.0, -1.5, 0.0);
  scene.room_max = Eigen::Vector3d(6.0, 1.5, 2.5);
  scene.boxes.push_back({Eigen::Vector3d(2.5, -0.8, 0.5), Eigen::Vector3d(2.9, -0.05, 1.7)});
  scene.texture_scale = 0.3;
  scene.texture_octaves = 4;  // texture at every range, for the photometric matching
  std::vector<Rigid3d> poses;
  for (int i = 0; i < 16; ++i) {  // sideways along y, looking down the corridor (+x)
    Rigid3d pose = Rigid3d::Identity();
    pose.linear().col(0) = Eigen::Vector3d(0, -1, 0);
    pose.linear().col(1) = Eigen::Vector3d(0, 0, -1);
    pose.linear().col(2) = Eigen::Vector3d(1, 0, 0);
    pose.linear() = Eigen::AngleAxisd((i % 3 - 1) * 2.0 * M_PI / 180.0, Eigen::Vector3d::UnitZ()) * pose.linear();
    pose.translation() = Eigen::Vector3d(0.0, -0.3 + 0.04 * i, 1.25);
    poses.push_back(pose);
  }
  PipelineOptions options;
  options.voxel_size = 0.02;
  options.truncation = 0.08;
  options.depth_max = 3.0;

  SyntheticFrameSource source(testing::SyntheticScene(scene), poses);
  const fs::path out = TempOutput("enhanced");
  auto result = RunPipeline(source, options, out.string());
  ASSERT_TRUE(result.ok()) << result.status();
  const nlohmann::json& report = result->report;
  std::printf("mesh %s\ndense %s\nrange_eval %s\n", report["mesh"].dump().c_str(),
              report["rgb"]["dense"].dump().c_str(), report["range_eval"].dump().c_str());
  ASSERT_TRUE(report["rgb"]["dense"]["run"].get<bool>()) << report["rgb"].dump(2);
  EXPECT_GT(report["rgb"]["dense"]["far_pixels_fused"].get<long>(), 1000) << report["rgb"].dump(2);
  EXPECT_LT(report["mesh"]["max_range_depth_only_m"].get<double>(), 3.8);                 // measured 3.48
  EXPECT_GT(report["mesh"]["max_range_m"].get<double>(), 5.0) << report["mesh"].dump(2);  // measured 6.25
  EXPECT_GT(report["mesh"]["vertices"].get<size_t>(), report["mesh"]["vertices_depth_only"].get<size_t>());
  EXPECT_NE(fs::file_size(out / "mesh.drc"), fs::file_size(out / "mesh_depth_only.drc"));
  // The evaluation against the withheld depth (its own unit test: range_evaluation_test.cc).
  const nlohmann::json& range = report["range_eval"];
  EXPECT_GT(range["pixels_cut_beyond"].get<size_t>(), 16u * 10000u);
  if (range.contains("evaluation")) {
    const nlohmann::json& evaluation = range["evaluation"];
    EXPECT_GT(evaluation["seen_beyond_cut"].get<size_t>(), 1000u);
    EXPECT_GT(evaluation["completeness_5cm"].get<double>(), evaluation["completeness_depth_only_5cm"].get<double>());
    EXPECT_GT(evaluation["max_range_m"].get<double>(), 5.0);
  } else {
    ADD_FAILURE() << "no evaluation: " << range.dump(2);
  }

  PoisonedFrameSource poisoned(testing::SyntheticScene(scene), poses, options.depth_max, 3.2);
  const fs::path out_poisoned = TempOutput("enhanced_poisoned");
  auto same = RunPipeline(poisoned, options, out_poisoned.string());
  ASSERT_TRUE(same.ok()) << same.status();
  const nlohmann::json& again = same->report;
  EXPECT_EQ(again["rejection"], report["rejection"]);
  EXPECT_EQ(again["keyframes"], report["keyframes"]);
  EXPECT_EQ(again["mesh"]["vertices_depth_only"], report["mesh"]["vertices_depth_only"]);
  EXPECT_NEAR(again["mesh"]["vertices"].get<double>(), report["mesh"]["vertices"].get<double>(),
              0.002 * report["mesh"]["vertices"].get<double>());
  const auto first = ReadTumTrajectory((out / "trajectory.txt").string());
  const auto second = ReadTumTrajectory((out_poisoned / "trajectory.txt").string());
  ASSERT_TRUE(first.ok() && second.ok());
  ASSERT_EQ(first->size(), second->size());
  for (size_t i = 0; i < first->size(); ++i) {
    EXPECT_LT(((*first)[i].world_from_camera.translation() - (*second)[i].world_from_camera.translation()).norm(), 1e-4)
        << "frame " << i;
  }
  fs::remove_all(out);
  fs::remove_all(out_poisoned);
}

// A live session's frames (FrameSource::WaitForFrame): the source reveals one frame every few
// milliseconds from another thread, as a capture streaming in would, and completes after the last.
class GrowingFrameSource : public SyntheticFrameSource {
 public:
  using SyntheticFrameSource::SyntheticFrameSource;
  ~GrowingFrameSource() override { Stop(); }
  void Start() {
    feeder_ = std::thread([this] {
      for (size_t i = 1; i <= poses().size(); ++i) {
        std::this_thread::sleep_for(std::chrono::milliseconds(15));
        std::lock_guard<std::mutex> lock(mutex_);
        available_ = i;
        changed_.notify_all();
      }
      std::lock_guard<std::mutex> lock(mutex_);
      complete_ = true;
      changed_.notify_all();
    });
  }
  void Stop() {
    if (feeder_.joinable()) feeder_.join();
  }
  size_t size() const override {
    std::lock_guard<std::mutex> lock(mutex_);
    return available_;
  }
  absl::StatusOr<bool> WaitForFrame(size_t index) override {
    std::unique_lock<std::mutex> lock(mutex_);
    changed_.wait(lock, [&] { return index < available_ || complete_; });
    return index < available_;
  }

 private:
  mutable std::mutex mutex_;
  std::condition_variable changed_;
  size_t available_ = 0;
  bool complete_ = false;
  std::thread feeder_;
};

TEST(PipelineTest, LiveSourceIsConsumedAsItGrowsAndPublishesPreviews) {
  GrowingFrameSource source(testing::SyntheticScene(SceneOptions()), testing::CircularTrajectory(30, 0.5, 0.08));
  const fs::path out = TempOutput("live");
  PipelineOptions options;
  options.voxel_size = 0.02;
  options.truncation = 0.08;
  options.no_rgb = true;
  options.preview_interval_s = 1e-3;  // a preview whenever the last one is published
  PipelineHooks hooks;
  std::mutex mutex;
  std::vector<PipelinePreview> previews;
  std::vector<size_t> tracked;
  hooks.frame_tracked = [&](size_t frames, double) { tracked.push_back(frames); };
  hooks.preview = [&](const PipelinePreview& preview) {
    std::lock_guard<std::mutex> lock(mutex);
    previews.push_back(preview);
  };
  source.Start();
  auto result = RunPipeline(source, options, out.string(), hooks);
  source.Stop();
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->report["frames"], 30);
  ASSERT_EQ(tracked.size(), 30u);
  for (size_t i = 0; i < tracked.size(); ++i) EXPECT_EQ(tracked[i], i + 1);
  ASSERT_FALSE(previews.empty());
  int last_sequence = 0;
  for (const PipelinePreview& preview : previews) {
    EXPECT_GT(preview.sequence, last_sequence);  // in publication order
    last_sequence = preview.sequence;
    EXPECT_GT(preview.frames_processed, 0u);
    EXPECT_LE(preview.frames_processed, 30u);
    EXPECT_FALSE(preview.trajectory_tum.empty());
    const absl::StatusOr<TriangleMesh> mesh = DecodeDraco(preview.mesh_drc);
    ASSERT_TRUE(mesh.ok()) << mesh.status();
    EXPECT_GT(mesh->num_triangles(), 10u);
    EXPECT_TRUE(mesh->has_colors());
  }
  fs::remove_all(out);
}

// A sensor whose colour camera is not the one the calibration describes (7-Scenes' case: its
// intrinsics file gives the depth camera's focal length for both).
class MiscalibratedFrameSource : public SyntheticFrameSource {
 public:
  MiscalibratedFrameSource(testing::SyntheticScene scene, std::vector<Rigid3d> poses, double focal_scale)
      : SyntheticFrameSource(std::move(scene), std::move(poses)), calibration_(SyntheticFrameSource::calibration()) {
    calibration_.color.fx *= focal_scale;
    calibration_.color.fy *= focal_scale;
  }
  const RgbdCalibration& calibration() const override { return calibration_; }

 private:
  RgbdCalibration calibration_;
};

// Issue 25, "never worse than depth alone": the joint solve fits the features with whatever colour
// camera it is given, so its own fit accepts a refinement that follows a wrong one; the depth images
// must agree too. With the true camera the refinement is checked and kept; with a colour focal
// length 12 % off it is checked and rejected, and trajectory.txt is the depth odometry's.
TEST(PipelineTest, RefinementIsKeptOnlyWhereTheDepthImagesAgree) {
  const std::vector<Rigid3d> path = testing::CircularTrajectory(30, 0.5, 0.1);  // 1 s at 30 Hz
  PipelineOptions options;
  options.voxel_size = 0.02;
  options.truncation = 0.08;
  options.dense = false;
  options.range_eval = false;
  std::vector<StampedPose> truth;
  for (size_t i = 0; i < path.size(); ++i) truth.push_back({SyntheticFrameSource::Timestamp(i), path[i]});
  auto run = [&](double focal_scale, const std::string& name, bool check_color_camera,
                 nlohmann::json* calibration = nullptr) {
    MiscalibratedFrameSource source(testing::SyntheticScene(SceneOptions()), path, focal_scale);
    const fs::path out = TempOutput(name);
    options.color_camera_check = check_color_camera;
    auto result = RunPipeline(source, options, out.string());
    EXPECT_TRUE(result.ok()) << result.status();
    nlohmann::json optimization = result.ok() ? result->report["optimization"] : nlohmann::json::object();
    if (calibration != nullptr && result.ok()) *calibration = result->report["calibration"];
    const auto final_poses = ReadTumTrajectory((out / "trajectory.txt").string());
    const auto odometry_poses = ReadTumTrajectory((out / "trajectory_odometry.txt").string());
    EXPECT_TRUE(final_poses.ok() && odometry_poses.ok());
    double final_ate = 1.0, odometry_ate = 1.0;
    if (final_poses.ok() && odometry_poses.ok()) {
      final_ate = EvaluateTrajectory(truth, *final_poses)->ate.rmse;
      odometry_ate = EvaluateTrajectory(truth, *odometry_poses)->ate.rmse;
    }
    fs::remove_all(out);
    return std::make_tuple(optimization, final_ate, odometry_ate);
  };
  {
    const auto [optimization, final_ate, odometry_ate] = run(1.0, "gate_true", false);
    ASSERT_TRUE(optimization.contains("depth_gate")) << optimization.dump();
    EXPECT_EQ(optimization["depth_gate"]["verdict"], "kept") << optimization["depth_gate"].dump();
    EXPECT_GE(optimization["depth_gate"]["odometry"]["pairs"].get<int>(), 5);
    EXPECT_TRUE(optimization["applied"].get<bool>());
    EXPECT_LT(final_ate, 0.005);
  }
  {
    const auto [optimization, final_ate, odometry_ate] = run(1.12, "gate_wrong", false);
    ASSERT_TRUE(optimization.contains("depth_gate")) << optimization.dump();
    EXPECT_EQ(optimization["depth_gate"]["verdict"], "rejected") << optimization["depth_gate"].dump();
    EXPECT_FALSE(optimization["applied"].get<bool>());
    EXPECT_DOUBLE_EQ(final_ate, odometry_ate);  // trajectory.txt is the odometry's
    EXPECT_LT(final_ate, 0.005);
  }
  {
    // With the colour-camera check (the default), the depth edges find the true focal length
    // before any stage runs; with an estimated colour camera the joint solve is not run (its
    // trajectory would follow the estimate's focal length) and the odometry is the trajectory.
    nlohmann::json calibration;
    const auto [optimization, final_ate, odometry_ate] = run(1.12, "gate_checked", true, &calibration);
    ASSERT_TRUE(calibration.contains("edge_check")) << calibration.dump();
    EXPECT_TRUE(calibration["edge_check"]["adopted"].get<bool>()) << calibration["edge_check"].dump();
    const double true_fx = SyntheticFrameSource(testing::SyntheticScene(SceneOptions()), path).calibration().color.fx;
    EXPECT_NEAR(calibration["color"]["fx"].get<double>(), true_fx, 0.01 * true_fx);
    EXPECT_FALSE(optimization["applied"].get<bool>()) << optimization.dump();
    EXPECT_DOUBLE_EQ(final_ate, odometry_ate);
    EXPECT_LT(final_ate, 0.005);
  }
}

// A two-camera rig (issue 25): colour from a 640x480 camera, depth from a 320x240 depth camera
// 2.5 cm beside it and turned by 2 degrees, with a calibration that says so. The frames' poses are
// the depth camera's (what trajectory.txt holds).
class TwoCameraFrameSource : public FrameSource {
 public:
  // depth_scale: the depth camera's size against 320x240 (a phone's depth: 0.5, 160x120).
  TwoCameraFrameSource(testing::SyntheticSceneOptions scene, std::vector<Rigid3d> world_from_depth,
                       double depth_scale = 1.0)
      : poses_(std::move(world_from_depth)) {
    calibration_.color = scene.camera;
    calibration_.depth.width = static_cast<int>(320 * depth_scale);
    calibration_.depth.height = static_cast<int>(240 * depth_scale);
    calibration_.depth.fx = calibration_.depth.fy = 290.0 * depth_scale;
    calibration_.depth.cx = (159.5 + 0.5) * depth_scale - 0.5;
    calibration_.depth.cy = (119.5 + 0.5) * depth_scale - 0.5;
    calibration_.color_from_depth.linear() =
        Eigen::AngleAxisd(2.0 * M_PI / 180.0, Eigen::Vector3d::UnitY()).toRotationMatrix();
    calibration_.color_from_depth.translation() = Eigen::Vector3d(-0.025, 0.0, 0.0);
    calibration_.depth_units_per_metre = scene.depth_units_per_metre;
    calibration_.depth_registered_to_color = false;
    calibration_.source = "file";
    calibration_.source_detail = "the synthetic rig's exact cameras";
    color_scene_.emplace(scene);
    scene.camera = calibration_.depth;
    depth_scene_.emplace(scene);
  }
  const RgbdCalibration& calibration() const override { return calibration_; }
  size_t size() const override { return poses_.size(); }
  absl::StatusOr<RgbdFrame> LoadFrame(size_t index) override {
    const double t = SyntheticFrameSource::Timestamp(index);
    RgbdFrame frame =
        color_scene_->Render(poses_[index] * calibration_.color_from_depth.inverse(), static_cast<int>(index), t);
    frame.depth = depth_scene_->Render(poses_[index], static_cast<int>(index), t).depth;
    return frame;
  }

 private:
  std::vector<Rigid3d> poses_;
  RgbdCalibration calibration_;
  std::optional<testing::SyntheticScene> color_scene_, depth_scene_;
};

// The front end reads a two-camera rig's depth through the calibration (depth_registration.h): its
// tracks get depth points, so the joint solve has depth ranges and the RGB model control points,
// as with registered depth (before: none, and the registration always failed).
// More than 90 % of the Draco mesh's vertices have a colour other than black.
void ExpectColouredMesh(const fs::path& drc_path) {
  std::ifstream drc(drc_path, std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(drc)), std::istreambuf_iterator<char>());
  const absl::StatusOr<TriangleMesh> mesh = DecodeDraco(bytes);
  ASSERT_TRUE(mesh.ok()) << mesh.status();
  ASSERT_TRUE(mesh->has_colors());
  size_t coloured = 0;
  for (const auto& c : mesh->colors) coloured += (c[0] > 0 || c[1] > 0 || c[2] > 0) ? 1 : 0;
  EXPECT_GT(coloured, mesh->num_vertices() * 9 / 10) << drc_path;
}

TEST(PipelineTest, TwoCameraRigGetsDepthPointsLikeARegisteredSensor) {
  const std::vector<Rigid3d> path = testing::CircularTrajectory(30, 0.5, 0.1);
  TwoCameraFrameSource source(SceneOptions(), path);
  PipelineOptions options;
  options.voxel_size = 0.02;
  options.truncation = 0.08;
  options.dense = false;
  options.range_eval = false;
  const fs::path out = TempOutput("two_cameras");
  auto result = RunPipeline(source, options, out.string());
  ASSERT_TRUE(result.ok()) << result.status();
  const nlohmann::json& report = result->report;
  EXPECT_GT(report["optimization"]["depth_residuals"].get<int>(), 1000) << report["optimization"].dump();
  EXPECT_GT(report["rejection"]["matches_in"].get<int64_t>(), 0);
  EXPECT_TRUE(report["registration"]["success"].get<bool>()) << report["registration"].dump();
  EXPECT_GT(report["registration"]["checkpoints"].get<int>(), 10);
  std::vector<StampedPose> truth;
  for (size_t i = 0; i < path.size(); ++i) truth.push_back({SyntheticFrameSource::Timestamp(i), path[i]});
  const auto estimate = ReadTumTrajectory((out / "trajectory.txt").string());
  ASSERT_TRUE(estimate.ok());
  EXPECT_LT(EvaluateTrajectory(truth, *estimate)->ate.rmse, 0.005);
  // The depth model is coloured through the depth camera's pixels (ColorOnDepthGrid): before, a
  // two-camera rig's mesh had no colour at all. Here the refined poses re-fuse it (FuseAgain).
  ExpectColouredMesh(out / "mesh_depth_only.drc");
  fs::remove_all(out);

  // The depth side alone keeps the frame loop's fusion, whose colour comes through the raw depth
  // the prefetcher must keep for such rigs (it dropped it, and the mesh was black).
  options.no_rgb = true;
  const fs::path depth_only = TempOutput("two_cameras_no_rgb");
  ASSERT_TRUE(RunPipeline(source, options, depth_only.string()).ok());
  ExpectColouredMesh(depth_only / "mesh_depth_only.drc");
  fs::remove_all(depth_only);
}

// A phone's depth image is a fraction of a Kinect's (256x192, here 160x120): the odometry's pixel
// strides and the model's ray-cast level, set for 640 pixels, shrink with it, so the ICP keeps
// enough samples for its gates (before, a phone capture written from fr1/rpy fell back on 199 of
// its 200 frames; here 4 of 60 without the change).
TEST(PipelineTest, PhoneSizedDepthIsTrackedWithoutFallBacks) {
  const std::vector<Rigid3d> path = testing::CircularTrajectory(60, 0.5, 0.1);
  TwoCameraFrameSource source(SceneOptions(), path, /*depth_scale=*/0.5);
  PipelineOptions options;
  options.voxel_size = 0.02;
  options.truncation = 0.08;
  options.no_rgb = true;
  options.dense = false;
  options.range_eval = false;
  const fs::path out = TempOutput("phone_depth");
  auto result = RunPipeline(source, options, out.string());
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->report["odometry"]["fallbacks"].get<int>(), 0) << result->report["odometry"].dump();
  std::vector<StampedPose> truth;
  for (size_t i = 0; i < path.size(); ++i) truth.push_back({SyntheticFrameSource::Timestamp(i), path[i]});
  const auto estimate = ReadTumTrajectory((out / "trajectory.txt").string());
  ASSERT_TRUE(estimate.ok());
  EXPECT_LT(EvaluateTrajectory(truth, *estimate)->ate.rmse, 0.01);
  fs::remove_all(out);
}

TEST(PipelineTest, CancelStopsTheRun) {
  SyntheticFrameSource source(testing::SyntheticScene(SceneOptions()), testing::CircularTrajectory(10, 0.5, 0.03));
  const fs::path out = TempOutput("cancel");
  int calls = 0;
  auto result = RunPipeline(source, PipelineOptions{}, out.string(),
                            [&](const std::string&, double, double) { return ++calls < 3; });
  EXPECT_EQ(result.status().code(), absl::StatusCode::kCancelled);
  EXPECT_FALSE(fs::exists(out / "report.json"));
  fs::remove_all(out);
}

TEST(PipelineTest, BadInputFailsWithStatus) {
  SyntheticFrameSource empty(testing::SyntheticScene(SceneOptions()), {});
  EXPECT_EQ(RunPipeline(empty, PipelineOptions{}, TempOutput("empty").string()).status().code(),
            absl::StatusCode::kInvalidArgument);
  PipelineOptions bad;
  bad.depth_max = 0.05;
  SyntheticFrameSource one(testing::SyntheticScene(SceneOptions()), testing::CircularTrajectory(2));
  EXPECT_EQ(RunPipeline(one, bad, TempOutput("bad").string()).status().code(), absl::StatusCode::kInvalidArgument);
}

// The dense stage's frames: every stride-th posed frame, the stride raised for a long scan so that
// at most dense_max_frames are matched; stride 0: the key frames, thinned the same way.
TEST(PipelineOptionsTest, DenseFramesFollowTheStrideAndTheCap) {
  int stride = -1;
  EXPECT_EQ(SelectDenseFrames(9, {0, 4, 8}, 2, 300, &stride), (std::vector<size_t>{0, 2, 4, 6, 8}));
  EXPECT_EQ(stride, 2);
  // 9000 frames (5 minutes at 30 Hz) under a cap of 300: every 30th.
  const std::vector<size_t> long_scan = SelectDenseFrames(9000, {}, 2, 300, &stride);
  EXPECT_EQ(long_scan.size(), 300u);
  EXPECT_EQ(stride, 30);
  EXPECT_EQ(long_scan[1], 30u);
  EXPECT_EQ(SelectDenseFrames(9001, {}, 2, 300, &stride).size(), 291u);  // stride 31
  EXPECT_EQ(stride, 31);
  // The key frames, as they are, or every 2nd of them past the cap.
  const std::vector<size_t> keyframes = {0, 7, 15, 30, 44, 60, 71};
  EXPECT_EQ(SelectDenseFrames(80, keyframes, 0, 300, &stride), keyframes);
  EXPECT_EQ(stride, 0);
  EXPECT_EQ(SelectDenseFrames(80, keyframes, 0, 4, &stride), (std::vector<size_t>{0, 15, 44, 71}));
  EXPECT_EQ(stride, 2);
  EXPECT_TRUE(SelectDenseFrames(0, {}, 2, 300, &stride).empty());
}

TEST(PipelineOptionsTest, JsonRoundTripAndUnknownKeys) {
  PipelineOptions options;
  options.depth_max = 1.5;
  options.no_rgb = true;
  options.model_raycast_every = 5;
  options.icp_iterations = {2, 3};
  options.dense_frame_stride = 3;
  options.dense_min_views = 4;
  options.dense_max_frames = 50;
  options.dense_max_relative_sigma = 0.015;
  options.dense_match_only_unexplained = false;
  options.rgb_guided_matching = false;
  options.dense_refine_translation = true;
  options.rgb_sift_first_octave = -1;
  options.rgb_sift_contrast_threshold = 0.02;
  const auto parsed = PipelineOptions::FromJson(options.ToJson());
  ASSERT_TRUE(parsed.ok());
  EXPECT_DOUBLE_EQ(parsed->depth_max, 1.5);
  EXPECT_TRUE(parsed->no_rgb);
  EXPECT_EQ(parsed->model_raycast_every, 5);
  EXPECT_EQ(parsed->icp_iterations, (std::vector<int>{2, 3}));
  EXPECT_EQ(parsed->dense_frame_stride, 3);
  EXPECT_EQ(parsed->dense_min_views, 4);
  EXPECT_EQ(parsed->dense_max_frames, 50);
  EXPECT_FALSE(parsed->dense_match_only_unexplained);
  EXPECT_FALSE(parsed->rgb_guided_matching);
  EXPECT_TRUE(parsed->dense_refine_translation);
  EXPECT_EQ(parsed->rgb_sift_first_octave, -1);
  EXPECT_EQ(PipelineOptions().rgb_sift_first_octave, 0);
  EXPECT_FALSE(PipelineOptions::FromJson({{"rgb_sift_first_octave", 1}}).ok());
  EXPECT_DOUBLE_EQ(parsed->rgb_sift_contrast_threshold, 0.02);
  EXPECT_FALSE(PipelineOptions::FromJson({{"rgb_sift_contrast_threshold", 0.0}}).ok());
  EXPECT_FALSE(PipelineOptions().dense_refine_translation);
  EXPECT_TRUE(PipelineOptions().dense_match_only_unexplained && PipelineOptions().rgb_guided_matching);
  EXPECT_FALSE(PipelineOptions::FromJson({{"dense_max_frames", 2}}).ok());
  EXPECT_DOUBLE_EQ(parsed->dense_max_relative_sigma, 0.015);
  EXPECT_FALSE(PipelineOptions::FromJson({{"dense_frame_stride", -1}}).ok());
  EXPECT_FALSE(PipelineOptions::FromJson({{"dense_min_views", 9}}).ok());
  EXPECT_FALSE(PipelineOptions::FromJson({{"dense_min_views", 1}}).ok());
  EXPECT_FALSE(PipelineOptions::FromJson({{"dense_max_relative_sigma", 0.0}}).ok());
  EXPECT_FALSE(PipelineOptions::FromJson({{"model_raycast_every", 0}}).ok());
  EXPECT_FALSE(PipelineOptions::FromJson({{"icp_iterations", std::vector<int>{}}}).ok());
  EXPECT_FALSE(PipelineOptions::FromJson({{"icp_iterations", std::vector<int>{4, -1}}}).ok());
  EXPECT_FALSE(PipelineOptions::FromJson({{"depht_max", 2.0}}).ok());
  EXPECT_FALSE(PipelineOptions::FromJson({{"depth_max", "far"}}).ok());
  EXPECT_FALSE(PipelineOptions::FromJson({{"voxel_size", -1.0}}).ok());
}

}  // namespace
}  // namespace rgbd
