#include "worker/pipeline/pipeline.h"

#include <gtest/gtest.h>

#include <filesystem>

#include "common/dataset/trajectory_io.h"
#include "common/eval/trajectory_eval.h"
#include "tests/testing/synthetic_scene.h"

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
  for (const char* name :
       {"mesh.drc", "mesh.ply", "mesh_depth_only.drc", "trajectory.txt", "trajectory_rgb.txt", "report.json"}) {
    EXPECT_GT(fs::file_size(out / name), 0u) << name;
  }
  const nlohmann::json& report = result->report;
  EXPECT_EQ(report["frames"], 24);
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

TEST(PipelineOptionsTest, JsonRoundTripAndUnknownKeys) {
  PipelineOptions options;
  options.depth_max = 1.5;
  options.no_rgb = true;
  options.model_raycast_every = 5;
  options.icp_iterations = {2, 3};
  const auto parsed = PipelineOptions::FromJson(options.ToJson());
  ASSERT_TRUE(parsed.ok());
  EXPECT_DOUBLE_EQ(parsed->depth_max, 1.5);
  EXPECT_TRUE(parsed->no_rgb);
  EXPECT_EQ(parsed->model_raycast_every, 5);
  EXPECT_EQ(parsed->icp_iterations, (std::vector<int>{2, 3}));
  EXPECT_FALSE(PipelineOptions::FromJson({{"model_raycast_every", 0}}).ok());
  EXPECT_FALSE(PipelineOptions::FromJson({{"icp_iterations", std::vector<int>{}}}).ok());
  EXPECT_FALSE(PipelineOptions::FromJson({{"icp_iterations", std::vector<int>{4, -1}}}).ok());
  EXPECT_FALSE(PipelineOptions::FromJson({{"depht_max", 2.0}}).ok());
  EXPECT_FALSE(PipelineOptions::FromJson({{"depth_max", "far"}}).ok());
  EXPECT_FALSE(PipelineOptions::FromJson({{"voxel_size", -1.0}}).ok());
}

}  // namespace
}  // namespace rgbd
