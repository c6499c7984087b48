// End-to-end check of fusion + meshing on the shared synthetic scene generator
// (tests/testing/synthetic_scene.h): a room with a box, rendered along a circular path with exact
// poses, fused at 1 cm and meshed. Most of the mesh lies within half a voxel of the true surfaces.
#include <algorithm>
#include <vector>

#include <gtest/gtest.h>

#include "tests/testing/synthetic_scene.h"
#include "worker/fusion/tsdf_volume.h"
#include "worker/meshing/decimate.h"
#include "worker/meshing/marching_cubes.h"
#include "worker/meshing/mesh_cleanup.h"

namespace rgbd {
namespace {

TEST(SyntheticRoomTest, FusedMeshLiesOnTheSceneSurfaces) {
  testing::SyntheticSceneOptions scene_options;
  scene_options.boxes.push_back({Eigen::Vector3d(0.8, -0.4, 0.0), Eigen::Vector3d(1.3, 0.3, 0.7)});
  scene_options.camera = scene_options.camera.Scaled(1);  // 320x240 keeps the test quick
  const testing::SyntheticScene scene(scene_options);
  const RgbdCalibration calibration = scene.calibration();
  TsdfOptions options;
  options.threads = 2;
  TsdfVolume volume(options);
  const std::vector<Rigid3d> path = testing::CircularTrajectory(12);
  for (size_t i = 0; i < path.size(); ++i) {
    const RgbdFrame frame = scene.Render(path[i], static_cast<int>(i));
    cv::Mat depth_m;
    frame.depth.convertTo(depth_m, CV_32FC1, 1.0 / calibration.depth_units_per_metre);
    volume.Integrate(depth_m, frame.color, scene_options.camera, path[i]);
  }
  TriangleMesh mesh = ExtractMesh(volume);
  RemoveSmallComponents(&mesh);
  ASSERT_GT(mesh.num_triangles(), 10000u);
  std::vector<double> distances;
  for (const auto& p : mesh.positions) distances.push_back(scene.DistanceToSurface(p.cast<double>()));
  std::sort(distances.begin(), distances.end());
  const double voxel = options.voxel_size;
  EXPECT_LT(distances[distances.size() * 95 / 100], 0.5 * voxel);
  EXPECT_LT(distances.back(), 3.0 * voxel);  // room corners and box edges are rounded off
  // Decimation at half a voxel keeps the mesh on the surfaces and shrinks the flat walls a lot.
  DecimationOptions decimation;
  decimation.max_error = 0.5 * voxel;
  const size_t before = mesh.num_triangles();
  Decimate(&mesh, decimation);
  EXPECT_LT(mesh.num_triangles(), before / 5);
  distances.clear();
  for (const auto& p : mesh.positions) distances.push_back(scene.DistanceToSurface(p.cast<double>()));
  std::sort(distances.begin(), distances.end());
  EXPECT_LT(distances[distances.size() * 95 / 100], 1.0 * voxel);
}

}  // namespace
}  // namespace rgbd
