#include "worker/fusion/tsdf_volume.h"

#include <cmath>

#include <gtest/gtest.h>

#include "worker/fusion/internal/analytic_depth.h"

namespace rgbd {
namespace {

using internal::AnalyticScene;
using internal::LookAt;

PinholeCamera TestCamera() {
  PinholeCamera camera;
  camera.width = 320;
  camera.height = 240;
  camera.fx = camera.fy = 262.5;
  camera.cx = 159.5;
  camera.cy = 119.5;
  return camera;
}

TsdfOptions TestOptions() {
  TsdfOptions options;
  options.voxel_size = 0.01;
  options.truncation = 0.04;
  options.threads = 2;
  return options;
}

// A tilted plane about 1.5 m in front of cameras near the world origin looking along +x.
AnalyticScene TiltedPlane() {
  AnalyticScene scene;
  scene.planes.push_back({Eigen::Vector3d(1.0, 0.2, 0.1).normalized(), 1.5});
  return scene;
}

struct RaycastStats {
  int valid = 0;
  double max_distance = 0.0;
  double mean_distance = 0.0;
  double max_normal_angle_deg = 0.0;
  double p99_distance = 0.0;
  double p99_normal_angle_deg = 0.0;
};

double Percentile(std::vector<double> values, double share) {
  if (values.empty()) return 0.0;
  const size_t k = std::min(values.size() - 1, static_cast<size_t>(share * values.size()));
  std::nth_element(values.begin(), values.begin() + k, values.end());
  return values[k];
}

// Compares a raycast against the analytic scene (distance of each vertex to the true surface, and
// for a single plane the angle between the normal and the plane's normal).
RaycastStats Evaluate(const RaycastResult& raycast, const Rigid3d& world_from_camera,
                      const AnalyticScene& scene, const Eigen::Vector3d* plane_normal) {
  RaycastStats stats;
  std::vector<double> distances, angles;
  for (int v = 0; v < raycast.vertex_map.rows; ++v) {
    for (int u = 0; u < raycast.vertex_map.cols; ++u) {
      const cv::Vec3f vertex = raycast.vertex_map.at<cv::Vec3f>(v, u);
      const cv::Vec3f normal = raycast.normal_map.at<cv::Vec3f>(v, u);
      if (std::isnan(vertex[0])) {
        EXPECT_TRUE(std::isnan(normal[0]));
        continue;
      }
      ++stats.valid;
      const Eigen::Vector3d point_in_world =
          world_from_camera * Eigen::Vector3d(vertex[0], vertex[1], vertex[2]);
      const double distance = scene.Distance(point_in_world);
      stats.max_distance = std::max(stats.max_distance, distance);
      stats.mean_distance += distance;
      distances.push_back(distance);
      const Eigen::Vector3d normal_in_world =
          world_from_camera.linear() * Eigen::Vector3d(normal[0], normal[1], normal[2]);
      EXPECT_NEAR(normal_in_world.norm(), 1.0, 1e-4);
      if (plane_normal != nullptr) {
        // The surface faces the camera: the normal points against the plane normal (+x-ish).
        const double cosine = std::clamp(-normal_in_world.dot(*plane_normal), -1.0, 1.0);
        angles.push_back(std::acos(cosine) * 180.0 / M_PI);
        stats.max_normal_angle_deg = std::max(stats.max_normal_angle_deg, angles.back());
      }
    }
  }
  if (stats.valid > 0) stats.mean_distance /= stats.valid;
  stats.p99_distance = Percentile(distances, 0.99);
  stats.p99_normal_angle_deg = Percentile(angles, 0.99);
  return stats;
}

TEST(TsdfOptionsTest, Check) {
  std::string why;
  EXPECT_TRUE(TestOptions().Check(&why)) << why;
  TsdfOptions bad = TestOptions();
  bad.truncation = 0.015;
  EXPECT_FALSE(bad.Check(&why));
  EXPECT_NE(why.find("truncation"), std::string::npos);
  bad = TestOptions();
  bad.voxel_size = 0.0;
  EXPECT_FALSE(bad.Check(&why));
}

TEST(TsdfVolumeTest, RaycastOfFusedPlaneReturnsThePlane) {
  const AnalyticScene scene = TiltedPlane();
  const PinholeCamera camera = TestCamera();
  TsdfVolume volume(TestOptions());
  for (int i = 0; i < 5; ++i) {
    const Rigid3d world_from_camera =
        LookAt(Eigen::Vector3d(0.0, 0.05 * i, 0.02 * i), Eigen::Vector3d(1.5, 0.05 * i, 0.0));
    volume.Integrate(scene.RenderDepth(camera, world_from_camera), cv::Mat(), camera,
                     world_from_camera);
  }
  EXPECT_EQ(volume.num_integrated_frames(), 5);
  const Rigid3d view = LookAt(Eigen::Vector3d(0.0, 0.1, 0.04), Eigen::Vector3d(1.5, 0.1, 0.05));
  const RaycastResult raycast = volume.Raycast(camera, view);
  ASSERT_EQ(raycast.vertex_map.type(), CV_32FC3);
  ASSERT_EQ(raycast.normal_map.type(), CV_32FC3);
  const Eigen::Vector3d plane_normal = scene.planes[0].normal;
  const RaycastStats stats = Evaluate(raycast, view, scene, &plane_normal);
  // The view is covered by the fused frames: nearly every pixel sees the plane.
  EXPECT_GT(stats.valid, 0.9 * camera.width * camera.height);
  EXPECT_LT(stats.max_distance, 0.5 * volume.options().voxel_size);
  EXPECT_LT(stats.mean_distance, 0.1 * volume.options().voxel_size);
  // Normals from the TSDF gradient: nearly all within 4 degrees, none beyond 8 (the projective
  // distance of a tilted plane is quantised by the nearest-pixel depth lookup).
  EXPECT_LT(stats.p99_normal_angle_deg, 4.0);
  EXPECT_LT(stats.max_normal_angle_deg, 8.0);
}

TEST(TsdfVolumeTest, VertexMapIsInTheCameraFrame) {
  // A fronto-parallel plane 1.2 m in front of a camera placed away from the world origin and
  // rotated: in the camera frame every vertex has z = 1.2 and the normal is (0, 0, -1).
  const Eigen::Vector3d eye(0.7, -0.4, 0.3);
  const Rigid3d world_from_camera = LookAt(eye, eye + Eigen::Vector3d(0.3, 1.0, -0.2));
  const Eigen::Vector3d forward = world_from_camera.linear().col(2);
  AnalyticScene scene;
  scene.planes.push_back({-forward, -(forward.dot(eye) + 1.2)});
  const PinholeCamera camera = TestCamera();
  TsdfVolume volume(TestOptions());
  volume.Integrate(scene.RenderDepth(camera, world_from_camera), cv::Mat(), camera, world_from_camera);
  const RaycastResult raycast = volume.Raycast(camera, world_from_camera);
  int valid = 0;
  for (int v = 0; v < camera.height; v += 7) {
    for (int u = 0; u < camera.width; u += 7) {
      const cv::Vec3f vertex = raycast.vertex_map.at<cv::Vec3f>(v, u);
      if (std::isnan(vertex[2])) continue;
      ++valid;
      EXPECT_NEAR(vertex[2], 1.2, 0.005);
      // The vertex lies on the pixel's ray.
      EXPECT_NEAR(vertex[0] / vertex[2], (u - camera.cx) / camera.fx, 1e-4);
      EXPECT_NEAR(vertex[1] / vertex[2], (v - camera.cy) / camera.fy, 1e-4);
      const cv::Vec3f normal = raycast.normal_map.at<cv::Vec3f>(v, u);
      EXPECT_NEAR(normal[2], -1.0, 0.01);
    }
  }
  EXPECT_GT(valid, 1000);
}

TEST(TsdfVolumeTest, IntegratingTheSameFrameTwiceKeepsTheSurface) {
  const AnalyticScene scene = TiltedPlane();
  const PinholeCamera camera = TestCamera();
  const Rigid3d world_from_camera = LookAt(Eigen::Vector3d::Zero(), Eigen::Vector3d(1.5, 0.0, 0.0));
  const cv::Mat depth = scene.RenderDepth(camera, world_from_camera);
  TsdfVolume volume(TestOptions());
  volume.Integrate(depth, cv::Mat(), camera, world_from_camera);
  const size_t blocks_once = volume.num_blocks();
  const RaycastResult once = volume.Raycast(camera, world_from_camera);
  volume.Integrate(depth, cv::Mat(), camera, world_from_camera);
  EXPECT_EQ(volume.num_blocks(), blocks_once);
  const RaycastResult twice = volume.Raycast(camera, world_from_camera);
  int compared = 0;
  for (int v = 0; v < camera.height; ++v) {
    for (int u = 0; u < camera.width; ++u) {
      const cv::Vec3f a = once.vertex_map.at<cv::Vec3f>(v, u);
      const cv::Vec3f b = twice.vertex_map.at<cv::Vec3f>(v, u);
      ASSERT_EQ(std::isnan(a[0]), std::isnan(b[0])) << u << "," << v;
      if (std::isnan(a[0])) continue;
      ++compared;
      EXPECT_NEAR(cv::norm(a - b), 0.0, 1e-4);
    }
  }
  EXPECT_GT(compared, 0.9 * camera.width * camera.height);
  // Weights doubled, values unchanged: look at one voxel near the surface.
  const Eigen::Vector3d on_surface = scene.planes[0].normal * scene.planes[0].offset;
  const TsdfVoxel* voxel = volume.FindVoxel(volume.VoxelIndexOf(on_surface));
  ASSERT_NE(voxel, nullptr);
  EXPECT_FLOAT_EQ(voxel->weight, 2.0f);
  EXPECT_LT(std::abs(voxel->tsdf), 0.5f);
}

TEST(TsdfVolumeTest, MemoryIsBoundedByTheObservedSurface) {
  const AnalyticScene scene = TiltedPlane();
  const PinholeCamera camera = TestCamera();
  const Rigid3d world_from_camera = LookAt(Eigen::Vector3d::Zero(), Eigen::Vector3d(1.5, 0.0, 0.0));
  TsdfVolume volume(TestOptions());
  volume.Integrate(scene.RenderDepth(camera, world_from_camera), cv::Mat(), camera, world_from_camera);
  // The visible part of the plane at ~1.5 m: about (1.5 * 320 / 262.5) x (1.5 * 240 / 262.5) m.
  const double area = (1.6 * camera.width / camera.fx) * (1.6 * camera.height / camera.fy);
  const double block_face = std::pow(kBlockSize * volume.options().voxel_size, 2);
  EXPECT_GT(volume.num_blocks(), area / block_face);
  EXPECT_LT(volume.num_blocks(), 4.0 * area / block_face);  // a band a few blocks thick
  EXPECT_GE(volume.memory_bytes(), volume.num_blocks() * sizeof(TsdfBlock));
  // Nothing is allocated in free space between the camera and the plane, or far behind it.
  EXPECT_EQ(volume.FindVoxel(volume.VoxelIndexOf(Eigen::Vector3d(0.7, 0.0, 0.0))), nullptr);
  EXPECT_EQ(volume.FindVoxel(volume.VoxelIndexOf(Eigen::Vector3d(2.5, 0.0, 0.0))), nullptr);
  size_t visited = 0;
  volume.ForEachBlock([&](const TsdfBlock& block) {
    ++visited;
    EXPECT_EQ(volume.FindBlock(block.block_index), &block);
  });
  EXPECT_EQ(visited, volume.num_blocks());
}

TEST(TsdfVolumeTest, BoxIsRecoveredFromSeveralViews) {
  // A box with corners at negative and positive coordinates (exercises the floor division of
  // block indices), seen from four sides.
  AnalyticScene scene;
  scene.boxes.push_back({Eigen::Vector3d(-0.25, -0.2, -0.15), Eigen::Vector3d(0.2, 0.3, 0.25)});
  const PinholeCamera camera = TestCamera();
  TsdfVolume volume(TestOptions());
  std::vector<Rigid3d> views;
  for (int i = 0; i < 8; ++i) {
    const double angle = 2.0 * M_PI * i / 8.0 + 0.3;
    views.push_back(LookAt(Eigen::Vector3d(1.2 * std::cos(angle), 1.2 * std::sin(angle), 0.6),
                           Eigen::Vector3d::Zero()));
    volume.Integrate(scene.RenderDepth(camera, views.back()), cv::Mat(), camera, views.back());
  }
  for (const Rigid3d& view : {views[1], views[6]}) {
    const RaycastResult raycast = volume.Raycast(camera, view);
    const RaycastStats stats = Evaluate(raycast, view, scene, nullptr);
    EXPECT_GT(stats.valid, 5000);
    EXPECT_LT(stats.mean_distance, 0.2 * volume.options().voxel_size);
    // Box edges and corners are where a projective TSDF is least exact (they are rounded off by
    // up to a few voxels); the faces are within a voxel.
    EXPECT_LT(stats.p99_distance, 1.0 * volume.options().voxel_size);
    EXPECT_LT(stats.max_distance, 4.0 * volume.options().voxel_size);
  }
}

TEST(TsdfVolumeTest, RaycastIsNanWhereThereIsNoSurface) {
  const AnalyticScene scene = TiltedPlane();
  const PinholeCamera camera = TestCamera();
  const Rigid3d world_from_camera = LookAt(Eigen::Vector3d::Zero(), Eigen::Vector3d(1.5, 0.0, 0.0));
  TsdfVolume volume(TestOptions());
  // Before anything is integrated, and when looking away from the plane.
  RaycastResult empty = volume.Raycast(camera, world_from_camera);
  EXPECT_EQ(cv::countNonZero(empty.vertex_map.reshape(1) == empty.vertex_map.reshape(1)), 0);
  volume.Integrate(scene.RenderDepth(camera, world_from_camera), cv::Mat(), camera, world_from_camera);
  const Rigid3d away = LookAt(Eigen::Vector3d::Zero(), Eigen::Vector3d(-1.5, 0.0, 0.0));
  RaycastResult behind = volume.Raycast(camera, away);
  EXPECT_EQ(cv::countNonZero(behind.vertex_map.reshape(1) == behind.vertex_map.reshape(1)), 0);
  EXPECT_EQ(cv::countNonZero(behind.normal_map.reshape(1) == behind.normal_map.reshape(1)), 0);
}

TEST(TsdfVolumeTest, ColourIsFusedAndRaycast) {
  const AnalyticScene scene = TiltedPlane();
  const PinholeCamera camera = TestCamera();
  const Rigid3d world_from_camera = LookAt(Eigen::Vector3d::Zero(), Eigen::Vector3d(1.5, 0.0, 0.0));
  const cv::Mat depth = scene.RenderDepth(camera, world_from_camera);
  // Left half red, right half blue (BGR).
  cv::Mat color(camera.height, camera.width, CV_8UC3, cv::Scalar(200, 30, 10));
  color.colRange(0, camera.width / 2).setTo(cv::Scalar(10, 30, 200));
  TsdfVolume volume(TestOptions());
  volume.Integrate(depth, color, camera, world_from_camera);
  const RaycastResult raycast = volume.Raycast(camera, world_from_camera, /*with_color=*/true);
  ASSERT_EQ(raycast.color_map.type(), CV_8UC3);
  const cv::Vec3b left = raycast.color_map.at<cv::Vec3b>(camera.height / 2, camera.width / 4);
  const cv::Vec3b right = raycast.color_map.at<cv::Vec3b>(camera.height / 2, 3 * camera.width / 4);
  EXPECT_NEAR(left[2], 200, 3);
  EXPECT_NEAR(left[0], 10, 3);
  EXPECT_NEAR(right[0], 200, 3);
  EXPECT_NEAR(right[2], 10, 3);
}

TEST(TsdfVolumeTest, PixelWeightsScaleTheContribution) {
  const AnalyticScene scene = TiltedPlane();
  const PinholeCamera camera = TestCamera();
  const Rigid3d world_from_camera = LookAt(Eigen::Vector3d::Zero(), Eigen::Vector3d(1.5, 0.0, 0.0));
  const cv::Mat depth = scene.RenderDepth(camera, world_from_camera);
  TsdfVolume volume(TestOptions());
  volume.Integrate(depth, cv::Mat(), camera, world_from_camera,
                   cv::Mat(depth.size(), CV_32FC1, cv::Scalar(0.25)));
  // A second frame with the plane 2 cm nearer and weight 0.75 pulls the surface 1.5 cm nearer.
  const cv::Mat nearer = depth - 0.02 / std::sqrt(1.0);
  volume.Integrate(nearer, cv::Mat(), camera, world_from_camera,
                   cv::Mat(depth.size(), CV_32FC1, cv::Scalar(0.75)));
  const RaycastResult raycast = volume.Raycast(camera, world_from_camera);
  const int u = camera.width / 2, v = camera.height / 2;
  const float expected = 0.25f * depth.at<float>(v, u) + 0.75f * nearer.at<float>(v, u);
  EXPECT_NEAR(raycast.vertex_map.at<cv::Vec3f>(v, u)[2], expected, 0.002);
  const TsdfVoxel* voxel = volume.FindVoxel(volume.VoxelIndexOf(scene.planes[0].normal * 1.5));
  ASSERT_NE(voxel, nullptr);
  EXPECT_FLOAT_EQ(voxel->weight, 1.0f);
}

}  // namespace
}  // namespace rgbd

namespace rgbd {
namespace {

// The coarse-to-fine ray start (the default) against the reference path (every ray marched from
// its tile's near bound) on a scene with depth discontinuities: a box in front of a wall.
TEST(TsdfVolumeTest, CoarseToFineRaycastMatchesTheReferencePath) {
  AnalyticScene scene;
  scene.planes.push_back({Eigen::Vector3d(1.0, 0.0, 0.0), 2.0});
  scene.boxes.push_back({Eigen::Vector3d(1.0, -0.25, -0.2), Eigen::Vector3d(1.3, 0.05, 0.15)});
  scene.boxes.push_back({Eigen::Vector3d(1.4, 0.2, -0.3), Eigen::Vector3d(1.5, 0.24, 0.3)});  // thin post
  const PinholeCamera camera = TestCamera();
  TsdfOptions fast_options = TestOptions();
  TsdfOptions reference_options = TestOptions();
  reference_options.raycast_coarse_levels = 0;
  ASSERT_GT(fast_options.raycast_coarse_levels, 0);
  TsdfVolume fast(fast_options), reference(reference_options);
  for (int i = 0; i < 4; ++i) {
    const Rigid3d view = LookAt(Eigen::Vector3d(0.0, -0.1 + 0.07 * i, 0.05 * i),
                                Eigen::Vector3d(1.5, 0.0, 0.0));
    const cv::Mat depth = scene.RenderDepth(camera, view);
    fast.Integrate(depth, cv::Mat(), camera, view);
    reference.Integrate(depth, cv::Mat(), camera, view);
  }
  const Rigid3d view = LookAt(Eigen::Vector3d(0.0, 0.02, 0.08), Eigen::Vector3d(1.5, 0.0, 0.02));
  const RaycastResult a = fast.Raycast(camera, view);
  const RaycastResult b = reference.Raycast(camera, view);
  int both = 0, only_one = 0, depth_off = 0, normal_off = 0;
  double max_depth_difference = 0.0;
  for (int v = 0; v < camera.height; ++v) {
    for (int u = 0; u < camera.width; ++u) {
      const cv::Vec3f pa = a.vertex_map.at<cv::Vec3f>(v, u), pb = b.vertex_map.at<cv::Vec3f>(v, u);
      const bool va = pa[2] == pa[2], vb = pb[2] == pb[2];
      if (va != vb) ++only_one;
      if (!(va && vb)) continue;
      ++both;
      const double difference = std::abs(pa[2] - pb[2]);
      max_depth_difference = std::max(max_depth_difference, difference);
      if (difference > 1e-3) ++depth_off;
      const cv::Vec3f na = a.normal_map.at<cv::Vec3f>(v, u), nb = b.normal_map.at<cv::Vec3f>(v, u);
      if (na.dot(nb) < std::cos(2.0 * M_PI / 180.0)) ++normal_off;
    }
  }
  const int pixels = camera.width * camera.height;
  EXPECT_GT(both, 0.8 * pixels);
  // The same surface on (nearly) every pixel: the start differs, the crossing and its refinement
  // do not, except where a ray now brackets a different pair of probes.
  EXPECT_LT(only_one, 0.005 * pixels);
  EXPECT_LT(depth_off, 0.005 * both);
  EXPECT_LT(normal_off, 0.005 * both);
  std::printf("both %d only_one %d depth_off(>1mm) %d normal_off(>2deg) %d max_dz %.4f m\n", both,
              only_one, depth_off, normal_off, max_depth_difference);
}

}  // namespace
}  // namespace rgbd
