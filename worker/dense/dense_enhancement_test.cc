#include "worker/dense/dense_enhancement.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "tests/testing/synthetic_scene.h"
#include "worker/export/ply_io.h"
#include "worker/meshing/marching_cubes.h"

namespace rgbd {
namespace {

Rigid3d LookingAlongX(const Eigen::Vector3d& position, double yaw_deg) {
  Eigen::Matrix3d camera_axes;  // camera x = world -y, camera y = world -z,
                                // camera z = world +x
  camera_axes.col(0) = Eigen::Vector3d(0, -1, 0);
  camera_axes.col(1) = Eigen::Vector3d(0, 0, -1);
  camera_axes.col(2) = Eigen::Vector3d(1, 0, 0);
  Rigid3d pose = Rigid3d::Identity();
  pose.linear() = Eigen::AngleAxisd(yaw_deg * M_PI / 180.0, Eigen::Vector3d::UnitZ()).toRotationMatrix() * camera_axes;
  pose.translation() = position;
  return pose;
}

// The scene of issue #9: a corridor whose end wall (x = 6 m) is beyond the
// sensor's 3 m, a box whose front face (x = 2.5 m) has a "glass" patch the
// sensor never measures, and random holes.
constexpr double kSensorRange = 3.0;
constexpr double kFarWallX = 6.0;
const Eigen::Vector3d kPatchMin(2.5, -0.6, 0.8), kPatchMax(2.5, -0.2, 1.4);

bool InPatch(const Eigen::Vector3d& p, double margin = 0.0) {
  return std::abs(p.x() - kPatchMin.x()) < 0.005 && p.y() > kPatchMin.y() - margin && p.y() < kPatchMax.y() + margin &&
         p.z() > kPatchMin.z() - margin && p.z() < kPatchMax.z() + margin;
}

testing::SyntheticSceneOptions CorridorScene() {
  testing::SyntheticSceneOptions scene;
  scene.room_min = Eigen::Vector3d(-1.0, -1.5, 0.0);
  scene.room_max = Eigen::Vector3d(kFarWallX, 1.5, 2.5);
  scene.boxes.push_back({Eigen::Vector3d(2.5, -0.8, 0.5), Eigen::Vector3d(2.9, -0.05, 1.7)});
  scene.texture_scale = 0.3;
  scene.texture_octaves = 4;
  scene.max_depth = kSensorRange;
  scene.hole_fraction = 0.02;
  return scene;
}

// The corridor's eight key frames: two heights, four lateral positions, yaw -2, 0, +2 deg in turn.
std::vector<Rigid3d> CorridorPoses() {
  std::vector<Rigid3d> poses;
  int index = 0;
  for (double z : {1.1, 1.4}) {
    for (double y : {-0.3, -0.1, 0.1, 0.3}) poses.push_back(LookingAlongX({0.0, y, z}, (index++ % 3 - 1) * 2.0));
  }
  return poses;
}

// The depth model's TSDF (truncation four voxels).
TsdfOptions CorridorTsdf(double voxel_size, double depth_max) {
  TsdfOptions options;
  options.voxel_size = voxel_size;
  options.truncation = 4.0 * voxel_size;
  options.depth_max = depth_max;
  options.threads = 2;
  return options;
}

bool Visible(const testing::SyntheticScene& scene, const Rigid3d& world_from_camera, const Eigen::Vector3d& point) {
  const Eigen::Vector3d in_camera = world_from_camera.inverse() * point;
  if (in_camera.z() <= 0.1) return false;
  const PinholeCamera& camera = scene.options().camera;
  const Eigen::Vector2d pixel = camera.Project(in_camera);
  if (pixel.x() < 12 || pixel.y() < 12 || pixel.x() > camera.width - 13 || pixel.y() > camera.height - 13) return false;
  const Eigen::Vector3d offset = point - world_from_camera.translation();
  const double distance = scene.CastRay(world_from_camera.translation(), offset.normalized());
  return std::abs(distance - offset.norm()) < 0.01;
}

// Share of `samples` with a mesh vertex within `radius`.
double Coverage(const TriangleMesh& mesh, const std::vector<Eigen::Vector3d>& samples, double radius) {
  if (samples.empty()) return 0.0;
  int covered = 0;
  const float r2 = static_cast<float>(radius * radius);
  for (const Eigen::Vector3d& sample : samples) {
    const Eigen::Vector3f s = sample.cast<float>();
    for (const Eigen::Vector3f& p : mesh.positions) {
      if ((p - s).squaredNorm() < r2) {
        ++covered;
        break;
      }
    }
  }
  return static_cast<double>(covered) / samples.size();
}

TEST(DenseEnhancementTest, CoversTheFarWallAndTheHolesWithinTheStereoBound) {
  const testing::SyntheticScene scene(CorridorScene());
  const RgbdCalibration calibration = scene.calibration();
  const std::vector<Rigid3d> poses = CorridorPoses();
  // Key frames; the patch is never measured (depth zeroed where the pixel's
  // surface is on it).
  std::vector<KeyFrameView> key_frames;
  const TsdfOptions tsdf_options = CorridorTsdf(0.02, kSensorRange);
  TsdfVolume volume(tsdf_options);
  const PinholeCamera& camera = calibration.color;
  for (size_t i = 0; i < poses.size(); ++i) {
    RgbdFrame frame = scene.Render(poses[i], static_cast<int>(i));
    for (int v = 0; v < camera.height; ++v) {
      for (int u = 0; u < camera.width; ++u) {
        const Eigen::Vector3d ray((u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, 1.0);
        const Eigen::Vector3d direction = (poses[i].rotation() * ray).normalized();
        const double distance = scene.CastRay(poses[i].translation(), direction);
        if (distance > 0 && InPatch(poses[i].translation() + distance * direction)) frame.depth.at<uint16_t>(v, u) = 0;
      }
    }
    cv::Mat depth_m;
    frame.depth.convertTo(depth_m, CV_32F, 1.0 / calibration.depth_units_per_metre);
    volume.Integrate(depth_m, frame.color, camera, poses[i]);
    key_frames.push_back({frame.color_timestamp, frame.color, frame.depth, poses[i]});
  }
  MeshingOptions meshing;
  meshing.threads = 2;
  const TriangleMesh depth_only = ExtractMesh(volume, meshing);

  DenseOptions options;
  options.sweep.depth_min = 1.0;
  options.sweep.depth_max = 9.0;
  options.sensor_depth_max = kSensorRange;
  options.keep_depth_maps = true;
  const absl::StatusOr<DenseResult> dense = RunDenseEnhancement(key_frames, calibration, options, &volume);
  ASSERT_TRUE(dense.ok()) << dense.status();
  const TriangleMesh near_enhanced = ExtractMesh(volume, meshing);
  const TriangleMesh enhanced = MergeMeshes(near_enhanced, dense->far_mesh);
  ASSERT_TRUE(enhanced.IsValid());
  // For the picture in docs/dense.md: RGBD_DENSE_TEST_OUT=DIR writes both
  // meshes there.
  if (const char* dump = std::getenv("RGBD_DENSE_TEST_OUT"); dump != nullptr) {
    EXPECT_TRUE(WritePly(std::string(dump) + "/synthetic_depth_only.ply", depth_only).ok());
    EXPECT_TRUE(WritePly(std::string(dump) + "/synthetic_enhanced.ply", enhanced).ok());
  }
  EXPECT_EQ(dense->stats.matched_key_frames, static_cast<int>(poses.size())) << dense->stats.BriefReport();
  // Only what the depth model lacks was swept (match_only_unexplained): the far wall, the patch,
  // the sensor's holes that no key frame filled.
  EXPECT_LT(dense->stats.matched_share, 0.65) << dense->stats.BriefReport();
  EXPECT_GT(dense->stats.matched_share, 0.3);
  EXPECT_GT(dense->stats.near_pixels_fused, 0);
  EXPECT_GT(dense->stats.far_pixels_fused, 0);

  // The stereo noise bound: sigma_z = z^2 sigma_px / (f b) with the median
  // neighbour baseline.
  std::vector<double> baselines;
  for (int i = 0; i < static_cast<int>(poses.size()); ++i) {
    for (int n : SelectNeighbours(poses, i, options)) {
      baselines.push_back((poses[n].translation() - poses[i].translation()).norm());
    }
  }
  std::nth_element(baselines.begin(), baselines.begin() + baselines.size() / 2, baselines.end());
  const double baseline = baselines[baselines.size() / 2];
  const double focal = dense->camera.fx;
  auto stereo_sigma = [&](double z) { return z * z * options.sweep.disparity_sigma_px / (focal * baseline); };

  // Coverage of the far wall and of the patch, from samples seen by at least 3
  // key frames.
  std::vector<Eigen::Vector3d> wall_samples, patch_samples;
  auto seen_by_three = [&](const Eigen::Vector3d& p) {
    int views = 0;
    for (const Rigid3d& pose : poses) views += Visible(scene, pose, p) ? 1 : 0;
    return views >= 3;
  };
  for (double y = -1.3; y <= 1.3; y += 0.1) {
    for (double z = 0.2; z <= 2.3; z += 0.1) {
      const Eigen::Vector3d p(kFarWallX, y, z);
      if (seen_by_three(p)) wall_samples.push_back(p);
    }
  }
  for (double y = kPatchMin.y() + 0.05; y <= kPatchMax.y() - 0.05; y += 0.05) {
    for (double z = kPatchMin.z() + 0.05; z <= kPatchMax.z() - 0.05; z += 0.05) {
      const Eigen::Vector3d p(kPatchMin.x(), y, z);
      if (seen_by_three(p)) patch_samples.push_back(p);
    }
  }
  ASSERT_GT(wall_samples.size(), 100u);
  ASSERT_GT(patch_samples.size(), 20u);
  const double wall_radius = 3.0 * stereo_sigma(kFarWallX), patch_radius = 0.05;
  const double wall_depth_only = Coverage(depth_only, wall_samples, wall_radius);
  const double wall_enhanced = Coverage(enhanced, wall_samples, wall_radius);
  const double patch_depth_only = Coverage(depth_only, patch_samples, patch_radius);
  const double patch_enhanced = Coverage(enhanced, patch_samples, patch_radius);
  EXPECT_LT(wall_depth_only, 0.02);
  EXPECT_GT(wall_enhanced, 0.85) << dense->stats.BriefReport();
  EXPECT_LT(patch_depth_only, 0.3);
  EXPECT_GT(patch_enhanced, 0.9);

  // Accuracy against the true surface: far-wall vertices within the stereo
  // bound at 6 m (RMSE), patch vertices within the bound at 2.5 m plus half a
  // voxel.
  double wall_sq = 0.0, patch_sq = 0.0;
  int wall_n = 0, patch_n = 0;
  for (const Eigen::Vector3f& p : dense->far_mesh.positions) {
    if (p.x() < kFarWallX - 0.5) continue;
    wall_sq += std::pow(scene.DistanceToSurface(p.cast<double>()), 2);
    ++wall_n;
  }
  for (const Eigen::Vector3f& p : near_enhanced.positions) {
    const Eigen::Vector3d q = p.cast<double>();
    if (std::abs(q.x() - kPatchMin.x()) > 0.1 || !InPatch(Eigen::Vector3d(kPatchMin.x(), q.y(), q.z()), -0.05))
      continue;
    patch_sq += std::pow(scene.DistanceToSurface(q), 2);
    ++patch_n;
  }
  ASSERT_GT(wall_n, 100);
  ASSERT_GT(patch_n, 20);
  const double wall_rmse = std::sqrt(wall_sq / wall_n), patch_rmse = std::sqrt(patch_sq / patch_n);
  std::printf(
      "far wall coverage %.3f (depth only %.3f), patch coverage %.3f "
      "(depth only %.3f)\n"
      "far wall RMSE %.4f m (bound %.4f), patch RMSE %.4f m (bound "
      "%.4f + half a voxel)\n%s\n",
      wall_enhanced, wall_depth_only, patch_enhanced, patch_depth_only, wall_rmse, stereo_sigma(kFarWallX), patch_rmse,
      stereo_sigma(2.5), dense->stats.BriefReport().c_str());
  EXPECT_LT(wall_rmse, stereo_sigma(kFarWallX)) << "bound " << stereo_sigma(kFarWallX);
  EXPECT_LT(patch_rmse, stereo_sigma(2.5) + 0.5 * tsdf_options.voxel_size) << "bound " << stereo_sigma(2.5);

  // Good depth is never overridden: the near model stays as accurate as the
  // depth-only one.
  auto rmse = [&](const TriangleMesh& mesh) {
    double sum = 0.0;
    for (const Eigen::Vector3f& p : mesh.positions) sum += std::pow(scene.DistanceToSurface(p.cast<double>()), 2);
    return std::sqrt(sum / std::max<size_t>(1, mesh.num_vertices()));
  };
  EXPECT_LT(rmse(near_enhanced), 1.2 * rmse(depth_only) + 0.002);
  // Only pixels without sensor depth were fused.
  for (size_t i = 0; i < key_frames.size(); ++i) {
    const absl::StatusOr<DenseView> view =
        PrepareDenseView(key_frames[i], calibration, options.pyramid_level, options.sensor_depth_max);
    ASSERT_TRUE(view.ok());
    cv::Mat fused_on_sensor = (dense->fused_masks[i] > 0) & (view->sensor_depth > 0);
    EXPECT_EQ(cv::countNonZero(fused_on_sensor), 0);
  }
  EXPECT_GT(MeshMaxRange(enhanced, {poses[0].translation()}), MeshMaxRange(depth_only, {poses[0].translation()}) + 2.0);
}

// With match_only_unexplained (the default), a key frame whose pixels the sensor or the depth
// model all explain is not matched: the corridor seen by a sensor that reaches its end wall gives
// the dense stage nothing to add. Key frame 0's sensor misses a 60 x 60 pixel block that the other
// seven measured: with the depth model the block is explained and all eight are skipped; without it
// only key frame 0 is matched, and only near its block. Matching every pixel sweeps all eight.
TEST(DenseEnhancementTest, SkipsKeyFramesTheDepthModelExplains) {
  constexpr double kFullRange = 10.0;
  testing::SyntheticSceneOptions scene_options = CorridorScene();
  scene_options.max_depth = kFullRange;
  scene_options.hole_fraction = 0.0;
  const testing::SyntheticScene scene(scene_options);
  const RgbdCalibration calibration = scene.calibration();
  TsdfVolume volume(CorridorTsdf(0.03, kFullRange));
  std::vector<KeyFrameView> key_frames;
  const std::vector<Rigid3d> poses = CorridorPoses();
  for (size_t i = 0; i < poses.size(); ++i) {
    const RgbdFrame frame = scene.Render(poses[i], static_cast<int>(i));
    cv::Mat depth_m;
    frame.depth.convertTo(depth_m, CV_32F, 1.0 / calibration.depth_units_per_metre);
    volume.Integrate(depth_m, frame.color, calibration.color, poses[i]);
    key_frames.push_back({frame.color_timestamp, frame.color, frame.depth.clone(), poses[i]});
  }
  const cv::Rect block(290, 210, 60, 60);
  key_frames[0].depth(block).setTo(0);
  DenseOptions options;
  options.sweep.depth_min = 1.0;
  options.sweep.depth_max = 9.0;
  options.sensor_depth_max = kFullRange;
  const absl::StatusOr<DenseResult> masked = RunDenseEnhancement(key_frames, calibration, options, &volume);
  ASSERT_TRUE(masked.ok()) << masked.status();
  EXPECT_EQ(masked->stats.skipped_key_frames, 8) << masked->stats.BriefReport();
  EXPECT_EQ(masked->stats.matched_key_frames, 0);
  EXPECT_EQ(masked->stats.matched_pixels, 0);
  EXPECT_EQ(masked->stats.near_pixels_fused + masked->stats.far_pixels_fused, 0);

  const absl::StatusOr<DenseResult> no_model = RunDenseEnhancement(key_frames, calibration, options, nullptr);
  ASSERT_TRUE(no_model.ok()) << no_model.status();
  EXPECT_EQ(no_model->stats.skipped_key_frames, 7) << no_model->stats.BriefReport();
  EXPECT_EQ(no_model->stats.matched_key_frames, 1);
  // The block at level 1 is 30 x 30 pixels, less the edge guard's 3-pixel band.
  const double working_pixels = no_model->camera.width * no_model->camera.height;
  EXPECT_NEAR(no_model->stats.matched_share * working_pixels, 24 * 24, 2 * 24);
  EXPECT_GT(no_model->stats.matched_pixels, 0);

  options.match_only_unexplained = false;
  const absl::StatusOr<DenseResult> every_pixel = RunDenseEnhancement(key_frames, calibration, options, &volume);
  ASSERT_TRUE(every_pixel.ok()) << every_pixel.status();
  EXPECT_EQ(every_pixel->stats.skipped_key_frames, 0);
  EXPECT_EQ(every_pixel->stats.matched_key_frames, 8);
  EXPECT_GT(every_pixel->stats.matched_pixels, 8 * 0.3 * working_pixels);
  EXPECT_NEAR(every_pixel->stats.matched_share, 1.0, 1e-9);
}

TEST(DenseEnhancementTest, RejectsBadInput) {
  const testing::SyntheticScene scene(CorridorScene());
  KeyFrameView key_frame;
  key_frame.color = cv::Mat(10, 10, CV_8UC3);
  EXPECT_FALSE(RunDenseEnhancement({key_frame}, scene.calibration(), DenseOptions()).ok());
  DenseOptions bad;
  bad.neighbours = 0;
  EXPECT_FALSE(RunDenseEnhancement({}, scene.calibration(), bad).ok());
  // No key frames: an empty result, not an error.
  const absl::StatusOr<DenseResult> empty = RunDenseEnhancement({}, scene.calibration(), DenseOptions());
  ASSERT_TRUE(empty.ok());
  EXPECT_TRUE(empty->far_mesh.empty());
}

// The small-region filter of step 4: a surface (a slanted plane, 2 % depth step per pixel at most
// allowed) survives whole, isolated depths and small islands go, a depth edge splits regions, and
// the companion maps are cleared at the same pixels.
TEST(DenseEnhancementTest, SmallRegionFilterRemovesIsolatedDepthsOnly) {
  cv::Mat depth(40, 60, CV_32FC1, cv::Scalar(0)), sigma(40, 60, CV_32FC1, cv::Scalar(0));
  cv::Mat views(40, 60, CV_8UC1, cv::Scalar(0));
  auto set = [&](int u, int v, float z) {
    depth.at<float>(v, u) = z;
    sigma.at<float>(v, u) = 0.01f * z;
    views.at<uint8_t>(v, u) = 5;
  };
  // A slanted plane, 20 x 10 pixels, depth rising 1.5 % per column: one region of 200.
  for (int v = 0; v < 10; ++v) {
    for (int u = 0; u < 20; ++u) set(u, v, 1.0f * std::pow(1.015f, static_cast<float>(u)));
  }
  // Single isolated depths, and a 3 x 3 island (9 < 12).
  set(40, 5, 0.45f);
  set(50, 30, 2.0f);
  for (int v = 30; v < 33; ++v) {
    for (int u = 5; u < 8; ++u) set(u, v, 0.6f);
  }
  // A 4 x 4 block split by a depth edge into two halves of 8: both go, although connected in the grid.
  for (int v = 20; v < 24; ++v) {
    for (int u = 30; u < 34; ++u) set(u, v, u < 32 ? 1.0f : 1.5f);
  }
  const long removed = RemoveSmallDepthRegions(&depth, {&sigma, &views}, 12, 0.02);
  EXPECT_EQ(removed, 1 + 1 + 9 + 16);
  EXPECT_EQ(cv::countNonZero(depth), 200);
  EXPECT_EQ(cv::countNonZero(sigma), 200);
  EXPECT_EQ(cv::countNonZero(views), 200);
  EXPECT_GT(depth.at<float>(9, 19), 1.3f);  // the far end of the slanted plane is kept
  EXPECT_EQ(depth.at<float>(5, 40), 0.0f);
  EXPECT_EQ(views.at<uint8_t>(31, 6), 0);
  // Off: nothing changes.
  set(40, 5, 0.45f);
  EXPECT_EQ(RemoveSmallDepthRegions(&depth, {}, 0, 0.02), 0);
  EXPECT_EQ(cv::countNonZero(depth), 201);
  // A step of 1.5 % per pixel breaks the plane into single columns under a 1 % bound.
  EXPECT_EQ(RemoveSmallDepthRegions(&depth, {}, 12, 0.01), 1 + 200);
}

// The far volume's splat: a wall 3 m away seen through sparse RGB depths (one pixel in 16, as the
// consistency gates leave them on real scans) gives a coarse TSDF nothing to mesh unless each depth
// is spread over its voxel's footprint first.
TEST(DenseEnhancementTest, SparseFarDepthsMeshOnlyWhenSplatted) {
  PinholeCamera camera{320, 240, 262.5, 262.5, 159.5, 119.5, {0, 0, 0, 0, 0}};
  cv::Mat depth(240, 320, CV_32FC1, cv::Scalar(0)), weight(240, 320, CV_32FC1, cv::Scalar(0));
  for (int v = 0; v < 240; v += 4) {
    for (int u = 0; u < 320; u += 4) {
      depth.at<float>(v, u) = 3.0f;
      weight.at<float>(v, u) = 1.0f;
    }
  }
  cv::Mat blocked(240, 320, CV_8UC1, cv::Scalar(0));
  blocked(cv::Rect(0, 0, 40, 240)).setTo(1);  // where the sensor measured: never written
  cv::Mat splat_depth, splat_weight;
  const long filled = SplatSparseDepth(depth, weight, blocked, camera.fx, 0.04, &splat_depth, &splat_weight);
  EXPECT_GT(filled, 20000);
  EXPECT_EQ(splat_depth.at<float>(10, 1), 0.0f);    // blocked
  EXPECT_EQ(splat_depth.at<float>(10, 101), 3.0f);  // between two samples
  EXPECT_EQ(splat_weight.at<float>(10, 101), 1.0f);

  auto mesh_of = [&](const cv::Mat& d, const cv::Mat& w) {
    TsdfOptions options;
    options.voxel_size = 0.04;
    options.truncation = 0.2;
    options.depth_max = 5.0;
    options.allocation_pixel_stride = 1;
    TsdfVolume volume(options);
    const cv::Mat color(240, 320, CV_8UC3, cv::Scalar(128, 128, 128));
    volume.Integrate(d, color, camera, Rigid3d::Identity(), w);
    return ExtractMesh(volume, {});
  };
  const TriangleMesh sparse = mesh_of(depth, weight);
  const TriangleMesh splatted = mesh_of(splat_depth, splat_weight);
  EXPECT_GT(splatted.num_vertices(), 20 * std::max<size_t>(1, sparse.num_vertices()));
  for (const Eigen::Vector3f& p : splatted.positions) EXPECT_NEAR(p.z(), 3.0f, 0.02f);
}

}  // namespace
}  // namespace rgbd
