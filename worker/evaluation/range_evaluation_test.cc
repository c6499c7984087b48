#include "worker/evaluation/range_evaluation.h"

#include <gtest/gtest.h>

#include <cmath>

#include "tests/testing/synthetic_scene.h"

namespace rgbd {
namespace {

// A square grid of vertices (two triangles a cell) in the plane x = `x`, over y and z in
// [-half, half] (world metres), `step` apart.
TriangleMesh PlaneAtX(double x, double half_y, double half_z, double step) {
  TriangleMesh mesh;
  const int ny = static_cast<int>(std::round(2 * half_y / step)) + 1;
  const int nz = static_cast<int>(std::round(2 * half_z / step)) + 1;
  for (int j = 0; j < nz; ++j) {
    for (int i = 0; i < ny; ++i) {
      mesh.positions.emplace_back(static_cast<float>(x), static_cast<float>(-half_y + i * step),
                                  static_cast<float>(-half_z + j * step));
    }
  }
  for (int j = 0; j + 1 < nz; ++j) {
    for (int i = 0; i + 1 < ny; ++i) {
      const uint32_t a = static_cast<uint32_t>(j * ny + i);
      mesh.triangles.push_back({a, a + 1, a + static_cast<uint32_t>(ny)});
      mesh.triangles.push_back({a + 1, a + static_cast<uint32_t>(ny) + 1, a + static_cast<uint32_t>(ny)});
    }
  }
  return mesh;
}

TriangleMesh Concatenate(const TriangleMesh& a, const TriangleMesh& b) {
  TriangleMesh out = a;
  const uint32_t offset = static_cast<uint32_t>(a.positions.size());
  out.positions.insert(out.positions.end(), b.positions.begin(), b.positions.end());
  for (const auto& t : b.triangles) out.triangles.push_back({t[0] + offset, t[1] + offset, t[2] + offset});
  return out;
}

// A room whose far wall (x = 3 m) fills the view of a camera near the origin looking along +x;
// the depth cut at 2 m leaves that wall to the reference alone.
class RangeEvaluationTest : public ::testing::Test {
 protected:
  RangeEvaluationTest() : scene_(SceneOptions()) {
    // Camera axes in the world: x right = -y, y down = -z, z forward = +x.
    Eigen::Matrix3d rotation;
    rotation << 0, 0, 1, -1, 0, 0, 0, -1, 0;
    for (int k = 0; k < 5; ++k) {
      const Eigen::Vector3d position(0.05 * k - 0.1, 0.04 * (k % 2) - 0.02, 0.03 * (k % 3) - 0.03);
      frames_.push_back({static_cast<size_t>(k), MakeRigid3d(Eigen::Quaterniond(rotation), position)});
    }
    // The depth-only model: a patch behind the cameras, which no frame sees.
    depth_only_ = PlaneAtX(-0.9, 0.3, 0.3, 0.05);
    options_.beyond_m = 2.0;
    options_.threads = 2;
  }

  static testing::SyntheticSceneOptions SceneOptions() {
    testing::SyntheticSceneOptions o;
    o.room_min = {-1.0, -4.0, -2.0};
    o.room_max = {3.0, 4.0, 2.0};
    return o;
  }

  absl::StatusOr<RangeEvalResult> Evaluate(const TriangleMesh& enhanced) const {
    return EvaluateRangeExtension(
        enhanced, depth_only_, scene_.calibration(), frames_,
        [this](size_t i) { return scene_.Render(frames_[i].world_from_depth, static_cast<int>(i), i / 30.0); },
        options_);
  }

  // The wall's part of the enhanced mesh, offset along +x (away from the cameras) by `offset`.
  TriangleMesh Wall(double offset) const { return PlaneAtX(3.0 + offset, 2.4, 1.9, 0.02); }

  testing::SyntheticScene scene_;
  std::vector<RangeEvalFrame> frames_;
  TriangleMesh depth_only_;
  RangeEvalOptions options_;
};

TEST_F(RangeEvaluationTest, AWallTenCentimetresBehindReadsPlusTenCentimetres) {
  const TriangleMesh wall = Wall(0.10);
  const auto result = Evaluate(Concatenate(depth_only_, wall));
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->extra_vertices, wall.positions.size());
  EXPECT_GT(result->seen_beyond_cut, wall.positions.size() / 2);
  // Along the ray the 10 cm normal offset reads 10 cm at the image centre and up to 1/cos of the
  // ray's angle (~1.18) at the corners.
  EXPECT_GE(result->error_signed_median_m, 0.099);
  EXPECT_LE(result->error_signed_median_m, 0.112);
  EXPECT_NEAR(result->error_abs_median_m, result->error_signed_median_m, 1e-9);
  EXPECT_LE(result->error_abs_p90_m, 0.118);
  EXPECT_NEAR(result->error_rel_signed_median, result->error_signed_median_m / 3.0, 0.003);
  EXPECT_EQ(result->within_3_sigma, 0.0);  // 3 sigma at 3 m is 3.9 cm
  EXPECT_GT(result->reference_samples, 1000u);
  EXPECT_LT(result->completeness_5cm, 0.01);
  EXPECT_EQ(result->completeness_depth_only_5cm, 0.0);
  // The fronto-parallel wall's sensor depth is z = 2.9-3.1 m (the cameras' x offsets): the bands
  // from the 2 m cut, 0.5 m wide, that hold it carry every seen vertex and sample, with the error.
  size_t seen = 0, samples = 0;
  for (const RangeEvalBand& band : result->bands) {
    EXPECT_GE(band.from_m, 2.5 - 1e-9);
    EXPECT_NEAR(band.to_m - band.from_m, 0.5, 1e-9);
    seen += band.seen;
    samples += band.reference_samples;
    if (band.seen > 0) {
      EXPECT_GE(band.error_signed_median_m, 0.099);
      EXPECT_LE(band.error_signed_median_m, 0.118);
    }
  }
  EXPECT_EQ(seen, result->seen_beyond_cut);
  EXPECT_EQ(samples, result->reference_samples);
}

TEST_F(RangeEvaluationTest, AWallInFrontReadsNegative) {
  const auto result = Evaluate(Concatenate(depth_only_, Wall(-0.10)));
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_LE(result->error_signed_median_m, -0.099);
  EXPECT_GE(result->error_signed_median_m, -0.112);
}

TEST_F(RangeEvaluationTest, TheRightWallIsCompleteAndWithinTheNoise) {
  const auto result = Evaluate(Concatenate(depth_only_, Wall(0.0)));
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_LT(std::abs(result->error_signed_median_m), 0.002);
  EXPECT_LT(result->error_abs_p90_m, 0.004);
  EXPECT_GT(result->within_3_sigma, 0.99);
  EXPECT_GT(result->completeness_5cm, 0.99);
  EXPECT_EQ(result->completeness_depth_only_5cm, 0.0);
  // The fronto-parallel wall is at z = 3 m less the cameras' x (-0.1 .. 0.1).
  EXPECT_NEAR(result->max_range_m, 3.0, 0.12);
  EXPECT_NEAR(result->reference_max_depth_m, result->max_range_m, 0.02);
  ASSERT_FALSE(result->bands.empty());
  for (const RangeEvalBand& band : result->bands) EXPECT_GT(band.completeness_5cm, 0.99);
}

TEST_F(RangeEvaluationTest, NothingBeyondTheSensorsReachIsNoReference) {
  options_.beyond_m = 3.5;  // every pixel sees the wall nearer than this
  const auto result = Evaluate(Concatenate(depth_only_, Wall(0.0)));
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->reference_samples, 0u);
  EXPECT_EQ(result->seen_beyond_cut, 0u);
  EXPECT_EQ(result->completeness_5cm, 0.0);
}

TEST_F(RangeEvaluationTest, TheDepthOnlyMeshAddsNothing) {
  const auto result = Evaluate(depth_only_);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->extra_vertices, 0u);
  EXPECT_EQ(result->seen_beyond_cut, 0u);
}

TEST_F(RangeEvaluationTest, HiddenExtraVerticesAreNotHeldAgainstTheSensor) {
  // A wrong wall 50 cm behind the right one, hidden from every camera by it: only the right wall's
  // vertices are seen, so the error stays at the right wall's.
  const TriangleMesh enhanced = Concatenate(Concatenate(depth_only_, Wall(0.0)), Wall(0.5));
  const auto result = Evaluate(enhanced);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->extra_vertices, 2 * Wall(0.0).positions.size());
  EXPECT_LT(result->seen_beyond_cut, Wall(0.0).positions.size() + 1);
  EXPECT_LT(std::abs(result->error_signed_median_m), 0.002);
}

TEST(SelectRangeEvalFramesTest, AssociatesByTimeAndSpreadsEvenly) {
  std::vector<double> stamps;
  for (int i = 0; i < 100; ++i) stamps.push_back(i / 30.0);
  std::vector<StampedPose> poses;
  for (int i = 10; i < 90; ++i) {  // frames 10..89 are posed, 5 ms off
    poses.push_back({i / 30.0 + 0.005, MakeRigid3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(i, 0, 0))});
  }
  const auto all = SelectRangeEvalFrames(stamps, poses, 1000, 0.02);
  ASSERT_EQ(all.size(), 80u);
  EXPECT_EQ(all.front().index, 10u);
  EXPECT_EQ(all.back().world_from_depth.translation().x(), 89.0);
  const auto some = SelectRangeEvalFrames(stamps, poses, 5, 0.02);
  ASSERT_EQ(some.size(), 5u);
  EXPECT_EQ(some.front().index, 10u);
  EXPECT_EQ(some.back().index, 89u);
  EXPECT_TRUE(SelectRangeEvalFrames(stamps, poses, 5, 0.001).empty());
}

TEST(RangeEvalOptionsTest, RejectsBadValues) {
  std::string why;
  RangeEvalOptions options;
  EXPECT_TRUE(options.Check(&why));
  options.beyond_m = 0.0;
  EXPECT_FALSE(options.Check(&why));
  options = {};
  options.sensor_depth_max_m = 1.0;
  EXPECT_FALSE(options.Check(&why));
  options = {};
  options.pixel_stride = 0;
  EXPECT_FALSE(options.Check(&why));
}

}  // namespace
}  // namespace rgbd
